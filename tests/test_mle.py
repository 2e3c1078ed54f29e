"""The maximum-likelihood estimator (`pushjax.MLEEstimator`), each part against something
independent of it.

- Linear least squares: the projected Levenberg–Marquardt steps and the Laplace
  covariance against `numpy.linalg.lstsq` and σ²(AᵀA)⁻¹ written out.
- Exact readings: the truth (from `pushjax.simulate`, the event-driven simulator)
  recovered to 1e-6.
- The forward sensitivities through the solve against central finite differences; the
  Laplace covariance against the inverse of a finite-difference Hessian of the cost.
- The Fisher information (`mle_information`) against one built from central finite
  differences of the simulator.
- Coverage of the 95% and 50% intervals of s₀ and u₀ over seeds, in frictionless and
  rolling contact, two-sided: inside exact binomial acceptance regions
  (`tests/mle_cases.py`, `check_coverage`); the linearised on-line mode's in
  `test_mle_online.py`.
- The edge bank on a polygon whose edges differ picks the true edge.
- On-line use: in `test_mle_online.py`.
- Bad input: a clear error at construction; a failed solve: a status, never a NaN.
"""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pushjax
from pushjax._estimators._least_squares import projected_levenberg_marquardt
from pushjax._estimators._mle._fit import _covariance
from pushjax._estimators._mle._model import _residual
from tests.mle_cases import (
    DURATION,
    PUSH,
    RATE,
    U0_RANGE,
    batch_readings,
    check_coverage,
    coverage_power,
)
from tests.mle_cases import readings as _readings


def _system(contact):
    return pushjax.table1_system(contact)


def test_linear_least_squares_matches_lstsq_and_covariance():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(40, 3))
    sigma = 0.3
    y = A @ np.array([1.0, -2.0, 0.5]) + sigma * rng.normal(size=40)

    def residual(p):
        return (jnp.asarray(A) @ p - y) / sigma, (jnp.zeros(()), jnp.asarray(True))

    p, r, J, *_ = jax.jit(
        lambda p0: projected_levenberg_marquardt(residual, p0, 1.0, 30, lambda q: q)
    )(jnp.zeros(3))
    expected, *_ = np.linalg.lstsq(A, y, rcond=None)
    np.testing.assert_allclose(p, expected, rtol=1e-10, atol=1e-12)
    cov, singular = _covariance(J)
    assert not bool(singular)
    np.testing.assert_allclose(cov, sigma**2 * np.linalg.inv(A.T @ A), rtol=1e-10)


def test_covariance_of_an_unseen_parameter_is_infinite():
    J = jnp.array([[1.0, 0.0], [2.0, 0.0]])
    cov, singular = _covariance(J)
    assert bool(singular) and bool(jnp.all(jnp.isinf(cov)))


#: One compiled fit per estimator: the estimator is an argument (a pytree: its arrays,
#: e.g. the system's friction and edge or the noise, are traced inputs; only its
#: settings, e.g. the contact model and the solver tolerances, are static), so every
#: test with the same settings and data shapes (`DURATION`) shares one program.
_fit = eqx.filter_jit(pushjax.mle_fit)
_fits = eqx.filter_jit(jax.vmap(pushjax.mle_fit, in_axes=(None, 0, None)))
_information = eqx.filter_jit(pushjax.mle_information)

#: Coverage trials per contact model (`check_coverage`: intervals 1.5x too wide fail
#: each parameter's 50% count with probability 0.90, 1/1.5x too narrow its 95% count
#: with 0.98; asserted in `test_intervals_cover_the_truth_at_their_rate`).
NUM_TRIALS = 128


def _tight(contact):
    """The estimator of exact readings: solver tolerances 1e-11, so that the model's
    error (~1e-11 cm) is far below the 1e-6 the truth is recovered to."""
    return pushjax.MLEEstimator(_system(contact), PUSH, rtol=1e-11, atol=1e-11)


@pytest.fixture(scope="module")
def exact_frictionless():
    """Exact frictionless readings of `DURATION` s from u₀ = 1.3 cm, and their truth."""
    return _readings(_system("frictionless"), 1.3, DURATION, 0.0, None)


@pytest.fixture(scope="module")
def coverage_trials():
    """Per contact model: `NUM_TRIALS` noisy trials (σ = 0.5°, one key each, u₀ evenly
    on `U0_RANGE`), their truth and the all-samples fits (one vmapped program each)."""
    out = {}
    for i, contact in enumerate(["frictionless", "rolling"]):
        system = _system(contact)
        u0s = np.linspace(*U0_RANGE, NUM_TRIALS)
        x0s, _, data = batch_readings(system, u0s, DURATION, 0.5, jax.random.PRNGKey(11 + i))
        est = pushjax.MLEEstimator(system, PUSH)
        out[contact] = (x0s, data, _fits(est, data, jnp.full(4, jnp.nan)))
    return out


@pytest.mark.parametrize("contact", ["frictionless", "rolling"])
def test_exact_readings_recover_the_truth(contact, exact_frictionless):
    system = _system(contact)
    if contact == "frictionless":
        x0, traj, data = exact_frictionless
    else:
        x0, traj, data = _readings(system, 1.3, DURATION, 0.0, None)
    est = _tight(contact)
    guess = jnp.array([x0[0], -1.5, 0.0, x0[3]])[: est.order]
    fit = _fit(est, data, guess)
    assert int(fit.status) == 0
    np.testing.assert_allclose(fit.theta, x0[:2], atol=1e-6)
    np.testing.assert_allclose(fit.states[:, 1], traj.u, atol=1e-6)
    # The pose along the fit is the simulator's world pose.
    np.testing.assert_allclose(fit.pose[:, 0], traj.x, atol=1e-5)
    np.testing.assert_allclose(fit.pose[:, 2], traj.theta, atol=1e-5)


def test_sensitivities_and_covariance_against_finite_differences():
    system = _system("frictionless")
    x0, _, data = _readings(system, 0.8, DURATION, 0.5, jax.random.PRNGKey(3))
    # Tolerances 1e-11: the central differences below (h = 1e-5) then carry a solver
    # error of ~1e-11/1e-5 = 1e-6 relative, below the 1e-5 they are checked to.
    est = _tight("frictionless")
    mask = jnp.ones(data.times.shape, bool)
    t1 = data.times[-1]

    @jax.jit
    def r(theta):
        return _residual(est, theta, data, mask, t1)[0]

    fit = _fit(est, data, x0)
    theta = fit.theta
    J = jax.jit(jax.jacfwd(r))(theta)
    h = 1e-5
    for i in range(2):
        e = jnp.zeros(2).at[i].set(h)
        fd = (r(theta + e) - r(theta - e)) / (2 * h)
        np.testing.assert_allclose(J[:, i], fd, rtol=1e-5, atol=1e-6 * float(jnp.max(jnp.abs(fd))))

    def cost(q):
        return 0.5 * float(jnp.sum(r(jnp.asarray(q)) ** 2))

    # Hessian of ½|r|² by central differences of the cost alone (no derivative code).
    steps = np.array([1e-4, 1e-3])
    H = np.zeros((2, 2))
    t = np.asarray(theta)
    for i in range(2):
        for j in range(2):
            ei = np.eye(2)[i] * steps[i]
            ej = np.eye(2)[j] * steps[j]
            H[i, j] = (
                cost(t + ei + ej) - cost(t + ei - ej) - cost(t - ei + ej) + cost(t - ei - ej)
            ) / (4 * steps[i] * steps[j])
    # The Laplace covariance is the Gauss–Newton one: it leaves out Σ rᵢ∇²rᵢ, which is
    # small beside JᵀJ at a good fit.
    np.testing.assert_allclose(fit.covariance, np.linalg.inv(H), rtol=0.05)


def test_s0_prior_pins_s0_and_conditions_the_rest(coverage_trials):
    """An independent s₀ (`s0_prior`, std 1e-6 cm) 0.001 cm from the free fit's: the
    fit takes s₀ there, and u₀ follows the Gaussian conditioning of the free fit's
    Laplace posterior: mean û₀ + Σ_us/Σ_ss (m − ŝ₀), variance Σ_uu − Σ_us²/Σ_ss.
    The free fit is one of the coverage trials' (frictionless, u₀ near 0.8 cm)."""
    system = _system("frictionless")
    x0s, datas, fits = coverage_trials["frictionless"]
    k = int(np.argmin(np.abs(np.asarray(x0s[:, 1]) - 0.8)))
    data = jax.tree.map(lambda a: a[k], datas)
    free = jax.tree.map(lambda a: a[k], fits)
    m = float(free.theta[0]) + 1e-3
    est = pushjax.MLEEstimator(system, PUSH, s0_prior=(m, 1e-6))
    pinned = _fit(est, data, x0s[k])
    assert int(pinned.status) == 0
    assert abs(float(pinned.theta[0]) - m) < 1e-5
    cov = np.asarray(free.covariance)
    cond_var = cov[1, 1] - cov[0, 1] ** 2 / cov[0, 0]
    cond_mean = float(free.theta[1]) + cov[0, 1] / cov[0, 0] * (m - float(free.theta[0]))
    assert abs(float(pinned.theta[1]) - cond_mean) < 0.05 * np.sqrt(cond_var)
    np.testing.assert_allclose(float(pinned.theta_std[1]) ** 2, cond_var, rtol=0.02)
    assert float(pinned.theta_std[0]) < 1.01e-6


@pytest.mark.parametrize("contact", ["frictionless", "rolling"])
def test_intervals_cover_the_truth_at_their_rate(contact, coverage_trials):
    """Two-sided coverage of the Laplace intervals of every unknown (s₀, u₀) over
    `NUM_TRIALS` seeds: at 95% and at 50%, each count inside its exact binomial
    acceptance region (`check_coverage`, 0.3% false alarms per count). Too-narrow
    intervals fail the lower bound, too-wide ones the upper."""
    x0s, _, fits = coverage_trials[contact]
    # The check has the power it is said to have (Gaussian errors, one parameter):
    # intervals 1.5x too wide are caught with probability 0.66 by the 95% count and
    # 0.90 by the 50% count, 1/1.5x too narrow with 0.98 by the 95% count.
    power_wide = coverage_power(NUM_TRIALS, 1.5)
    assert power_wide[0.5] > 0.85 and power_wide[0.95] > 0.6
    assert coverage_power(NUM_TRIALS, 1 / 1.5)[0.95] > 0.95
    assert np.all(np.asarray(fits.status) == 0), np.asarray(fits.status)
    z = (np.asarray(fits.theta) - np.asarray(x0s[:, :2])) / np.asarray(fits.theta_std)
    check_coverage(z, ("s0", "u0"), contact)


def test_edge_bank_picks_the_true_edge():
    # An irregular pentagon: its pushable edges differ in length and distance.
    poly = [[0.0, 0.0], [7.0, 0.0], [8.0, 4.0], [3.0, 7.5], [-1.5, 3.5]]
    true_edge = 0
    base = pushjax.PushSystem(poly, edge=true_edge, finger_radius=1.0, support_mu=0.3)
    u0 = 0.4 * float(base.u_lo) + 0.6 * float(base.u_hi)
    # A push that accelerates for 0.5 s: the edges' d and extent show in the turning.
    push = pushjax.Push([0.0, 5.0], [[0.5, 0.0, 10.0]])
    _, _, data = _readings(base, u0, 0.6, 0.5, jax.random.PRNGKey(5), push=push)
    est = pushjax.MLEEstimator(base, push)
    edges = pushjax.pushable_edges(base)
    assert len(edges) >= 3
    bank = jax.jit(lambda d: pushjax.mle_edge_bank(est, d))(data)
    probs = np.asarray(bank.probabilities)
    assert abs(probs.sum() - 1.0) < 1e-12
    assert int(bank.best) == true_edge, probs
    assert probs[list(edges).index(true_edge)] > 0.9


def test_bad_input_is_a_clear_error():
    system = _system("frictionless")
    with pytest.raises(pushjax.InputError, match="mle.noise"):
        pushjax.MLEEstimator(system, PUSH, noise=0.0)
    with pytest.raises(pushjax.InputError, match="mle.fit"):
        pushjax.MLEEstimator(system, PUSH, fit=("friction",))
    with pytest.raises(pushjax.InputError, match="mle.fit"):
        pushjax.MLEEstimator(system, PUSH, fit=("force_offset",))
    with pytest.raises(pushjax.InputError, match="mle.initial"):
        pushjax.MLEEstimator(system, PUSH, initial="guess")
    with pytest.raises(pushjax.InputError, match="mle.contact"):
        pushjax.MLEEstimator(system, PUSH, contact="sticky")
    with pytest.raises(pushjax.InputError, match="mle.online: must be one of"):
        pushjax.MLEEstimator(system, PUSH, online="fast")
    for prior in ((1.0, 0.0), (1.0,), (np.nan, 0.1), "near"):
        with pytest.raises(pushjax.InputError, match="mle.s0_prior: must be"):
            pushjax.MLEEstimator(system, PUSH, s0_prior=prior)
    # Finite contact friction is Coulomb contact (sliding and sticking), not an error.
    coulomb = pushjax.PushSystem(pushjax.PAPER_HEPTAGON, contact_mu=0.2)
    assert pushjax.MLEEstimator(coulomb, PUSH).contact == "coulomb"
    with pytest.raises(pushjax.InputError, match="mle.edges"):
        pushjax.MLEEstimator(system, PUSH, edges=(0, 99))
    with pytest.raises(pushjax.InputError, match="mle.edges"):
        pushjax.MLEEstimator(system, PUSH, edges="all")
    est = pushjax.MLEEstimator(system, PUSH)
    with pytest.raises(pushjax.InputError, match="mle.edges"):
        pushjax.mle_edge_bank(est, (jnp.zeros(3), jnp.zeros(3), jnp.ones(3, bool)), edges=(99,))


def test_failed_solves_give_a_status_not_a_nan(exact_frictionless):
    system = _system("frictionless")
    x0, _, data = exact_frictionless
    starved = pushjax.MLEEstimator(system, PUSH, max_steps=2, update_interval=0.1)
    run = eqx.filter_jit(pushjax.mle_estimate)(starved, data, x0)
    assert int(run.status) & int(pushjax.EstimatorStatus.FAILED)
    assert int(run.flags) & int(pushjax.MLEStatus.FAILED)
    assert bool(jnp.all(jnp.isfinite(run.states)))
    # The exact readings' program of `test_exact_readings_recover_the_truth`.
    est = _tight("frictionless")
    nan_data = data._replace(s=data.s.at[10].set(jnp.nan))
    fit = _fit(est, nan_data, x0)
    assert int(fit.status) & int(pushjax.MLEStatus.FAILED)
    # The same NaN sample marked invalid is simply left out: the truth again.
    fit = _fit(est, nan_data._replace(valid=nan_data.valid.at[10].set(False)), x0)
    assert int(fit.status) == 0
    np.testing.assert_allclose(fit.theta, x0[:2], atol=1e-6)


def _simulated_s(system, s0, u0):
    """The simulator's contact readings `s(t_i)` and final `u` from `(s₀, u₀)` (the same
    program as the readings': tolerances 1e-11, `DURATION` s)."""
    x0 = pushjax.initial_state(system, PUSH, contact=u0, normal_angle=s0 / system.finger_radius)
    sensor = pushjax.AngleSensor(rate=RATE, noise=1e-12)
    times = pushjax.sample_times(sensor, DURATION)
    traj = pushjax.simulate(
        system, PUSH, x0, DURATION, num_samples=times.shape[0], rtol=1e-11, atol=1e-11
    )
    assert bool(jnp.all(traj.valid))
    return np.asarray(traj.s), float(traj.u[-1])


def test_information_matches_finite_differences_of_the_simulator():
    """`mle_information` (forward sensitivities of the estimator's own model, at its
    tolerances 1e-7) against the Fisher information built without the estimator: J =
    ∂s(tᵢ)/∂(s₀, u₀) by central differences of `pushjax.simulate` (the event-driven
    simulator, tolerances 1e-11), F = JᵀJ/σ²; and its Cramér–Rao std of the final u
    against √(gᵀF⁻¹g), g = ∂u(T)/∂(s₀, u₀) by the same differences."""
    system = _system("rolling")
    x0, _, data = _readings(system, 1.0, DURATION, 0.0, None)
    est = pushjax.MLEEstimator(system, PUSH)
    F, std = _information(est, data, x0[:2])
    s0, u0 = float(x0[0]), float(x0[1])
    h = 1e-5
    cols, ends = [], []
    for ds, du in [(h, 0.0), (0.0, h)]:
        s_p, u_p = _simulated_s(system, s0 + ds, u0 + du)
        s_m, u_m = _simulated_s(system, s0 - ds, u0 - du)
        cols.append((s_p - s_m) / (2 * h))
        ends.append((u_p - u_m) / (2 * h))
    J = np.stack(cols, axis=1)  # ∂s(t_i)/∂(s0, u0), cm/cm
    sigma = math.radians(0.5) * float(system.finger_radius)
    fisher = J.T @ J / sigma**2
    g = np.array(ends)
    bound = math.sqrt(g @ np.linalg.solve(fisher, g))
    # The differences' error bounds the agreement: the simulator's 1e-11 tolerance
    # over h = 1e-5 gives ~1e-6 relative (truncation, h²·s‴, ~1e-10). Measured: 2.1e-8
    # in F (relative to √(FᵢᵢFⱼⱼ)) and 1.0e-8 in the std, so 1e-6 has a margin of 50;
    # a wrong sensitivity (e.g. a sign or a missing term of the model's Jacobian)
    # would be off by O(1).
    scale = np.sqrt(np.outer(np.diag(fisher), np.diag(fisher)))
    np.testing.assert_array_less(np.abs(np.asarray(F) - fisher) / scale, 1e-6)
    np.testing.assert_allclose(float(std[-1, 1]), bound, rtol=1e-6)
    assert float(std[-1, 1]) > 0
