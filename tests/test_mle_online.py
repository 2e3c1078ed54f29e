"""On-line use of the maximum-likelihood estimator (`pushjax.mle_estimate`).

- Linearised updates, against the truth: over seeds, two-sided coverage of the last
  update's intervals of s₀, u₀ and of the final state (`check_coverage`); in Coulomb
  contact (the fixed-grid model), on exact readings, the event-driven simulator's truth.
- Both modes: causal (readings after a sample leave the estimates before it alone); a
  NaN reading or a starved solve gives a status, never a NaN.
- Consistency with the all-samples fit (`pushjax.mle_fit`), which is *not* independent:
  the refit's last update is the same restart as `mle_fit` (`_restart`, with
  `final_iterations`), so they must agree to round-off; the linearised mode ends one
  Gauss–Newton step from its linearisation, on the same residuals, so it must agree to
  a small fraction of a standard error. Their calibration against the truth is the
  coverage here (linearised) and in `test_mle.py` (`mle_fit`).
- The on-line edge bank reports the true edge, and estimates within their standard
  errors of the truth.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pushjax
from tests.mle_cases import DURATION, PUSH, U0_RANGE, batch_readings, check_coverage
from tests.mle_cases import readings as _readings

#: One compiled program per estimator setting (the estimator is a traced argument).
_fit = eqx.filter_jit(pushjax.mle_fit)
_estimate = eqx.filter_jit(pushjax.mle_estimate)
_estimates = eqx.filter_jit(jax.vmap(pushjax.mle_estimate, in_axes=(None, 0, None)))

#: Coverage trials of the linearised mode (`check_coverage`, as in `test_mle.py`).
NUM_TRIALS = 128


@pytest.fixture(scope="module")
def rolling():
    """Rolling contact, `DURATION` s of readings (σ = 0.5°), a start 2 cm off in u₀, and
    the all-samples fit from it (the refit's `update_interval` plays no part in a fit)."""
    system = pushjax.table1_system("rolling")
    x0, _, data = _readings(system, -0.7, DURATION, 0.5, jax.random.PRNGKey(2))
    guess = jnp.array([x0[0], 1.5, 0.0])
    fit = _fit(pushjax.MLEEstimator(system, PUSH), data, guess)
    return system, data, guess, fit


def test_linearised_online_updates_coulomb_contact():
    """Coulomb contact (μ_c = 0.3; the true push sticks throughout) updated on-line by
    linearisation, on exact readings from `pushjax.simulate` (the event-driven
    simulator, tolerances 1e-11), fitted with the fixed-grid model (`forward="grid"`,
    `pushjax.simulate_grid`): no failure, finite intervals, and the last estimate at
    the simulator's truth.

    The grid model's own error bounds the agreement: its readings differ from the
    simulator's at the true start by `model_error` (measured 4e-12 cm: while the
    contact sticks one classical Runge–Kutta step per sample is nearly exact; asserted
    below 1e-9), and a fit to exact readings moves by about that much (measured: 4e-11
    in the final state, 2e-12 cm in θ), so 1e-8 leaves a margin of a hundred or more;
    a wrong update (a sign, a stale linearisation) misses by 1e-3 or more. The events
    model's fits of Coulomb contact are checked in `test_mle_options.py` (support
    pressure); the on-line updates are the same code for either model."""
    system = pushjax.PushSystem(
        pushjax.PAPER_HEPTAGON, finger_radius=1.0, support_mu=0.3, contact_mu=0.3
    )
    x0, traj, data = _readings(system, 0.6, DURATION, 0.0, None)
    est = pushjax.MLEEstimator(
        system, PUSH, update_interval=0.05, online="linearised", forward="grid"
    )
    assert est.contact == "coulomb"
    grid = pushjax.simulate_grid(
        system, PUSH, x0, DURATION, num_samples=data.times.shape[0], substeps=est.grid_substeps
    )
    model_error = float(jnp.max(jnp.abs(grid.s - traj.s)))
    assert model_error < 1e-9, model_error
    guess = x0.at[1].set(1.5)
    run = _estimate(est, data, guess)
    assert int(run.status) == 0
    assert bool(jnp.all(jnp.isfinite(run.states)))
    # The last update's intervals (before the first update the std is inf: no data).
    assert np.all(np.isfinite(np.asarray(run.std[-1]))) and np.all(np.asarray(run.std[-1]) > 0)
    truth = np.array([traj.s[-1], traj.u[-1], traj.omega[-1], traj.v_T[-1]])
    np.testing.assert_allclose(np.asarray(run.states[-1]), truth, atol=1e-8)
    np.testing.assert_allclose(np.asarray(run.details.theta), np.asarray(x0[:2]), atol=1e-8)


def test_online_edge_bank_reports_the_true_edge_and_its_estimates():
    """The on-line bank over edges (2, 0) of a pentagon whose edges differ, on noisy
    readings (σ = 0.5°) pushed against edge 0: edge 0 at probability > 0.9, and the
    reported estimates (the last sample's state and θ) those of edge 0 against the
    simulator's truth: each within 4 of its own standard errors (measured: |z| ≤ 1.2;
    the bank's edge-2 lane, reported by mistake, would be off by 10 to 1353), and the
    state's u within 0.05 cm. Against the truth rather than against a known-edge run,
    which is the same code unbatched (and a second program to compile)."""
    poly = [[0.0, 0.0], [7.0, 0.0], [8.0, 4.0], [3.0, 7.5], [-1.5, 3.5]]
    base = pushjax.PushSystem(poly, edge=0, finger_radius=1.0, support_mu=0.3)
    push = pushjax.Push([0.0, 5.0], [[0.5, 0.0, 10.0]])
    u0 = 0.4 * float(base.u_lo) + 0.6 * float(base.u_hi)
    x0, traj, data = _readings(base, u0, 0.6, 0.5, jax.random.PRNGKey(5), push=push)
    bank = pushjax.MLEEstimator(base, push, edges=(2, 0), update_interval=0.1)
    run = _estimate(bank, data, jnp.full(4, jnp.nan))
    assert int(run.status) == 0
    assert int(run.edge) == 0
    probs = np.asarray(run.details.edge_probabilities)
    assert probs[1] > 0.9 and abs(probs.sum() - 1) < 1e-12
    truth = np.array([traj.s[-1], traj.u[-1], traj.omega[-1], traj.v_T[-1]])
    z_end = (np.asarray(run.states[-1]) - truth) / np.asarray(run.std[-1])
    assert np.all(np.abs(z_end) < 4), z_end
    z_theta = (np.asarray(run.details.theta) - np.asarray(x0[:2])) / np.asarray(
        run.details.theta_std
    )
    assert np.all(np.abs(z_theta) < 4), z_theta
    assert abs(float(run.states[-1, 1] - traj.u[-1])) < 0.05


def test_online_estimates_are_causal_and_end_at_the_full_fit(rolling):
    """Refit updates: the last update is `mle_fit`'s restart on the same samples (a
    consistency check, shared code: equal to 1e-6 cm and 1e-4 relative in the std);
    and causal."""
    system, data, guess, fit = rolling
    est = pushjax.MLEEstimator(system, PUSH, update_interval=0.02)
    run = _estimate(est, data, guess)
    assert int(run.status) == 0
    np.testing.assert_allclose(run.states[-1], fit.states[-1], atol=1e-6)
    np.testing.assert_allclose(run.std[-1], fit.states_std[-1], rtol=1e-4)
    # Changing the readings after sample 100 leaves the estimates up to sample 99 alone
    # (the update at 80 predicts to 119; samples 80..99 come from it).
    later = data._replace(s=data.s.at[100:].add(0.3))
    run2 = _estimate(est, later, guess)
    np.testing.assert_array_equal(run.states[:100], run2.states[:100])
    assert not np.allclose(run.states[-1], run2.states[-1])


def test_linearised_online_is_causal_ends_near_the_full_fit_and_reports_failures(rolling):
    """`online="linearised"` on the readings of the refit test above: the last estimate
    is one Gauss–Newton step from an estimate linearised at the second update, on the
    same residuals as the all-samples fit (not an independent solve: a consistency
    check, to 1% of a standard error); the estimates are causal; a NaN reading spoils
    only the updates from its sample on; and starved solves give a status, never a
    NaN. Its agreement with the truth: `test_linearised_intervals_cover_the_truth`."""
    system, data, guess, fit = rolling
    est = pushjax.MLEEstimator(system, PUSH, update_interval=0.02, online="linearised")
    run = _estimate(est, data, guess)
    assert int(run.status) == 0
    std = np.asarray(fit.states_std[-1])
    # Within 1% of a standard error (a GN step from 0.04 s of data: 0.2% at 0.12 s).
    assert np.all(np.abs(np.asarray(run.states[-1] - fit.states[-1])) < 1e-2 * std)
    np.testing.assert_allclose(run.std[-1], fit.states_std[-1], rtol=1e-2)
    theta_std = np.asarray(fit.theta_std)
    assert np.all(np.abs(np.asarray(run.details.theta - fit.theta)) < 1e-2 * theta_std)
    # Readings changed after sample 100 leave the estimates up to sample 99 alone.
    later = _estimate(est, data._replace(s=data.s.at[100:].add(0.3)), guess)
    np.testing.assert_array_equal(run.states[:100], later.states[:100])
    assert not np.allclose(run.states[-1], later.states[-1])
    # A NaN reading at sample 150 (update 3 covers 120..159): earlier updates stand.
    bad = _estimate(est, data._replace(s=data.s.at[150].set(jnp.nan)), guess)
    np.testing.assert_array_equal(run.states[:120], bad.states[:120])
    assert int(bad.flags) & int(pushjax.MLEStatus.FAILED)
    assert bool(jnp.all(jnp.isfinite(bad.states)))
    starved_est = pushjax.MLEEstimator(
        system, PUSH, update_interval=0.02, online="linearised", max_steps=2
    )
    starved = _estimate(starved_est, data, guess)
    assert int(starved.status) & int(pushjax.EstimatorStatus.FAILED)
    assert bool(jnp.all(jnp.isfinite(starved.states)))


def test_linearised_intervals_cover_the_truth():
    """The linearised mode's last update against the simulator's truth over
    `NUM_TRIALS` seeds (rolling contact, σ = 0.5°, u₀ evenly on `U0_RANGE`, started at
    rest mid-edge): two-sided coverage at 95% and 50% (`check_coverage`: intervals
    1.5x too wide fail each count at 50% with probability 0.90, 1/1.5x too narrow at
    95% with 0.98) of θ = (s₀, u₀) with `details.theta_std`, and of the final state
    (s, u, ω, v_T) with `std[-1]`."""
    system = pushjax.table1_system("rolling")
    u0s = np.linspace(*U0_RANGE, NUM_TRIALS)
    x0s, final, data = batch_readings(system, u0s, DURATION, 0.5, jax.random.PRNGKey(21))
    est = pushjax.MLEEstimator(system, PUSH, update_interval=0.02, online="linearised")
    runs = _estimates(est, data, jnp.full(4, jnp.nan))
    assert np.all(np.asarray(runs.status) == 0), np.asarray(runs.flags)
    z = (np.asarray(runs.details.theta) - np.asarray(x0s[:, :2])) / np.asarray(
        runs.details.theta_std
    )
    check_coverage(z, ("s0", "u0"), "linearised theta")
    z_end = (np.asarray(runs.states[:, -1]) - final) / np.asarray(runs.std[:, -1])
    check_coverage(z_end, ("s", "u", "omega", "v_T"), "linearised final state")
