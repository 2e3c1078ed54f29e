"""The one Levenberg–Marquardt step, used by the Newton estimator and the calibration.

Module: `pushjax._estimators._least_squares`, with its two users
(`projected_levenberg_marquardt` here and `pushjax.levenberg_marquardt`).

References: `numpy.linalg.lstsq` (an SVD solve, independent of the normal equations)
on linear problems; `scipy.optimize.least_squares` on a nonlinear one (the early end);
the degenerate case J = 0, where the step must be 0, not NaN.
"""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

import pushjax
from pushjax._estimators._least_squares import (
    GROW,
    MAX_DAMPING,
    MIN_DAMPING,
    SHRINK,
    LeastSquaresPoint,
    gauss_newton_decrease,
    levenberg_marquardt_update,
    marquardt_step,
    projected_levenberg_marquardt,
)

EPS = np.finfo(float).eps


def _linear_problem(seed=0, rows=40):
    """r = A x - y with column scales over four orders of magnitude (Marquardt's case)."""
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((rows, 5)) @ np.diag([1.0, 10.0, 0.1, 3.0, 1e-2])
    y = rng.standard_normal(rows)
    return a, y


def _point(a, y, x):
    r = a @ x - y
    return LeastSquaresPoint(jnp.asarray(x), jnp.asarray(r @ r), a.T @ r, a.T @ a)


def _solve_tolerance(a):
    # Round-off of the normal equations: relative error ~ κ(AᵀA) ε = κ(A)² ε.
    return 10 * np.linalg.cond(a) ** 2 * EPS


def test_zero_curvature_gives_a_finite_zero_step():
    """J = 0 (a cost that no parameter changes): the step is exactly 0, never NaN,
    for every damping the loop can use."""
    for damping in (MIN_DAMPING, 1.0, MAX_DAMPING):
        step = jax.jit(marquardt_step)(jnp.zeros((3, 3)), jnp.zeros(3), damping)
        np.testing.assert_array_equal(step, np.zeros(3))


def test_unseen_parameter_gets_a_zero_step():
    """A zero column of J: that parameter's step is 0, the others' are the lstsq ones."""
    a, y = _linear_problem()
    a[:, 2] = 0.0
    x = np.zeros(5)
    r = a @ x - y
    # The least damping the loop uses (λ = 0 leaves a zero column singular); its bias,
    # ~λ times the scaled condition number (~10), is far below the round-off bound.
    step = marquardt_step(jnp.asarray(a.T @ a), jnp.asarray(a.T @ r), MIN_DAMPING)
    step = np.asarray(step)
    assert step[2] == 0.0
    seen = np.delete(a, 2, axis=1)
    expected = np.linalg.lstsq(seen, y, rcond=None)[0]
    np.testing.assert_allclose(np.delete(step, 2), expected, rtol=_solve_tolerance(seen))


@pytest.mark.parametrize("seed", [0, 1])
def test_undamped_step_on_a_linear_problem_is_lstsq(seed):
    """λ = 0 is the Gauss–Newton step, which on a linear residual lands on the minimum."""
    a, y = _linear_problem(seed)
    x0 = np.random.default_rng(10 + seed).standard_normal(5)
    r = a @ x0 - y
    step = np.asarray(marquardt_step(jnp.asarray(a.T @ a), jnp.asarray(a.T @ r), 0.0))
    expected = np.linalg.lstsq(a, y, rcond=None)[0]
    np.testing.assert_allclose(x0 + step, expected, rtol=_solve_tolerance(a))


def test_update_accepts_rejects_and_damps():
    """Accepted: the candidate becomes the best, λ/3. Rejected: the best stays, 4λ.
    The first point is accepted with λ unchanged; λ stays in its range."""
    a, y = _linear_problem()
    good, bad = _point(a, y, np.zeros(5)), _point(a, y, 100.0 * np.ones(5))
    best, lam, accepted, _ = levenberg_marquardt_update(bad, good, 1.0)
    assert bool(accepted) and float(lam) == 1.0 / SHRINK
    np.testing.assert_array_equal(best.params, good.params)
    best, lam, accepted, step = levenberg_marquardt_update(good, bad, 1.0)
    assert not bool(accepted) and float(lam) == GROW
    np.testing.assert_array_equal(best.params, good.params)
    np.testing.assert_array_equal(step, marquardt_step(good.curvature, good.gradient, GROW))
    _, lam, accepted, _ = levenberg_marquardt_update(good, bad, 1.0, first=True)
    assert bool(accepted) and float(lam) == 1.0
    assert float(levenberg_marquardt_update(good, bad, MAX_DAMPING)[1]) == MAX_DAMPING
    assert float(levenberg_marquardt_update(bad, good, MIN_DAMPING)[1]) == MIN_DAMPING


def test_iterated_update_converges_to_lstsq():
    """From a far start with heavy damping, the accept/reject loop reaches lstsq's x."""
    a, y = _linear_problem()
    x = 50.0 * np.ones(5)
    best, lam = _point(a, y, x), 1e3
    update = jax.jit(levenberg_marquardt_update)
    for i in range(60):
        best, lam, _, step = update(best, _point(a, y, x), lam, first=i == 0)
        x = np.asarray(best.params + step)
    expected = np.linalg.lstsq(a, y, rcond=None)[0]
    np.testing.assert_allclose(best.params, expected, rtol=_solve_tolerance(a))


def test_newton_loop_on_a_linear_residual_is_lstsq():
    """The Newton estimator's projected loop (identity projection) on r = A p - y."""
    a, y = _linear_problem(rows=12)

    def residual(p):
        return jnp.asarray(a) @ p - jnp.asarray(y), (jnp.zeros(()), jnp.asarray(True))

    p, r, J, _, ok, lam, accepted = jax.jit(
        lambda p0: projected_levenberg_marquardt(residual, p0, 1.0, 40, lambda q: q)
    )(jnp.ones(5))
    expected = np.linalg.lstsq(a, y, rcond=None)[0]
    np.testing.assert_allclose(p, expected, rtol=_solve_tolerance(a))
    np.testing.assert_allclose(J, a, rtol=1e-15)  # forward mode of a linear map: exact
    assert bool(ok) and int(accepted) > 0


def test_newton_loop_with_a_blind_residual_stays_finite():
    """A residual that no parameter changes (J = 0): the loop stays at the start."""

    def residual(p):
        return jnp.ones(4) + 0.0 * p[0], (jnp.zeros(()), jnp.asarray(True))

    p, r, J, *_ = jax.jit(
        lambda p0: projected_levenberg_marquardt(residual, p0, 1.0, 3, lambda q: q)
    )(jnp.array([0.3, -0.2]))
    np.testing.assert_array_equal(p, [0.3, -0.2])
    np.testing.assert_array_equal(J, np.zeros((4, 2)))


def test_optax_transformation_with_zero_curvature_is_finite():
    """The calibration's optax form: zero gradient and curvature give a zero update
    (its former copy of the step had no absolute floor, and gave NaN here)."""
    opt = pushjax.levenberg_marquardt()
    x = jnp.array([0.5, -1.0, 2.0])
    state = opt.init(x)
    for _ in range(3):
        updates, state = opt.update(
            jnp.zeros(3), state, x, value=jnp.asarray(1.0), curvature=jnp.zeros((3, 3))
        )
        assert np.all(np.isfinite(np.asarray(updates)))
        np.testing.assert_array_equal(updates, np.zeros(3))
        x = optax.apply_updates(x, updates)


def test_optax_transformation_uses_the_shared_constants():
    """The first update keeps `initial_damping`; an accepted one divides it by 3, a
    rejected one multiplies it by 4 (the Newton estimator's constants)."""
    a, y = _linear_problem()
    opt = pushjax.levenberg_marquardt(initial_damping=1e-3)
    x = jnp.zeros(5)
    state = opt.init(x)

    def update(x, state):
        r = a @ np.asarray(x) - y
        value = jnp.asarray(0.5 * r @ r)
        return opt.update(jnp.asarray(a.T @ r), state, x, value=value, curvature=a.T @ a)

    updates, state = update(x, state)
    assert float(state.damping) == pytest.approx(1e-3, rel=4 * EPS)
    _, accepted_state = update(optax.apply_updates(x, updates), state)
    assert bool(accepted_state.accepted)
    assert float(accepted_state.damping) == pytest.approx(1e-3 / 3, rel=4 * EPS)
    _, rejected_state = update(x + 100.0, state)
    assert not bool(rejected_state.accepted)
    assert float(rejected_state.damping) == pytest.approx(4e-3, rel=4 * EPS)


def test_gauss_newton_decrease_is_what_lstsq_would_remove():
    """On r = A p - y the Gauss–Newton step reaches the least-squares minimum, so the
    promised decrease is |r(p)|² less lstsq's residual norm; zero at the minimum."""
    a, y = _linear_problem(rows=12)
    p = np.ones(5)
    r = a @ p - y
    best = np.linalg.lstsq(a, y, rcond=None)[0]
    expected = r @ r - np.sum((a @ best - y) ** 2)
    got = float(gauss_newton_decrease(jnp.asarray(a), jnp.asarray(r)))
    assert got == pytest.approx(expected, rel=1e-9)
    at_min = float(gauss_newton_decrease(jnp.asarray(a), jnp.asarray(a @ best - y)))
    assert abs(at_min) < 1e-9 * np.sum((a @ best - y) ** 2)


def test_converged_loop_ends_early_at_scipys_minimum():
    """`converged_rtol`: on a nonlinear fit (a decaying sine, 5 parameters, noisy data)
    the loop ends long before its 500 allowed steps, at SciPy's minimum."""
    from scipy.optimize import least_squares

    rng = np.random.default_rng(2)
    t = np.linspace(0.0, 3.0, 60)
    truth = np.array([1.5, 0.7, 2.1, 0.3, 0.2])

    def model(p, t):
        return p[0] * np.exp(-p[1] * t) * np.sin(p[2] * t + p[3]) + p[4]

    y = model(truth, t) + 0.05 * rng.standard_normal(t.size)
    p0 = np.array([1.0, 0.5, 2.0, 0.0, 0.0])
    reference = least_squares(lambda p: model(p, t) - y, p0, xtol=1e-15, ftol=1e-15, gtol=1e-15)
    calls = []

    def residual(p):
        jax.debug.callback(lambda: calls.append(1))
        r = p[0] * jnp.exp(-p[1] * t) * jnp.sin(p[2] * t + p[3]) + p[4] - y
        return r, (jnp.zeros(()), jnp.asarray(True))

    p, r, *_ = jax.jit(
        lambda q: projected_levenberg_marquardt(
            residual, q, 1.0, 500, lambda x: x, converged_rtol=1e-10
        )
    )(jnp.asarray(p0))
    # Stationary to `converged_rtol`: the distance to SciPy's minimum in the metric of
    # JᵀJ (the χ² it would still remove, to second order) is within a few times
    # 1e-10 of the cost (the decrease promised at p is at most that).
    d = np.asarray(p) - reference.x
    cost = float(jnp.sum(r**2))
    assert d @ (reference.jac.T @ reference.jac) @ d <= 4e-10 * cost, d
    assert cost == pytest.approx(2 * reference.cost, rel=1e-9)
    assert len(calls) < 50, len(calls)  # the evaluations, of 501 allowed
    # Without it, every step is taken.
    calls.clear()
    jax.jit(lambda q: projected_levenberg_marquardt(residual, q, 1.0, 60, lambda x: x))(
        jnp.asarray(p0)
    )
    assert len(calls) == 61
