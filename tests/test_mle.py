"""The maximum-likelihood estimator (`pushjax.MLEEstimator`), each part against something
independent of it.

- Linear least squares: the projected Levenberg–Marquardt steps and the Laplace
  covariance against `numpy.linalg.lstsq` and σ²(AᵀA)⁻¹ written out.
- Exact readings: the truth (from `pushjax.simulate`, the event-driven simulator)
  recovered to 1e-6.
- The forward sensitivities through the solve against central finite differences; the
  Laplace covariance against the inverse of a finite-difference Hessian of the cost.
- Coverage of the 95% intervals over seeds, within binomial bounds.
- The edge bank on a polygon whose edges differ picks the true edge.
- On-line use: in `test_mle_online.py`.
- Bad input: a clear error at construction; a failed solve: a status, never a NaN.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pushjax
from pushjax._estimators._least_squares import projected_levenberg_marquardt
from pushjax._estimators._mle._fit import _covariance
from pushjax._estimators._mle._model import _residual
from pushjax._estimators._mle._parameters import initial_theta
from tests.mle_cases import PUSH, RATE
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


@pytest.mark.parametrize("contact", ["frictionless", "rolling"])
def test_exact_readings_recover_the_truth(contact):
    system = _system(contact)
    x0, traj, data = _readings(system, 1.3, 0.15, 0.0, None)
    est = pushjax.MLEEstimator(system, PUSH, rtol=1e-11, atol=1e-11, restart_iterations=12)
    guess = jnp.array([x0[0], -1.5, 0.0, x0[3]])[: est.order]
    fit = jax.jit(lambda d, g: pushjax.mle_fit(est, d, g))(data, guess)
    assert int(fit.status) == 0
    np.testing.assert_allclose(fit.theta, x0[:2], atol=1e-6)
    np.testing.assert_allclose(fit.states[:, 1], traj.u, atol=1e-6)
    # The pose along the fit is the simulator's world pose.
    np.testing.assert_allclose(fit.pose[:, 0], traj.x, atol=1e-5)
    np.testing.assert_allclose(fit.pose[:, 2], traj.theta, atol=1e-5)


def test_sensitivities_and_covariance_against_finite_differences():
    system = _system("frictionless")
    x0, _, data = _readings(system, 0.8, 0.1, 0.5, jax.random.PRNGKey(3))
    est = pushjax.MLEEstimator(system, PUSH, rtol=1e-12, atol=1e-12)
    mask = jnp.ones(data.times.shape, bool)
    t1 = data.times[-1]

    @jax.jit
    def r(theta):
        return _residual(est, theta, data, mask, t1)[0]

    fit = jax.jit(lambda d: pushjax.mle_fit(est, d, x0))(data)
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


def test_s0_prior_pins_s0_and_conditions_the_rest():
    """An independent s₀ (`s0_prior`, std 1e-6 cm) 0.001 cm from the free fit's: the
    fit takes s₀ there, and u₀ follows the Gaussian conditioning of the free fit's
    Laplace posterior: mean û₀ + Σ_us/Σ_ss (m − ŝ₀), variance Σ_uu − Σ_us²/Σ_ss."""
    system = _system("frictionless")
    x0, _, data = _readings(system, 0.8, 0.3, 0.5, jax.random.PRNGKey(4))
    free = jax.jit(lambda d: pushjax.mle_fit(pushjax.MLEEstimator(system, PUSH), d, x0))(data)
    m = float(free.theta[0]) + 1e-3
    est = pushjax.MLEEstimator(system, PUSH, s0_prior=(m, 1e-6))
    pinned = jax.jit(lambda d: pushjax.mle_fit(est, d, x0))(data)
    assert int(pinned.status) == 0
    assert abs(float(pinned.theta[0]) - m) < 1e-5
    cov = np.asarray(free.covariance)
    cond_var = cov[1, 1] - cov[0, 1] ** 2 / cov[0, 0]
    cond_mean = float(free.theta[1]) + cov[0, 1] / cov[0, 0] * (m - float(free.theta[0]))
    assert abs(float(pinned.theta[1]) - cond_mean) < 0.05 * np.sqrt(cond_var)
    np.testing.assert_allclose(float(pinned.theta_std[1]) ** 2, cond_var, rtol=0.02)
    assert float(pinned.theta_std[0]) < 1.01e-6


def test_intervals_cover_the_truth_at_their_rate():
    system = _system("frictionless")
    est = pushjax.MLEEstimator(system, PUSH)
    num = 48
    keys = jax.random.split(jax.random.PRNGKey(11), num)
    u0s = jnp.linspace(-1.8, 1.8, num)
    _, _, data = _readings(system, 0.5, 0.3, 0.0, None)
    # Readings for each trial: the simulator's truth plus the sensor's noise.
    truths = []
    for u0 in np.asarray(u0s):
        _, traj, _ = _readings(system, float(u0), 0.3, 0.0, None)
        truths.append(np.asarray(traj.s))
    s_true = jnp.asarray(np.stack(truths))
    sensor = pushjax.AngleSensor(rate=RATE, noise=0.5)
    s_meas = jax.vmap(lambda s, k: pushjax.measure_angles(sensor, 1.0, s, k))(s_true, keys)

    @jax.jit
    def fit_all(s_meas):
        def fit(s):
            d = data._replace(s=s)
            return pushjax.mle_fit(est, d, jnp.full(4, jnp.nan))

        return jax.vmap(fit)(s_meas)

    fits = fit_all(s_meas)
    err = np.abs(np.asarray(fits.theta[:, 1]) - np.asarray(u0s))
    std = np.asarray(fits.theta_std[:, 1])
    assert np.all(np.isfinite(std))
    covered = int(np.sum(err <= 1.959964 * std))
    # Binomial(48, 0.95): P(X <= 40) < 0.3%, so 41..48 is the 99.7% acceptance region.
    assert covered >= 41, (covered, np.round(err / std, 2).tolist(), np.round(err, 4).tolist())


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


def test_failed_solves_give_a_status_not_a_nan():
    system = _system("frictionless")
    x0, _, data = _readings(system, 0.5, 0.05, 0.5, jax.random.PRNGKey(0))
    starved = pushjax.MLEEstimator(system, PUSH, max_steps=2)
    run = jax.jit(lambda d: pushjax.mle_estimate(starved, d, x0))(data)
    assert int(run.status) & int(pushjax.EstimatorStatus.FAILED)
    assert int(run.flags) & int(pushjax.MLEStatus.FAILED)
    assert bool(jnp.all(jnp.isfinite(run.states)))
    est = pushjax.MLEEstimator(system, PUSH)
    fit_fn = jax.jit(lambda d: pushjax.mle_fit(est, d, x0))  # one compile for both
    nan_data = data._replace(s=data.s.at[10].set(jnp.nan))
    fit = fit_fn(nan_data)
    assert int(fit.status) & int(pushjax.MLEStatus.FAILED)
    # The same NaN sample marked invalid is simply left out.
    fit = fit_fn(nan_data._replace(valid=nan_data.valid.at[10].set(False)))
    assert int(fit.status) == 0 and bool(jnp.all(jnp.isfinite(fit.theta)))


def test_information_matches_the_fit_curvature_at_the_truth():
    system = _system("rolling")
    x0, _, data = _readings(system, 1.0, 0.1, 0.0, None)
    est = pushjax.MLEEstimator(system, PUSH)
    theta = initial_theta(est, x0)
    F, std = pushjax.mle_information(est, data, theta)
    # Exact readings: the fit sits at the truth, where its JᵀJ is the information.
    fit = pushjax.mle_fit(est, data, x0)
    np.testing.assert_allclose(np.linalg.inv(np.asarray(F)), fit.covariance, rtol=1e-4)
    np.testing.assert_allclose(std[-1], fit.states_std[-1], rtol=1e-4)
    assert float(std[-1, 1]) > 0
