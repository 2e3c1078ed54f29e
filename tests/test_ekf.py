"""The continuous–discrete extended Kalman filter and its push estimator.

Module: `pushjax._estimators._ekf`.

References: an independent NumPy Kalman filter with the exact discretisation
(`scipy.linalg.expm`, Van Loan's method for the process noise) on linear systems, with
and without a piecewise-constant input that jumps; `pushjax.simulate` for the push
model's truth; chi-squared bounds for the filter's consistency on noisy data drawn from
its own prior.

The push tests share one compiled estimator per contact (`functools.cache`): its static
settings (tolerances, step budget, the push's segment count) are the same in each.
"""

import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
import scipy.stats

import pushjax
from pushjax import EKFEstimator, EKFStatus, EstimatorStatus, continuous_discrete_ekf

RATE = 2000.0
DURATION = 0.3
TIMES = np.arange(round(DURATION * RATE) + 1) / RATE
# North at 5 cm/s; the first jump (0.15 s) is on a sample, the second (0.2234 s) inside
# an interval.
PUSH = pushjax.Push([0.0, 5.0], [[0.15, 0.0, 10.0], [0.0734, 3.0, -5.0]])
NOISE_DEG = 0.5
TOL = 1e-10


# ---------------------------------------------------------------------------------------
# Linear systems: the filter against an independent Kalman filter.


def _van_loan(A, Qc, dt):
    """Φ = e^{A dt} and Q_d = ∫₀^dt e^{As} Qc e^{Aᵀs} ds (Van Loan, IEEE TAC 23(3), 1978)."""
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n], M[:n, n:], M[n:, n:] = -A, Qc, A.T
    E = scipy.linalg.expm(M * dt)
    Phi = E[n:, n:].T
    return Phi, Phi @ E[:n, n:]


def _input_response(A, b, dt):
    """∫₀^dt e^{As} b ds, from the exponential of the augmented matrix [[A, b], [0, 0]]."""
    n = A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n] = A, b
    return scipy.linalg.expm(M * dt)[:n, n]


def _reference_filter(A, b, input_value, jumps, Qc, c, R, times, y, valid, x0, P0):
    """The Kalman filter of x' = A x + b a(t) + w, y = c·x + e, in NumPy.

    a(t) is piecewise constant and right-continuous (`input_value(t)`), jumping at
    `jumps`; each interval is split at its jumps and propagated exactly.
    """
    x, P = np.array(x0, float), np.array(P0, float)
    means, covs = [], []
    for k, t in enumerate(times):
        if k > 0:
            t0 = times[k - 1]
            cuts = [t0, *[j for j in jumps if t0 < j < t], t]
            for lo, hi in zip(cuts[:-1], cuts[1:], strict=True):
                Phi, Qd = _van_loan(A, Qc, hi - lo)
                x = Phi @ x + _input_response(A, b, hi - lo) * input_value(lo)
                P = Phi @ P @ Phi.T + Qd
        if valid[k]:
            S = c @ P @ c + R
            K = P @ c / S
            x = x + K * (y[k] - c @ x)
            P = P - np.outer(K, K) * S
        means.append(x.copy())
        covs.append(P.copy())
    return np.array(means), np.array(covs)


@pytest.mark.parametrize("with_input", [False, True])
def test_linear_system_equals_exact_kalman_filter(with_input):
    """A damped oscillator with white acceleration noise and a measurement c·x.

    With the input, the drift jumps at a sample time and inside an interval: a solver
    stage across a jump would be off by ~dt·|Δa| (1e-2 here), not 1e-9.
    """
    A = np.array([[0.0, 1.0], [-4.0, -0.3]])
    b = np.array([0.0, 1.0])
    Qc = np.diag([0.0, 0.5])
    c = np.array([1.0, 0.5])
    R = 0.01
    times = np.linspace(0.0, 2.0, 201)
    jumps = np.array([0.5, 1.2345]) if with_input else np.zeros(0)
    levels = np.array([0.0, 20.0, -10.0]) if with_input else np.zeros(1)

    def input_value(t):
        return levels[np.searchsorted(jumps, t, side="right")]

    rng = np.random.default_rng(0)
    y = np.sin(2.0 * times) + 0.1 * rng.standard_normal(times.size)
    valid = np.ones(times.size, bool)
    valid[50:60] = False
    y[55] = np.nan  # an invalid sample may be NaN
    x0, P0 = np.array([0.2, 1.0]), np.diag([0.5, 0.3])

    def field(t, x):
        a = jnp.asarray(levels)[jnp.searchsorted(jnp.asarray(jumps), t, side="right")]
        return jnp.asarray(A) @ x + jnp.asarray(b) * a

    run = jax.jit(
        lambda y: continuous_discrete_ekf(
            field,
            x0,
            P0,
            Qc,
            R,
            times,
            y,
            valid,
            jnp.asarray(jumps),
            rtol=1e-12,
            atol=1e-12,
            max_steps=1000,
            measure=lambda x: jnp.asarray(c) @ x,
        )
    )(y)
    means, covs = _reference_filter(A, b, input_value, jumps, Qc, c, R, times, y, valid, x0, P0)
    assert not run.failed and not run.stopped
    np.testing.assert_allclose(run.means, means, rtol=0, atol=1e-8)
    np.testing.assert_allclose(run.covariances, covs, rtol=0, atol=1e-8)
    np.testing.assert_array_equal(run.updated, valid)
    assert np.all(np.asarray(run.innovations)[~valid] == 0)


def _past_half(x):
    return x[0] > 0.45


def test_linear_failures_hold_the_last_finite_estimate():
    """A solve out of steps, a NaN sample marked valid, and a stop condition."""
    times = np.linspace(0.0, 1.0, 11)
    y = np.linspace(0.0, 1.0, 11)

    @functools.partial(jax.jit, static_argnames=("max_steps", "stop"))
    def run(y, max_steps=64, stop=None):
        return continuous_discrete_ekf(
            lambda t, x: jnp.array([x[1], 0.0]),
            jnp.zeros(2),
            jnp.eye(2),
            0.1 * jnp.eye(2),
            0.01,
            times,
            y,
            None,
            jnp.array([0.55]),  # inside the sixth interval: two steps there
            max_steps=max_steps,
            stop=stop,
        )

    clean = run(y)
    assert not clean.failed and not np.any(clean.held)

    short = run(y, max_steps=1)
    bad = np.arange(11) >= 6
    assert short.failed and not short.stopped
    np.testing.assert_array_equal(short.held, bad)
    np.testing.assert_array_equal(short.updated, ~bad)
    np.testing.assert_allclose(short.means[:6], clean.means[:6], rtol=1e-12)
    np.testing.assert_array_equal(short.means[6:], np.broadcast_to(short.means[5], (5, 2)))
    assert np.all(np.isfinite(short.covariances))

    nan_y = y.copy()
    nan_y[3] = np.nan
    poisoned = run(nan_y)
    assert poisoned.failed
    assert np.all(np.isfinite(poisoned.means)) and np.all(np.isfinite(poisoned.covariances))
    np.testing.assert_allclose(poisoned.means[:3], clean.means[:3], rtol=1e-12)
    np.testing.assert_array_equal(poisoned.means[3:], np.broadcast_to(clean.means[2], (8, 2)))

    stopped = run(y, stop=_past_half)
    k = int(np.argmax(np.asarray(clean.means[:, 0]) > 0.45))
    assert stopped.stopped and not stopped.failed and 0 < k < 10
    np.testing.assert_allclose(stopped.means[: k + 1], clean.means[: k + 1], rtol=1e-12)
    np.testing.assert_array_equal(stopped.held, np.arange(11) > k)


# ---------------------------------------------------------------------------------------
# The push model.


def _rest_state(system, u):
    """(s, u, ω, v_T) at rest relative to the finger at t = 0 (contact normal north)."""
    s = system.finger_radius * math.pi / 2
    v_T = jnp.dot(PUSH.velocity, pushjax.contact_frame(system, s)[2])
    return jnp.array([s, u, 0.0, float(v_T)])


@functools.cache
def _estimate(contact):
    """The jitted, vmapped estimator run of one contact: `(est, s, valid, x0) -> run`."""

    @eqx.filter_jit
    def run(est, s, valid, x0):
        return jax.vmap(lambda s, v, x: est.estimate(jnp.asarray(TIMES), s, v, x))(s, valid, x0)

    return run


@eqx.filter_jit
def _simulate(system, x0):
    """`pushjax.simulate` of `PUSH` from each initial state `x0` `(B, 4)` at `TIMES`."""
    return jax.vmap(
        lambda x: pushjax.simulate(
            system, PUSH, x, DURATION, num_samples=TIMES.size, rtol=1e-12, atol=1e-12
        )
    )(x0)


def _estimator(contact, **options):
    system = pushjax.table1_system(contact)
    return EKFEstimator(system, PUSH, noise=NOISE_DEG, rtol=TOL, atol=TOL, **options)


#: The initial contacts of the exact-data runs (a pair: every push run here is a vmapped
#: pair, so that the simulation and the filter compile once per contact).
PAIR = (1.0, -2.0)


def _pairs(system, x0, readings=None, valid=None, est=None, estimate0=None):
    """Simulate `x0` `(2k, 4)` and filter two runs at a time (the compiled pair)."""
    runs, truths = [], []
    for i in range(0, x0.shape[0], 2):
        traj = _simulate(system, jnp.asarray(x0[i : i + 2]))
        assert np.all(np.asarray(traj.valid))
        truths.append(np.stack([traj.s, traj.u, traj.omega, traj.v_T], axis=-1))
        s = traj.s if readings is None else readings(np.asarray(traj.s))
        v = jnp.ones(s.shape, bool) if valid is None else valid
        x_hat = x0[i : i + 2] if estimate0 is None else estimate0[i : i + 2]
        n = est.order
        runs.append(_estimate(est.contact)(est, jnp.asarray(s), v, jnp.asarray(x_hat)[:, :n]))
    run = jax.tree.map(lambda *a: np.concatenate([np.asarray(x) for x in a]), *runs)
    return run, np.concatenate(truths)


@pytest.mark.parametrize("contact", ["frictionless", "rolling"])
def test_exact_data_from_the_truth_stays_at_the_truth(contact):
    system = pushjax.table1_system(contact)
    x0 = np.stack([_rest_state(system, u) for u in PAIR])
    run, truth = _pairs(system, x0, est=_estimator(contact))
    assert np.all(run.status == 0)
    # Both solves at 1e-10 (the plant's 1e-12); the filter's updates see innovations of
    # that size only, and the cumulative drift over 600 intervals stays far below 1e-6.
    np.testing.assert_allclose(run.states, truth, rtol=0, atol=1e-7)
    # The prior's u spread (the edge's, 1.7 cm) has shrunk in 0.3 s; least near the fold
    # at u = -ρ = -2.45 cm, where u is weakly observable (0.16 cm from u₀ = -2).
    assert np.all(np.isfinite(run.std)) and np.all(run.std[:, -1, 1] < 0.2)
    length = float(system.u_hi - system.u_lo)
    np.testing.assert_allclose(run.std[:, 0, 1], length / math.sqrt(12.0), rtol=1e-12)


@pytest.mark.slow
def test_consistent_on_noisy_data_drawn_from_its_prior():
    """Truth from the prior, readings with the modelled noise, no process noise (Q = 0).

    Over 20 runs of 0.3 s each error over its standard deviation is ~N(0, 1) at the end,
    so Σ z² per component is χ²₂₀; the normalised innovations squared over all updates
    sum to χ²₍₂₀·₆₀₁₎. Each is checked against its 0.1% and 99.9% quantiles. The prior
    is tight enough (0.2 cm in u) that the linearisation holds.
    """
    contact, runs = "frictionless", 20
    system = pushjax.table1_system(contact)
    sigma = float(system.finger_radius) * math.radians(NOISE_DEG)
    prior_std = np.array([sigma, 0.2, 0.05, 0.05])
    mean = np.asarray(_rest_state(system, 0.5))
    rng = np.random.default_rng(1)
    x0 = mean + prior_std * rng.standard_normal((runs, 4))
    est = _estimator(contact, process_noise=np.zeros(4), initial_std=prior_std)
    run, truth = _pairs(
        system,
        x0,
        readings=lambda s: s + sigma * rng.standard_normal(s.shape),
        est=est,
        estimate0=np.tile(mean, (runs, 1)),
    )
    assert np.all(run.status == 0)
    z = (run.states[:, -1] - truth[:, -1]) / run.std[:, -1]
    lo, hi = scipy.stats.chi2.ppf([0.001, 0.999], runs)
    for name, total in zip(("s", "u", "omega", "v_T"), np.sum(z**2, axis=0), strict=True):
        assert lo < total < hi, (name, total, (lo, hi))
    nis = run.details.innovations**2 / run.details.innovation_variances
    count = int(np.sum(run.details.updated))
    assert count == runs * TIMES.size
    lo, hi = scipy.stats.chi2.ppf([0.001, 0.999], count)
    assert lo < nis.sum() < hi, (nis.sum() / count, (lo / count, hi / count))


def test_nan_sample_marked_valid_fails_with_finite_estimates():
    """A NaN reading marked valid, beside the same reading marked invalid."""
    contact = "frictionless"
    system = pushjax.table1_system(contact)
    x0 = np.stack([_rest_state(system, PAIR[0])] * 2)
    valid = np.ones((2, TIMES.size), bool)
    valid[1, 100] = False

    def poison(s):
        s = s.copy()
        s[:, 100] = np.nan
        return s

    est = _estimator(contact)
    run, _ = _pairs(system, x0, readings=poison, valid=jnp.asarray(valid), est=est)
    failed, skipped = jax.tree.map(lambda a: a[0], run), jax.tree.map(lambda a: a[1], run)
    assert failed.status == EstimatorStatus.FAILED and failed.flags & EKFStatus.FAILED
    assert skipped.status == 0
    for leaf in (failed.states, failed.std, failed.details.innovations):
        assert np.all(np.isfinite(leaf))
    # Up to the NaN sample the two runs agree; from there the failed one holds.
    np.testing.assert_array_equal(failed.states[:100], skipped.states[:100])
    held = np.broadcast_to(failed.states[99], (TIMES.size - 100, 4))
    np.testing.assert_array_equal(failed.states[100:], held)
    # A NaN initial estimate is no estimate at all: its rows are marked non-finite.
    nan_start, _ = _pairs(system, x0, est=est, estimate0=x0 * np.nan)
    assert np.all(nan_start.status == EstimatorStatus.FAILED)
    assert np.all(np.isnan(nan_start.states)) and np.all(np.isinf(nan_start.std))


def test_rejects_bad_settings():
    system = pushjax.table1_system("frictionless")
    cases = [
        (dict(noise=0.0), "ekf.noise"),
        (dict(noise=-1.0), "ekf.noise"),
        (dict(noise=math.nan), "ekf.noise"),
        (dict(noise="loud"), "ekf.noise"),
        (dict(process_noise=(0.0, -1e-3, 0.1, 0.1)), "ekf.process_noise.u"),
        (dict(process_noise=(0.0, 0.1, 0.1)), "ekf.process_noise"),
        (dict(process_noise=(0.0, 0.0, math.inf, 0.1)), "ekf.process_noise.omega"),
        (dict(initial_std=(0.01, 0.0, 0.5, 1.0)), "ekf.initial_std.u"),
        (dict(rtol=0.0), "ekf.rtol"),
        (dict(atol=-1.0), "ekf.atol"),
        (dict(max_steps=0), "ekf.max_steps"),
        (dict(max_steps=2.5), "ekf.max_steps"),
        (dict(contact="sliding"), "ekf.contact"),
    ]
    for options, where in cases:
        with pytest.raises(pushjax.InputError, match=where.replace(".", r"\.")):
            EKFEstimator(system, PUSH, **options)
    sliding = pushjax.PushSystem(pushjax.PAPER_HEPTAGON, edge=0, finger_radius=1.0, contact_mu=0.3)
    with pytest.raises(pushjax.InputError, match=r"ekf\.contact"):
        EKFEstimator(sliding, PUSH)
    # Rolling drops v_T: three numbers.
    rolling = pushjax.table1_system("rolling")
    assert EKFEstimator(rolling, PUSH).process_noise.shape == (3,)
    with pytest.raises(pushjax.InputError, match=r"ekf\.initial_std"):
        EKFEstimator(rolling, PUSH, initial_std=(0.01, 1.0, 0.5, 1.0))
    # It plugs into the trials like any estimator.
    config = pushjax.table1_config(
        "rolling", sensor=pushjax.AngleSensor(), estimator=EKFEstimator(rolling, PUSH)
    )
    assert config.contact == "rolling" and config.order == 3
