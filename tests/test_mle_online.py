"""On-line use of the maximum-likelihood estimator (`pushjax.mle_estimate`), against
the all-samples fit (`pushjax.mle_fit`, an independent solve on the same readings).

- Refit updates: causal, and the last update equals the all-samples fit.
- Linearised updates: causal, within 1% of a standard error of the fit; in Coulomb
  contact, on exact readings, at the simulator's truth; a NaN reading or a starved
  solve gives a status, never a NaN.
- The on-line edge bank reports the true edge and the known edge's estimates.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pushjax
from tests.mle_cases import PUSH
from tests.mle_cases import readings as _readings


@pytest.fixture(scope="module")
def rolling():
    """Rolling contact, 0.12 s of readings (σ = 0.5°), a start 2 cm off in u₀, and the
    all-samples fit from it (the refit's `update_interval` plays no part in a fit)."""
    system = pushjax.table1_system("rolling")
    x0, _, data = _readings(system, -0.7, 0.12, 0.5, jax.random.PRNGKey(2))
    guess = jnp.array([x0[0], 1.5, 0.0])
    fit = jax.jit(lambda d: pushjax.mle_fit(pushjax.MLEEstimator(system, PUSH), d, guess))(data)
    return system, data, guess, fit


def test_linearised_online_updates_coulomb_contact():
    """Coulomb contact (μ_c = 0.3: the model is `pushjax.simulate`, with its stick–slip
    events; the true push sticks throughout) updated on-line by linearisation, on exact
    readings: no failure, finite intervals, and the last estimate at the simulator's
    truth (the fit's own error, ~1e-8 cm here, is far below the solver tolerances'
    1e-6). With noise, the rolling test below compares with the all-samples fit."""
    system = pushjax.PushSystem(
        pushjax.PAPER_HEPTAGON, finger_radius=1.0, support_mu=0.3, contact_mu=0.3
    )
    x0, traj, data = _readings(system, 0.6, 0.15, 0.0, None)
    est = pushjax.MLEEstimator(system, PUSH, update_interval=0.025, online="linearised")
    assert est.contact == "coulomb"
    guess = x0.at[1].set(1.5)
    run = jax.jit(lambda d: pushjax.mle_estimate(est, d, guess))(data)
    assert int(run.status) == 0
    assert bool(jnp.all(jnp.isfinite(run.states)))
    # The last update's intervals (before the first update the std is inf: no data).
    assert np.all(np.isfinite(np.asarray(run.std[-1]))) and np.all(np.asarray(run.std[-1]) > 0)
    truth = np.array([traj.s[-1], traj.u[-1], traj.omega[-1], traj.v_T[-1]])
    np.testing.assert_allclose(np.asarray(run.states[-1]), truth, atol=1e-6)
    np.testing.assert_allclose(np.asarray(run.details.theta), np.asarray(x0[:2]), atol=1e-6)


def test_online_edge_bank_reports_the_true_edge_and_its_estimates():
    poly = [[0.0, 0.0], [7.0, 0.0], [8.0, 4.0], [3.0, 7.5], [-1.5, 3.5]]
    base = pushjax.PushSystem(poly, edge=0, finger_radius=1.0, support_mu=0.3)
    push = pushjax.Push([0.0, 5.0], [[0.5, 0.0, 10.0]])
    u0 = 0.4 * float(base.u_lo) + 0.6 * float(base.u_hi)
    _, traj, data = _readings(base, u0, 0.6, 0.5, jax.random.PRNGKey(5), push=push)
    bank = pushjax.MLEEstimator(base, push, edges=(2, 0), update_interval=0.1)
    known = pushjax.MLEEstimator(base, push, update_interval=0.1)
    start = jnp.full(4, jnp.nan)
    run = jax.jit(lambda d: pushjax.mle_estimate(bank, d, start))(data)
    alone = jax.jit(lambda d: pushjax.mle_estimate(known, d, start))(data)
    assert int(run.edge) == 0
    probs = np.asarray(run.details.edge_probabilities)
    assert probs[1] > 0.9 and abs(probs.sum() - 1) < 1e-12
    np.testing.assert_allclose(run.states[-1], alone.states[-1], atol=1e-9)
    assert abs(float(run.states[-1, 1] - traj.u[-1])) < 0.05


def test_online_estimates_are_causal_and_end_at_the_full_fit(rolling):
    system, data, guess, fit = rolling
    est = pushjax.MLEEstimator(system, PUSH, update_interval=0.02)
    online = jax.jit(lambda d: pushjax.mle_estimate(est, d, guess))  # compiled once
    run = online(data)
    assert int(run.status) == 0
    np.testing.assert_allclose(run.states[-1], fit.states[-1], atol=1e-6)
    np.testing.assert_allclose(run.std[-1], fit.states_std[-1], rtol=1e-4)
    # Changing the readings after sample 100 leaves the estimates up to sample 99 alone
    # (the update at 80 predicts to 119; samples 80..99 come from it).
    later = data._replace(s=data.s.at[100:].add(0.3))
    run2 = online(later)
    np.testing.assert_array_equal(run.states[:100], run2.states[:100])
    assert not np.allclose(run.states[-1], run2.states[-1])


def test_linearised_online_is_causal_ends_near_the_full_fit_and_reports_failures(rolling):
    """`online="linearised"` on the readings of the refit test above: the last estimate
    is one Gauss–Newton step from an estimate linearised at the second update, so it
    equals the all-samples fit (an independent solve: `mle_fit`'s restart and 20 LM
    steps) to well below its standard error; its intervals are the fit's; the estimates are
    causal; a NaN reading spoils only the updates from its sample on; and starved
    solves give a status, never a NaN."""
    system, data, guess, fit = rolling

    def run_with(**options):
        est = pushjax.MLEEstimator(
            system, PUSH, update_interval=0.02, online="linearised", **options
        )
        return jax.jit(lambda d: pushjax.mle_estimate(est, d, guess))

    online = run_with()  # compiled once for the three data sets
    run = online(data)
    assert int(run.status) == 0
    std = np.asarray(fit.states_std[-1])
    # Within 1% of a standard error (a GN step from 0.04 s of data: 0.2% here).
    assert np.all(np.abs(np.asarray(run.states[-1] - fit.states[-1])) < 1e-2 * std)
    np.testing.assert_allclose(run.std[-1], fit.states_std[-1], rtol=1e-2)
    theta_std = np.asarray(fit.theta_std)
    assert np.all(np.abs(np.asarray(run.details.theta - fit.theta)) < 1e-2 * theta_std)
    # Readings changed after sample 100 leave the estimates up to sample 99 alone.
    later = online(data._replace(s=data.s.at[100:].add(0.3)))
    np.testing.assert_array_equal(run.states[:100], later.states[:100])
    assert not np.allclose(run.states[-1], later.states[-1])
    # A NaN reading at sample 150 (update 3 covers 120..159): earlier updates stand.
    bad = online(data._replace(s=data.s.at[150].set(jnp.nan)))
    np.testing.assert_array_equal(run.states[:120], bad.states[:120])
    assert int(bad.flags) & int(pushjax.MLEStatus.FAILED)
    assert bool(jnp.all(jnp.isfinite(bad.states)))
    starved = run_with(max_steps=2)(data)
    assert int(starved.status) & int(pushjax.EstimatorStatus.FAILED)
    assert bool(jnp.all(jnp.isfinite(starved.states)))
