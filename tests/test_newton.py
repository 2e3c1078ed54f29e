"""Zimmer's moving-window Newton estimator and the initial-pose solve.

Module: `pushjax._estimators._newton`.

References: the plant's own simulation (`plant_record`, with events, independent of the
estimator's window solves) for convergence; finite differences for the Gauss–Newton
Jacobian; the linearised (Cramér–Rao) covariance for the noisy initial pose.

Compile time dominates, so each contact compiles one batched trial function, shared by
the tests through `functools.cache`.
"""

import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pushjax
from pushjax import PAPER_HEPTAGON, Trial, TrialConfig, TrialOutcome
from pushjax._estimators._newton import (
    NewtonEstimator,
    NewtonStatus,
    initial_pose,
    window_residual,
)
from pushjax._experiments._newton_trial import _trial

# North at 5 cm/s with 10 cm/s² for 0.5 s (the trials stop there; the Jacobian test's
# window spans the acceleration jump).
PUSH = pushjax.Push([0.0, 5.0], [[0.5, 0.0, 10.0]])
DURATION = 0.5
SETTINGS = dict(window=0.1, stride=0.025, iterations=2)
NOISE_DEG = 0.5

# (u0, û0): errors of 1–3 cm with ω̂₀ = 0, as in the paper's Table 1. The moving window
# alone ("estimate") is local: its cases are ones from which the GHO observer also
# converges (benchmarks/newton_vs_gho.py); the initial pose ("pose") needs no guess.
POSE_CASES = [(1.0, 2.0), (0.5, -2.5)]
ESTIMATE_CASES = {
    "frictionless": [(1.0, -1.0), (-1.5, 0.0), (2.0, 0.5)],
    "rolling": [(1.0, 2.0), (-1.5, 0.0), (0.0, 2.5)],
}


def _system(contact):
    mu_c = 0.0 if contact == "frictionless" else math.inf
    return pushjax.PushSystem(PAPER_HEPTAGON, edge=0, finger_radius=1.0, contact_mu=mu_c)


def _state(contact, u):
    # At rest relative to the finger: n = (0, 1), so s = r π/2, ω = 0 and v_T = v_F·T = 0.
    return jnp.array([math.pi / 2, u, 0.0, 0.0])[: 4 if contact == "frictionless" else 3]


def _trials(contact, pairs):
    b = len(pairs)
    return Trial(
        push=jax.tree.map(lambda a: jnp.broadcast_to(a, (b, *a.shape)), PUSH),
        state0=jnp.stack([_state(contact, u) for u, _ in pairs]),
        estimate0=jnp.stack([_state(contact, uh) for _, uh in pairs]),
        lam=jnp.full(b, 10.0),
        key=jnp.zeros((b, 2), jnp.uint32),
    )


@functools.cache
def _run_batch(contact):
    """All trial cases of one contact, run in vmapped pairs (one compile per contact).

    Lanes: the pose cases, the estimate cases (padded to an even count), then a case
    with a NaN initial estimate beside a copy of the first estimate case, so that one
    pair of the vmapped batch holds a failing trial.
    """
    config = TrialConfig(_system(contact), duration=DURATION)
    pose, est = POSE_CASES, ESTIMATE_CASES[contact]
    pairs = pose + est
    pairs = pairs + [est[0]] * (len(pairs) % 2) + [(est[0][0], math.nan), est[0]]
    use_pose = np.array([True] * len(pose) + [False] * (len(pairs) - len(pose)))
    trials = _trials(contact, pairs)

    @eqx.filter_jit
    def run(trials, use_pose):
        def pair(block):
            return jax.vmap(lambda tr, p: _trial(config, tr, p, **SETTINGS))(*block)

        blocks = jax.tree.map(lambda a: a.reshape(-1, 2, *a.shape[1:]), (trials, use_pose))
        out = jax.lax.map(pair, blocks)
        return jax.tree.map(lambda a: a.reshape(-1, *a.shape[2:]), out)

    result, details = run(trials, jnp.asarray(use_pose))
    return pairs, use_pose, jax.tree.map(np.asarray, result), jax.tree.map(np.asarray, details)


@pytest.mark.parametrize("contact", ["frictionless", "rolling"])
def test_converges_on_noise_free_data(contact):
    pairs, use_pose, result, details = _run_batch(contact)
    cases = len(POSE_CASES) + len(ESTIMATE_CASES[contact])
    for k in range(cases):
        label = f"{contact} u0={pairs[k][0]} û0={pairs[k][1]} pose={use_pose[k]}"
        assert result.outcome[k] == TrialOutcome.CONVERGED, label
        assert details.status[k] == NewtonStatus.OK, label
        # Noise-free: the estimator's and the plant's solves (rtol = atol = 1e-8) agree
        # to ~1e-8 cm in s, which the window's conditioning in u magnifies (as below).
        assert result.final_error[k] < 1e-5, label
        # The first fit lands at the end of the first window (0.1 s); with the initial
        # pose it is already converged there.
        limit = 0.1 + 2 * SETTINGS["stride"] if use_pose[k] else 0.45
        assert result.convergence_time[k] <= limit, label
    # The initial pose (solved on the first window for every lane) on exact data, to
    # the accuracy of the plant's own solve (rtol = atol = 1e-8; early in the push
    # ∂s/∂u₀ grows only like t², so this is ~1e-6 cm in u₀).
    u0 = np.array([u for u, _ in pairs[:cases]])
    np.testing.assert_allclose(details.pose.u[:cases], u0, atol=1e-5)
    assert np.all(details.pose.status[:cases] == NewtonStatus.OK)


@pytest.mark.parametrize("contact", ["frictionless", "rolling"])
def test_failed_trial_does_not_poison_its_vmapped_neighbour(contact):
    pairs, _, result, details = _run_batch(contact)
    cases = len(POSE_CASES) + len(ESTIMATE_CASES[contact])
    bad, twin, first = len(pairs) - 2, len(pairs) - 1, len(POSE_CASES)
    assert bad % 2 == 0 and bad >= cases  # the NaN lane and its twin share one pair
    assert result.outcome[bad] == TrialOutcome.FAILED
    assert details.status[bad] & NewtonStatus.FAILED
    for leaf in jax.tree.leaves((result, details)):
        if np.issubdtype(leaf.dtype, np.floating):
            assert not np.any(np.isnan(leaf))
    # The twin (beside the NaN lane) equals the same trial in another pair.
    for name in ("u_hat", "omega_hat", "v_T_hat", "convergence_time"):
        np.testing.assert_array_equal(getattr(result, name)[twin], getattr(result, name)[first])


def test_window_jacobian_matches_finite_differences():
    system = _system("frictionless")
    # Tight tolerances, so that central differences of the adaptive solve are smooth.
    est = NewtonEstimator(system, PUSH, window=0.05, stride=0.01, rtol=1e-12, atol=1e-12)
    j = 920  # t = 0.46 s: the window spans the acceleration jump at 0.5 s
    x0 = jnp.array([1.70, 0.8, 0.9, -0.3])
    s = jnp.zeros(est.window + 1)
    valid = jnp.ones(est.window + 1, bool)

    def residual(x):
        r = window_residual(est, x, j, s, valid)[0]
        return r, r

    # One compiled function gives both the residual and its Jacobian.
    both = jax.jit(jax.jacfwd(residual, has_aux=True))
    jac = both(x0)[0]
    h = 1e-5
    fd = [(both(x0 + h * e)[1] - both(x0 - h * e)[1]) / (2 * h) for e in jnp.eye(4)]
    fd = jnp.stack(fd, axis=1)
    scale = jnp.max(jnp.abs(jac), axis=0)
    assert jnp.all(scale > 0)
    # The solve's error (1e-12) over the step h = 1e-5 is ~1e-7 in the difference
    # quotient, and the truncation error ~h² is smaller still.
    np.testing.assert_allclose(jac / scale, fd / scale, atol=1e-6)


def test_initial_pose_noise_matches_linearised_covariance():
    """Rolling contact, u₀ = 1 cm, σ = 0.5°: z = (û₀ - u₀)/σ̂_u over seeds is ~N(0, 1)."""
    system = _system("rolling")
    est = NewtonEstimator(system, PUSH, window=0.1)
    pairs, _, result, _ = _run_batch("rolling")
    k = len(POSE_CASES)  # an exact trajectory from u₀ = 1 (the first estimate case)
    u0 = pairs[k][0]
    s_true = jnp.asarray(result.s[k, : est.window + 1])
    r = float(system.finger_radius)
    seeds = 32
    noise = jax.random.normal(jax.random.key(0), (seeds, s_true.shape[0]))
    sigma = jnp.concatenate([jnp.zeros(1), jnp.full(seeds, r * math.radians(NOISE_DEG))])
    noise = jnp.concatenate([jnp.zeros((1, s_true.shape[0])), noise])

    @eqx.debug.assert_max_traces(max_traces=1)
    def solve(s):
        return initial_pose(est, s, starts=4)

    poses = jax.jit(lambda n, sd: jax.lax.map(solve, s_true + sd[:, None] * n))(noise, sigma)
    assert abs(float(poses.u[0]) - u0) < 1e-6  # the noise-free lane: solve accuracy
    assert np.all(np.asarray(poses.status[1:]) == NewtonStatus.OK)
    z = np.asarray((poses.u[1:] - u0) / poses.u_std[1:])
    assert abs(z.mean()) < 6 / math.sqrt(seeds)
    # The sample standard deviation of N(0, 1) over 32 draws: 1 ± 0.13 (one sigma).
    assert 0.5 < z.std() < 1.6
    # The noise bound itself: every error within 6 standard errors.
    assert np.all(np.abs(z) < 6)


def test_rejects_bad_settings():
    system = _system("frictionless")
    with pytest.raises(ValueError, match="window"):
        NewtonEstimator(system, PUSH, window=0.0005)
    with pytest.raises(ValueError, match="stride"):
        NewtonEstimator(system, PUSH, window=0.05, stride=0.1)
    with pytest.raises(ValueError, match="iterations"):
        NewtonEstimator(system, PUSH, iterations=0)
    with pytest.raises(ValueError, match="contact"):
        NewtonEstimator(pushjax.PushSystem(PAPER_HEPTAGON, contact_mu=0.3), PUSH)
    with pytest.raises(ValueError, match="contact"):
        NewtonEstimator(system, PUSH, contact="sliding")
    assert NewtonStatus(NewtonStatus.DIVERGED | NewtonStatus.OUTSIDE_EDGE).label == (
        "outside_edge|diverged"
    )


#: The window-fit test's plant: `pushjax.simulate` (events, its own adaptive solve,
#: rtol = atol = 1e-12) at the estimator's sample times, t = 0 .. 0.15 s at 2000 Hz.
WINDOW_START, WINDOW_SAMPLES, WINDOW_RECORD = 100, 200, 301
WARM_START_OFFSET = np.array([0.0, 0.1, 0.1, 0.1])  # cm, cm, rad/s, cm/s


def _plant_states(x0):
    system = _system("frictionless")
    traj = pushjax.simulate(system, PUSH, jnp.asarray(x0), (WINDOW_RECORD - 1) / 2000.0,
                            num_samples=WINDOW_RECORD, rtol=1e-12, atol=1e-12)  # fmt: skip
    return np.stack([traj.s, traj.u, traj.omega, traj.v_T], axis=1)


@functools.cache
def _window_sensitivity():
    """The plant's record and, by central differences of `pushjax.simulate` in the
    initial state x₀ (independent of the estimator and its Jacobian), the window's
    output Jacobian J = ∂s(t_j..t_{j+W})/∂x₀ and Φ = ∂x(t_{j+W})/∂x₀.

    Returns `(states, gain)` with gain_k = ‖row k of Φ J⁺‖₂: to first order an error
    Δx at the window's end that changes the window's outputs by Δr has
    |Δx_k| <= gain_k ‖Δr‖₂ (Cauchy–Schwarz on Δx = Φ J⁺ Δr, J of full column rank;
    Φ J⁺ does not depend on where the state is parametrised, since ∂x_j/∂x₀ is
    invertible). h = 1e-5: the solve's 1e-12 over h is 1e-7 per entry, the truncation
    ~h² smaller still."""
    system = _system("frictionless")
    x0 = np.asarray(pushjax.initial_state(system, PUSH, 0.5, math.pi / 2))
    states = _plant_states(x0)
    j, w, h = WINDOW_START, WINDOW_SAMPLES, 1e-5
    cols = [(_plant_states(x0 + h * e) - _plant_states(x0 - h * e)) / (2 * h) for e in np.eye(4)]
    J = np.stack([c[j : j + w + 1, 0] for c in cols], axis=1)
    Phi = np.stack([c[j + w] for c in cols], axis=1)
    sigma = np.linalg.svd(J, compute_uv=False)
    assert 0 < sigma[-1] < 1e-3 * sigma[-2]  # the flat v_T direction (measured 1.3e-4)
    return states, np.linalg.norm(Phi @ np.linalg.pinv(J), axis=1)


@pytest.mark.parametrize("solver", ["projected", "optimistix"])
def test_window_fit_recovers_the_simulated_state(solver):
    """One window of exact contact samples from `pushjax.simulate` (not the estimator's
    own window solve), fitted from a warm-start-sized guess (0.1 cm, 0.1 rad/s, 0.1
    cm/s off): the state at the window's end is the simulated one, with either solver,
    as closely as the fit's own residual allows.

    Over 0.1 s the window's Jacobian has singular values ~15, 0.5, 0.02 and 2e-6 (the
    flat v_T direction), so a residual ‖r̂‖ leaves the end state determined only to
    gain_k ‖r̂‖ (`_window_sensitivity`): 0.2, 10, 13 and 120 times ‖r̂‖ in s, u, ω, v_T."""
    system = _system("frictionless")
    est = NewtonEstimator(
        system,
        PUSH,
        window=0.1,
        iterations=20,
        solver=solver,
        damping=1e-3,
        rtol=1e-11,
        atol=1e-11,
    )
    states, gain = _window_sensitivity()
    j, w = WINDOW_START, est.window
    assert w == WINDOW_SAMPLES
    guess = jnp.asarray(states[j] + WARM_START_OFFSET)
    state = pushjax.newton_init(est, guess)._replace(index=jnp.asarray(j, jnp.int32))
    window = jnp.asarray(states[j : j + w + 1, 0])
    new, _ = jax.jit(lambda st, s: pushjax.newton_step(est, st, s, jnp.ones(w + 1, bool)))(
        state, window
    )
    assert int(new.status) == NewtonStatus.OK
    err = np.abs(np.asarray(new.estimate) - states[j + w])
    # ‖Δr‖ <= ‖r̂‖ + ‖r*‖: the fit's residual (RMS cost × √(W + 1)) and that of the true
    # start, the two solves' disagreement (rtol 1e-11 and 1e-12 on s ~ 1.6 cm, 2e-11 cm
    # a sample). Factor 4 over the first-order bound: the valley curves along v_T, and
    # the measured errors are up to 2.7 times the linear bound (projected, whose steps
    # stop ~20x further up the valley than optimistix's) and 1.0 times (optimistix).
    residual = float(new.cost) * math.sqrt(w + 1) + 2e-11 * math.sqrt(w + 1)
    assert np.all(err <= 4 * gain * residual), (solver, err, gain * residual)
    # And the fit learned from the window: it removes at least 90% of the warm-start
    # offset (0.1 in u, ω and v_T) from the end state, whose error the guess would
    # leave of that order (the first-order bound alone passes a fit that never moved,
    # if its residual is large). Measured: 93% (projected, v_T) to 99.99%.
    assert np.all(err[1:] < 0.1 * WARM_START_OFFSET[1:]), (solver, err)


def test_rejects_unknown_solver():
    with pytest.raises(ValueError, match="newton.solver"):
        NewtonEstimator(_system("frictionless"), PUSH, solver="bfgs")
