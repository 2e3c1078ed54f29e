r"""The plant of a trial: its vector field, validity conditions, solve and sampled record.

The plant is the pushed object in the estimator's contact model (frictionless or
rolling), driven by the trial's finger motion. It is valid while the contact is on the
edge and $f_n \ge 0$; a terminal event on those conditions ends the solve at the end
of the step in which one is crossed (steps are a few ms; the outcome, not the exact
time, is what a trial counts); the condition that fired is the outcome, the first in
index order if several cross in the same step. In rolling contact a nominal friction cone
$|f_t| \le \mu_c f_n$ (`TrialConfig.cone_mu`; the plant itself is rolling-only) is
checked without a sampling grid, by integrating the squared excess.
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp

from .._estimators._base import FIRST_STEP, escape_distance, full_state
from .._model._dynamics import frictionless_vector_field, rolling_vector_field
from .._model._push import Push, finger_motion, jump_times
from .._sensing._angle_sensor import AngleSensor, measure_angles, sample_times
from .._simulation._solve import solve_fixed_mode
from .._types import Array
from ._trials import PlantOutcome, PlantRecord, Trial, TrialConfig

__all__ = ["plant_record"]

#: Indices of the terminal conditions (`conditions`): the plant's validity, then the
#: estimate escaping the edge, then the estimator's own stop condition.
EDGE_LO, EDGE_HI, SEPARATION, ESCAPE, STOP = range(5)


def plant_field(config: TrialConfig, push: Push, t, x):
    """`(dx/dt, contact force)` of the plant at time `t` (the estimator's contact model).

    Jitted on its own, as `_joint_field` is: a trial evaluates it in several traced
    places (its field, each event check diffrax traces, the outcome), and one trace
    serves them all. `t` is cast to a float64 array first, so that a Python number
    (the outcome's `t = 0`) does not make another trace.
    """
    return _plant_field(config, push, jnp.asarray(t, dtype=float), x)


@eqx.filter_jit
def _plant_field(config: TrialConfig, push: Push, t, x):
    _, v_F, a_F = finger_motion(push, t)
    if config.contact == "frictionless":
        return frictionless_vector_field(config.system, x, v_F, a_F)
    return rolling_vector_field(config.system, x, v_F, a_F)


def violation(config: TrialConfig, x, force) -> Array:
    """Plant validity, < 0 while it holds: the edge ends (cm) and f_n ≥ 0 (in units of g)."""
    sys = config.system
    return jnp.stack([sys.u_lo - x[1], x[1] - sys.u_hi, -force.normal / sys.gravity])


def cone_excess(config: TrialConfig, force) -> Array:
    """`(max(|f_t| - μ_c f_n, 0) / g)²` in rolling contact (0 in frictionless)."""
    if config.contact != "rolling":
        return jnp.zeros(())
    excess = jnp.abs(force.tangential) - config.cone_mu * force.normal
    return (jnp.maximum(excess, 0.0) / config.system.gravity) ** 2


def conditions(config: TrialConfig, push: Push, n: int, t, y, stop=None, escape=False) -> Array:
    """Terminal conditions, each < 0 while the trial runs, indexed `EDGE_LO`... `STOP`.

    The plant's validity (`violation`, the plant's state `y[:n]`); with `escape`, the
    estimate û at `y[n + 1]` escaping the edge (`escape_distance`); and with `stop`
    (a callable of `y`) the estimator's own stop condition.
    """
    x = y[:n]
    _, force = plant_field(config, push, t, x)
    value = violation(config, x, force)
    if escape:
        value = jnp.concatenate([value, escape_distance(config.system, y[n + 1])[None]])
    if stop is not None:
        value = jnp.concatenate([value, stop(y)[None]])
    return value


def event(config: TrialConfig, push: Push, n: int, stop=None, escape=False) -> diffrax.Event:
    """The terminal event on `conditions`: one condition function per condition, in
    their index order, so that the solution's `event_mask` says which ended the trial.

    No root finder: the trial ends at the end of the step in which a condition is
    crossed (a root finder's lineax solve does not trace inside `shard_map`). Outcomes
    need only which condition fired, not its exact time. Where several cross in the
    same step, the first in index order is the cause (diffrax's rule for `event_mask`):
    the plant's own validity before the estimator's escape and stop. All of them are
    evaluated from one `plant_field` call per point (XLA merges the identical calls),
    and reading the cause from the mask spares another evaluation at the end.
    """
    count = 3 + int(escape) + int(stop is not None)

    def cond_fn(i):
        def fn(t, y, args, **kwargs):
            return conditions(config, push, n, t, y, stop, escape)[i]

        return fn

    return diffrax.Event(tuple(cond_fn(i) for i in range(count)))


def solve(
    config: TrialConfig, rhs, y0, ts, event, jumps, max_steps=None, adjoint=None
) -> diffrax.Solution:
    """The trial's solve on `[0, duration]`: Tsit5, PID steps landing on `jumps`,
    saved at `ts` and at the end (the event time if `event` fired); `max_steps`
    defaults to the config's. `rhs(t, y, args)` is the vector field; `adjoint` is
    diffrax's (`solve_fixed_mode`)."""
    return solve_fixed_mode(
        diffrax.ODETerm(rhs),
        y0,
        0.0,
        config.duration,
        ts=ts,
        save_t1=True,
        jumps=jumps,
        event=event,
        dt0=FIRST_STEP,
        rtol=config.rtol,
        atol=config.atol,
        max_steps=config.max_steps if max_steps is None else max_steps,
        adjoint=adjoint,
    )


def finish(config: TrialConfig, sol, ts, n: int, width: int):
    """Final time/state, sanitised samples, the event's cause and whether the solve
    succeeded, from a solve with `event`. Samples past the end hold the final state.

    The cause is a boolean per condition (`EDGE_LO`...), True for the one whose event
    ended the solve (at most one); all False when none fired.
    """
    t_end = sol.ts[1][0]
    y_end = sol.ys[1][0]
    samples = sol.ys[0]
    t_ok = jnp.isfinite(t_end)
    t_end = jnp.where(t_ok, t_end, 0.0)
    valid = (ts <= t_end) & jnp.all(jnp.isfinite(samples), axis=-1)
    # The last valid sample stands in for a non-finite final state.
    last = jnp.maximum(jnp.sum(valid) - 1, 0)
    y_end = jnp.where(jnp.all(jnp.isfinite(y_end)), y_end, samples[last])
    y_end = jnp.where(jnp.isfinite(y_end), y_end, 0.0)
    samples = jnp.where(valid[:, None], samples, y_end[None, :width])
    fired = sol.result == diffrax.RESULTS.event_occurred
    cause = fired & jnp.stack(sol.event_mask)
    ok = (sol.result == diffrax.RESULTS.successful) & t_ok
    return t_end, y_end, samples, valid, cause, ok


def plant_outcome(config: TrialConfig, push: Push, x0, t_end, cause, ok) -> Array:
    """The `PlantOutcome` of a solve that ended at `t_end`; `cause` is `finish`'s
    (the plant's conditions first) and `ok` whether the solve otherwise succeeded."""
    on_edge = cause[EDGE_LO] | cause[EDGE_HI]
    outcome = jnp.where(
        on_edge,
        PlantOutcome.LEFT_EDGE,
        jnp.where(
            cause[SEPARATION],
            PlantOutcome.SEPARATED,
            jnp.where(ok & (t_end >= config.duration), PlantOutcome.COMPLETED, PlantOutcome.FAILED),
        ),
    )
    _, force0 = plant_field(config, push, 0.0, x0)
    invalid0 = jnp.max(violation(config, x0, force0)) >= 0
    return jnp.where(invalid0, PlantOutcome.INVALID_INITIAL, outcome).astype(jnp.int32)


def plant_record(config: TrialConfig, trial: Trial) -> PlantRecord:
    """The plant of `trial` sampled at the sensor's times (2000 Hz exact when no sensor).

    Same model and events as the trials; `s_measured` holds the sensor readings (noise
    and offset from `config.sensor`, keyed by `trial.key`). Pure and single-sample.
    """
    n = config.order
    push = trial.push
    sensor = config.sensor if config.sensor is not None else AngleSensor(noise=0.0)
    ts = sample_times(sensor, config.duration)

    def rhs(t, y, args):
        dx, force = plant_field(config, push, t, y[:n])
        return jnp.concatenate([dx, cone_excess(config, force)[None]])

    y0 = jnp.concatenate([trial.state0, jnp.zeros(1)])
    sol = solve(config, rhs, y0, ts, event(config, push, n), jump_times(push))
    t_end, y_end, samples, valid, cause, ok = finish(config, sol, ts, n, n + 1)
    outcome = plant_outcome(config, push, trial.state0, t_end, cause, ok)
    states = jax.vmap(lambda t, x: full_state(config.system, push, t, x))(ts, samples[:, :n])
    key = jax.random.wrap_key_data(trial.key)
    readings = measure_angles(sensor, config.system.finger_radius, states[:, 0], key)
    return PlantRecord(
        t=ts,
        states=states,
        s_measured=readings,
        valid=valid,
        outcome=outcome,
        end_time=t_end,
        cone_broken=y_end[n] > 0,
        num_steps=sol.stats["num_steps"],
    )
