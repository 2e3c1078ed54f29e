"""Sensor calibration through the simulation: recovery, gradients, the optimiser.

CI-sized: 3 recordings of 0.5 s at 400 Hz (`tests/calibration_cases.py`), which share
one compiled simulation with the other calibration tests. The target case (20 pushes
of 1.5 s at 2000 Hz) is measured by `benchmarks/calibration.py`.
"""

import math

import jax.numpy as jnp
import numpy as np
import optax
import pytest
from scipy import stats

import pushjax
from pushjax._calibration._calibrate import _minimise, _Problem, _Settings
from pushjax._estimators._least_squares import MAX_DAMPING
from tests import calibration_cases as cases

SEEDS = range(4)
#: Seeds for the spread of the z-scores. With 16 the χ² bounds on their sample standard
#: deviation (`test_standard_errors_match_the_scatter_over_seeds`) are 0.46 and 1.63.
SCATTER_SEEDS = 16
#: Probability that a correct estimator fails that bound by chance, per parameter.
FALSE_ALARM = 1e-3


def _calibrate(recordings, **kwargs):
    kwargs.setdefault("initial_contacts", cases.true_contacts() + 0.25)
    return pushjax.calibrate(cases.system(), recordings, normal_angle=cases.NORMAL_ANGLE, **kwargs)


def test_noise_free_recordings_give_the_true_sensor_exactly():
    """The estimator is consistent: with no noise it lands on the truth (from the grid)."""
    result = _calibrate(list(cases.clean_recordings()), initial_contacts=None)
    assert result.converged
    # A parameter is off by about its standard error times misfit / noise. At 150 dyn of
    # noise those are ≤ 34 dyn, 1.3e-3 rad and 2.3e-3 cm (noisy_results); a loss below
    # 1e-6 dyn² is an RMS misfit below 1e-3 dyn, hence 2e-4 dyn, 9e-9 rad, 2e-8 cm.
    np.testing.assert_allclose(result.sensor.offset, cases.TRUE_OFFSET, atol=1e-3)
    assert float(result.sensor.rotation) == pytest.approx(cases.TRUE_ROTATION, abs=1e-8)
    np.testing.assert_allclose(result.contacts, cases.true_contacts(), atol=1e-7)
    np.testing.assert_array_equal(result.sensor.gain, [1.0, 1.0])  # not fitted
    assert result.loss < 1e-6 and result.initial_loss > 1e4
    assert result.outcomes == ["completed"] * 3


@pytest.fixture(scope="module")
def noisy_results():
    return [_calibrate(cases.noisy_recordings(seed)) for seed in SEEDS]


def test_recovers_offsets_within_the_noise_bound(noisy_results):
    """Over seeds, |estimate − truth| < 6 standard errors, the errors from the true noise.

    The standard error for the known noise level σ is the reported one (which uses the
    residual σ̂) rescaled by σ/σ̂; σ̂ itself must match σ within 6 of its own standard
    errors, σ/√(2(n − p)).
    """
    for result in noisy_results:
        n = sum(2 * r.num_samples for r in cases.clean_recordings())
        p = 3 + len(cases.PUSHES)
        assert abs(result.noise - cases.NOISE) < 6 * cases.NOISE / math.sqrt(2 * (n - p))
        to_true = cases.NOISE / result.noise
        b_err = np.asarray(result.sensor.offset) - cases.TRUE_OFFSET
        assert np.all(np.abs(b_err) < 6 * result.stderr["offset"] * to_true), b_err
        d_err = float(result.sensor.rotation) - cases.TRUE_ROTATION
        assert abs(d_err) < 6 * result.stderr["rotation"] * to_true, d_err
        u_err = result.contacts - cases.true_contacts()
        assert np.all(np.abs(u_err) < 6 * result.stderr["contacts"] * to_true), u_err
        assert result.stderr["gain"] is None
        # The bound is informative: well below the effect being estimated.
        assert np.all(result.stderr["offset"] < 0.1 * np.abs(cases.TRUE_OFFSET))
        assert result.stderr["rotation"] < 0.1 * cases.TRUE_ROTATION


@pytest.fixture(scope="module")
def scatter_results(noisy_results):
    """`noisy_results` and `SCATTER_SEEDS - len(SEEDS)` more seeds, these started at
    the truth: the spread of the estimates is a property of the optimum, not of the
    path, and from the truth it takes about three simulations instead of eight."""
    more = [
        _calibrate(
            cases.noisy_recordings(seed),
            initial=cases.true_sensor(),
            initial_contacts=cases.true_contacts(),
        )
        for seed in range(len(SEEDS), SCATTER_SEEDS)
    ]
    assert all(r.converged for r in more)
    return [*noisy_results, *more]


def test_standard_errors_match_the_scatter_over_seeds(scatter_results):
    """z = (estimate − truth) / reported standard error is N(0, 1) over seeds.

    Per parameter (b_x, b_y, δ) over S seeds: the mean within 6/√S of 0 (no bias, six
    standard errors), and the sample standard deviation s within the two-sided
    `FALSE_ALARM` quantiles of its distribution, (S − 1) s² ~ χ²(S − 1): reported
    errors a factor of 2 too small or too large fail.
    """
    z = np.array(
        [
            [
                *(np.asarray(r.sensor.offset) - cases.TRUE_OFFSET) / r.stderr["offset"],
                (float(r.sensor.rotation) - cases.TRUE_ROTATION) / r.stderr["rotation"],
            ]
            for r in scatter_results
        ]
    )
    count = len(scatter_results)
    assert count == SCATTER_SEEDS
    assert np.all(np.abs(z.mean(axis=0)) < 6 / math.sqrt(count)), z
    dof = count - 1
    lo, hi = (
        math.sqrt(stats.chi2.ppf(q, dof) / dof) for q in (FALSE_ALARM / 2, 1 - FALSE_ALARM / 2)
    )
    spread = z.std(axis=0, ddof=1)
    assert np.all((lo < spread) & (spread < hi)), (spread, lo, hi)


def test_calibration_gradients_match_finite_differences():
    """∇L = Jᵀr, with ∂f/∂u0 by forward mode through diffrax, against central differences."""
    problem = _Problem(
        cases.system(),
        cases.noisy_recordings(0),
        cases.NORMAL_ANGLE,
        0.0,
        ("offset", "rotation", "gain"),
        pushjax.ForceSensor(),
        1e-6,
    )
    theta = np.concatenate(
        [[0.01, -0.02, 0.005, 0.01, -0.02], problem.contact_parameters([0.6, -1.0, 0.5])]
    )
    residuals, grad, curvature, _ = problem.evaluate(theta, 1, 1e-10, 1e-10)
    rng = np.random.default_rng(0)
    directions = [np.eye(theta.size)[5], np.eye(theta.size)[7], rng.standard_normal(theta.size)]
    for v in directions:
        eps = 1e-5
        plus = problem.loss(problem.evaluate(theta + eps * v, 1, 1e-10, 1e-10, jacobian=False)[0])
        minus = problem.loss(problem.evaluate(theta - eps * v, 1, 1e-10, 1e-10, jacobian=False)[0])
        fd = (plus - minus) / (2 * eps)
        # The simulation's error (rtol = 1e-10) over the step (1e-5) is ~1e-5 relative
        # in the difference quotient; its truncation error, ~eps², is far below.
        assert grad @ v == pytest.approx(fd, rel=1e-5, abs=1e-9 * np.abs(grad).sum())
    # The Gauss-Newton curvature is JᵀJ: symmetric (to round-off) positive definite.
    np.testing.assert_allclose(curvature, curvature.T, rtol=1e-12)
    assert np.linalg.eigvalsh(curvature).min() > 0


def test_levenberg_marquardt_solves_linear_least_squares():
    """On r = A x - y the optax transformation reaches numpy's lstsq solution."""
    rng = np.random.default_rng(0)
    a = rng.standard_normal((40, 5)) @ np.diag([1.0, 10.0, 0.1, 3.0, 1e-2])
    y = rng.standard_normal(40)
    opt = pushjax.levenberg_marquardt()
    x = jnp.zeros(5)
    state = opt.init(x)
    for _ in range(30):
        r = a @ np.asarray(x) - y
        updates, state = opt.update(
            jnp.asarray(a.T @ r),
            state,
            x,
            value=jnp.asarray(0.5 * r @ r),
            curvature=jnp.asarray(a.T @ a),
        )
        x = optax.apply_updates(x, updates)
    best = np.asarray(state.best_params)
    # Normal equations: round-off ~ κ(A)² ε ≈ 1e-9 relative (κ(A) ~ 2e3 here).
    np.testing.assert_allclose(best, np.linalg.lstsq(a, y, rcond=None)[0], rtol=1e-8, atol=1e-10)


class _LinearProblem:
    """A stand-in for `_Problem` in `_minimise`: r = A θ − y, with the gradient given
    the wrong sign if `uphill` (so that every step raises the loss)."""

    def __init__(self, uphill=False):
        rng = np.random.default_rng(3)
        self.a = rng.standard_normal((30, 4))
        self.y = rng.standard_normal(30)
        self.sign = -1.0 if uphill else 1.0

    def evaluate(self, theta, batch_size, rtol, atol, jacobian=True):
        r = self.a @ theta - self.y
        return [r], self.sign * self.a.T @ r, self.a.T @ self.a, ["completed"]

    def loss(self, residuals):
        return 0.5 * float(sum(r @ r for r in residuals))


def test_minimise_reaches_the_linear_minimum():
    """`calibrate`'s optimisation step on its own: lstsq's minimum, and it says so."""
    problem = _LinearProblem()
    settings = _Settings(None, 1e-10, 1e-10)
    found = _minimise(problem, np.zeros(4), pushjax.levenberg_marquardt(), 40, 1e-10, settings)
    assert found.converged and found.iterations < 10
    # The stop (a step lowering the loss L by < 1e-10 relative) leaves an excess loss of
    # about that order: |θ − θ*| ≲ √(2 · 1e-10 · L / λ_min(AᵀA)).
    expected = np.linalg.lstsq(problem.a, problem.y)[0]
    curvature = np.linalg.eigvalsh(problem.a.T @ problem.a)[0]
    bound = math.sqrt(2e-10 * found.value / curvature)
    np.testing.assert_allclose(found.theta, expected, rtol=0, atol=bound)
    np.testing.assert_allclose(found.initial_residuals[0], -problem.y)


def test_minimise_stops_when_the_damping_is_at_its_cap():
    """No step lowers the loss: the damping grows ×4 per rejection up to its cap, and
    `_minimise` stops there at the start, converged, before the iteration limit."""
    settings = _Settings(None, 1e-10, 1e-10)
    lm = pushjax.levenberg_marquardt(initial_damping=1e-3)
    found = _minimise(_LinearProblem(uphill=True), np.zeros(4), lm, 100, 1e-10, settings)
    assert found.converged
    np.testing.assert_array_equal(found.theta, np.zeros(4))
    # 1e-3 · 4^k reaches MAX_DAMPING = 1e8 at k = ⌈log₄ 1e11⌉ = 19 rejections, and the
    # step at the cap is evaluated (and rejected) before the stop.
    rejections = math.ceil(math.log(MAX_DAMPING / 1e-3, 4))
    assert found.iterations == rejections + 1
    assert found.evaluations == found.iterations + 1


def test_finger_that_never_touches_is_rejected_before_simulating():
    rec = cases.clean_recordings()[0]
    offset_only = pushjax.check_recording(
        rec.t,
        rec.finger,
        cases.TRUE_OFFSET + 50.0 * np.random.default_rng(0).standard_normal(rec.raw.shape),
        "rec.csv",
    )
    with pytest.raises(pushjax.RecordingError, match="rec.csv: the finger never touches"):
        _calibrate([offset_only, *cases.clean_recordings()[1:]])


def test_bad_arguments_are_value_errors():
    recs = list(cases.clean_recordings())
    with pytest.raises(ValueError, match="fit: must name some of offset, rotation, gain"):
        _calibrate(recs, fit=("offset", "tilt"))
    with pytest.raises(ValueError, match="initial_contacts: must have shape"):
        _calibrate(recs, initial_contacts=[0.1])
    with pytest.raises(ValueError, match="no recordings"):
        _calibrate([])


def test_one_compiled_simulation_serves_any_number_of_recordings(noisy_results):
    """Recordings of one length share one compiled simulation, however many there are."""
    from pushjax._calibration._calibrate import _model_forces

    before = _model_forces._cached._cache_size()
    assert before >= 1
    recs = cases.noisy_recordings(7)[:2]
    _calibrate(recs, initial_contacts=cases.true_contacts()[:2], max_iterations=1)
    assert _model_forces._cached._cache_size() == before
