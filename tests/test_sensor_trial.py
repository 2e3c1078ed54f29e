"""The observer driven by the sampled sensor (zero-order hold), against the exact-s run
and against the one-sample step API `gho_step`."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pushjax

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def runs():
    exact = pushjax.table1_config("rolling")
    sensed = pushjax.table1_config("rolling", sensor=pushjax.AngleSensor(noise=0.0))
    trials = pushjax.table1_trials(exact, pushjax.PAPER_TABLE1[2], 2, jax.random.PRNGKey(5))
    return (
        trials,
        sensed,
        pushjax.run_trials(exact, trials, block=2),
        pushjax.run_trials(sensed, trials, block=2),
    )


def test_noise_free_sensor_matches_exact_measurements(runs):
    # A 2000 Hz zero-order hold delays the measurement by 0.25 ms on average: the
    # outcomes agree and the convergence times differ by a few ms at most.
    _, _, exact, sensed = runs
    np.testing.assert_array_equal(sensed.outcome, exact.outcome)
    conv = np.asarray(exact.converged)
    assert conv.any()
    np.testing.assert_allclose(
        np.asarray(sensed.convergence_time)[conv],
        np.asarray(exact.convergence_time)[conv],
        atol=5e-3,
    )
    assert np.asarray(sensed.t).shape[-1] == 3001  # the sensor's sample times


def test_step_api_reproduces_the_sampled_run(runs):
    # gho_step holds each reading for one sample period: 40 steps of it follow the
    # batch run's single solve with jump_ts at the sample times.
    trials, config, _, sensed = runs
    k = 0
    trial = jax.tree.map(lambda a: a[k], trials)
    obs = pushjax.GHOObserver(config.system, trial.push, float(trial.lam))
    record = jax.jit(lambda tr: pushjax.plant_record(config, tr))(trial)
    dt = 1.0 / config.sensor.rate
    step = jax.jit(lambda st, s: pushjax.gho_step(obs, st, s, dt))
    state = pushjax.gho_init(obs, trial.estimate0)
    for i in range(40):
        state = step(state, record.s_measured[i])
    np.testing.assert_allclose(float(state.time), 40 * dt, rtol=1e-12)
    u_batch = np.asarray(sensed.u_hat[k])[40]
    assert abs(float(state.estimate[1]) - u_batch) < 1e-6
    assert int(state.status) & int(pushjax.GHOStatus.FAILED) == 0
    assert jnp.isfinite(state.min_sigma)
