r"""Observer trials and the paper's Table 1: trial generation, batched execution, outcomes.

A *trial* is one push of the plant from a true initial state, observed from an initial
estimate. `gho_trial` runs one (pure, single-sample); `run_trials` runs a batch:
vmapped over blocks of trials, the blocks in sequence on each device, and the batch
sharded over all local devices (`jax.shard_map` on a 1-D mesh; one device works too).
`table1` generates and runs the paper's six rows and counts outcomes.

**Exact measurements** (`TrialConfig.sensor is None`). The plant and the observer are
one diffrax ODE, $y = (x, \hat x, I_{\text{near}}, I_{\text{guard}}, I_{\text{cone}})$:
Tsit5, adaptive PID steps (`rtol`, `atol`) that land on the push's acceleration jumps,
and a terminal event for the plant's validity (the contact reaching an end of the
edge, or $f_n$ reaching 0), which ends the trial at the end of the step in which it
occurs (steps are a few ms; the outcome, not the exact time, is what is counted). The
observer is driven by the plant's own $s(t)$. The three integrals measure, without a
sampling grid, whether the observer came near the singular set of $\partial\Phi/\partial x$
($I = \int (1 - \sigma/\theta)_+^2\,dt$, positive iff $\sigma < \theta$ at some
evaluation) and whether the rolling contact force left a nominal friction cone
$|f_t| \le \mu_c f_n$ (`cone_mu`, the plant itself is rolling-only).

**Sensor model** (`TrialConfig.sensor` an `AngleSensor`). The plant is solved first
(same events), sampled at the sensor rate; the readings get noise and offset; the
observer is then solved alone with a zero-order hold of the readings, its steps
landing exactly on every sample time (`jump_ts`), so each held value drives the
observer over its own interval and no step straddles a jump.

**Outcomes** (`TrialOutcome`, one per trial, in this priority): `FAILED` (the solve gave
up: too many steps, or a non-finite state), `SINGULAR` (the plain observer reached the
singular set of $\partial\Phi/\partial x$, where it is undefined: a terminal event on
its integral $I_{\text{guard}}$, see `pushjax.GHOObserver`), `LEFT_EDGE` and
`SEPARATED` (the *true* contact left the edge or lost contact before the horizon: the
trial does not count as a success even if the estimate had converged), then
`CONVERGED` or `DIVERGED`. An observer whose estimate $\hat u$ runs more than
`ESCAPE_EDGES` edge lengths off the contact edge is stopped there and is `DIVERGED`
(flag `ESCAPED`): left alone it runs off to infinity in finite time. Converged means
$|\hat u - u| <$ `tolerance` from some time on until the horizon; the convergence time is the first
such time (the last crossing of the tolerance, interpolated linearly between samples).
Flags beside the outcome: `cone_broken`, and the observer's `GHOStatus`
(`NEAR_SINGULAR`, `GUARDED`, `ESCAPED`, `FAILED`).

**The Newton estimator.** `run_trials(..., estimator="newton")` calls
`pushjax._newton.newton_trial`, with the same signature and
result as `gho_trial`:

    def newton_trial(config: TrialConfig, trial: Trial) -> TrialResult

pure and single-sample (vmapped and sharded by `run_trials` exactly as `gho_trial`).
`plant_record(config, trial)` gives it the sampled plant and the sensor readings
(noise-free at 2000 Hz when `config.sensor is None`), and `trial_result(config,
record, estimates, observer_status, num_steps)` turns its `(K, 4)` estimates
`(s, u, ω, v_T)` at `record.t` into a `TrialResult` with the same convergence rules.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import threading
from collections.abc import Callable
from typing import NamedTuple

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from .._estimators._gho import GHOObserver, GHOStatus, gho_vector_field
from .._model._dynamics import contact_frame, frictionless_vector_field, rolling_vector_field
from .._model._paper import PAPER_HEPTAGON
from .._model._push import Push, finger_motion, jump_times
from .._model._system import PushSystem
from .._sensing._angle_sensor import AngleSensor, held_sample, measure_angles, sample_times
from .._types import Array

__all__ = [
    "ESCAPE_EDGES",
    "PAPER_TABLE1",
    "PlantRecord",
    "Table1Row",
    "Trial",
    "TrialConfig",
    "TrialOutcome",
    "TrialResult",
    "gho_trial",
    "make_trials",
    "plant_record",
    "row_summary",
    "run_trials",
    "table1",
    "table1_config",
    "table1_system",
    "table1_trials",
    "trial_result",
    "figure1_trial",
]


class TrialOutcome(enum.IntEnum):
    """How a trial ended (exclusive; see the module docs for the priority)."""

    CONVERGED = 0
    DIVERGED = 1  # the plant stayed valid to the horizon but |û - u| did not settle
    LEFT_EDGE = 2  # the true contact reached an end of the edge before the horizon
    SEPARATED = 3  # the true contact force reached f_n = 0 before the horizon
    SINGULAR = 4  # the plain observer reached the singular set of ∂Φ/∂x and stopped
    FAILED = 5  # the solve gave up (max steps / non-finite)

    @property
    def label(self) -> str:
        return self.name.lower()


class _Plant(enum.IntEnum):
    COMPLETED = 0
    LEFT_EDGE = 1
    SEPARATED = 2
    FAILED = 3
    STOPPED = 4  # the record ends early because the observer stopped (SINGULAR, ESCAPED)


class TrialConfig(eqx.Module):
    """Settings shared by a batch of trials (an immutable pytree).

    **Arguments**

    - `system`: the `PushSystem`; `contact` (`"frictionless"`/`"rolling"`) defaults
      from its `contact_mu`.
    - `duration`: horizon, s (default 1.5, the paper's).
    - `tolerance`: convergence tolerance on |û - u|, cm (default 0.05).
    - `num_saves`: samples of the exact-measurement trajectories on `[0, duration]`
      (default 1501, every 1 ms); with a sensor, the sample times are used instead.
    - `sensor`: `None` (exact s) or an `AngleSensor`.
    - `cone_mu`: nominal μ_c for the rolling-cone check (default 1.0).
    - `rtol`, `atol`: diffrax tolerances (default 1e-8); `max_steps` (default 20000).
    - `inverse`, `map_inputs`, `guard`, `damping`, `damping_threshold`,
      `near_singular`: passed to `GHOObserver`.
    """

    system: PushSystem
    observer: GHOObserver
    tolerance: Array
    cone_mu: Array
    sensor: AngleSensor | None
    contact: str = eqx.field(static=True)
    duration: float = eqx.field(static=True)
    num_saves: int = eqx.field(static=True)
    rtol: float = eqx.field(static=True)
    atol: float = eqx.field(static=True)
    max_steps: int = eqx.field(static=True)

    def __init__(
        self,
        system: PushSystem,
        *,
        contact: str | None = None,
        duration: float = 1.5,
        tolerance: float = 0.05,
        num_saves: int = 1501,
        sensor: AngleSensor | None = None,
        cone_mu: float = 1.0,
        rtol: float = 1e-8,
        atol: float = 1e-8,
        max_steps: int = 20000,
        inverse: str = "plain",
        map_inputs: str = "drift",
        guard: float = 1e-8,
        damping: float = 0.05,
        damping_threshold: float = 0.05,
        near_singular: float = 0.02,
    ):
        observer = GHOObserver(
            system,
            Push([0.0, 0.0]),
            0.0,
            contact=contact,
            inverse=inverse,
            map_inputs=map_inputs,
            guard=guard,
            damping=damping,
            damping_threshold=damping_threshold,
            near_singular=near_singular,
        )
        duration = float(duration)
        if not (math.isfinite(duration) and duration > 0):
            raise ValueError(f"duration: must be a finite number > 0 s, got {duration!r}")
        tolerance = float(tolerance)
        if not (math.isfinite(tolerance) and tolerance > 0):
            raise ValueError(f"tolerance: must be a finite number > 0 cm, got {tolerance!r}")
        if int(num_saves) != num_saves or num_saves < 2:
            raise ValueError(f"num_saves: must be an integer >= 2, got {num_saves!r}")
        for name, value in [("rtol", rtol), ("atol", atol)]:
            if not (math.isfinite(float(value)) and float(value) > 0):
                raise ValueError(f"{name}: must be a finite number > 0, got {value!r}")
        cone_mu = float(cone_mu)
        if not cone_mu > 0:
            raise ValueError(f"cone_mu: must be > 0, got {cone_mu!r}")
        if sensor is not None and not isinstance(sensor, AngleSensor):
            raise ValueError(f"sensor: must be None or an AngleSensor, got {sensor!r}")
        self.system = system
        self.observer = observer
        self.tolerance = jnp.asarray(tolerance)
        self.cone_mu = jnp.asarray(cone_mu)
        self.sensor = sensor
        self.contact = observer.contact
        self.duration = duration
        self.num_saves = int(num_saves)
        self.rtol = float(rtol)
        self.atol = float(atol)
        self.max_steps = int(max_steps)

    @property
    def order(self) -> int:
        return self.observer.order

    def replace(self, **changes) -> TrialConfig:
        """A copy with some constructor arguments changed (re-validated)."""
        obs = self.observer
        kwargs = dict(
            contact=self.contact,
            duration=self.duration,
            tolerance=float(self.tolerance),
            num_saves=self.num_saves,
            sensor=self.sensor,
            cone_mu=float(self.cone_mu),
            rtol=self.rtol,
            atol=self.atol,
            max_steps=self.max_steps,
            inverse=obs.inverse,
            map_inputs=obs.map_inputs,
            guard=float(obs.guard),
            damping=float(obs.damping),
            damping_threshold=float(obs.damping_threshold),
            near_singular=float(obs.near_singular),
        )
        system = changes.pop("system", self.system)
        unknown = set(changes) - set(kwargs)
        if unknown:
            raise TypeError(f"unknown TrialConfig fields: {sorted(unknown)}")
        kwargs.update(changes)
        return TrialConfig(system, **kwargs)


class Trial(NamedTuple):
    """One trial (or a batch: every leaf with a leading trial axis).

    - `push`: the finger motion, a `Push` (all trials of a batch with the same number
      of acceleration segments).
    - `state0`: true initial state, `(n,)`: `(s, u, ω, v_T)` frictionless, `(s, u, ω)`
      rolling.
    - `estimate0`: the observer's initial estimate, `(n,)`.
    - `lam`: the GHO λ (1/s).
    - `key`: `(2,)` uint32 PRNG key data for the sensor noise.
    """

    push: Push
    state0: Array
    estimate0: Array
    lam: Array
    key: Array


class TrialResult(NamedTuple):
    """Result of one trial (leading trial axis when batched). Shared by all estimators.

    Trajectories `(K,)` at times `t`: `s, u, omega, v_T` (truth) and `s_hat, u_hat,
    omega_hat, v_T_hat` (estimate); `valid` marks samples where the plant model held
    (later samples repeat the last valid values). Scalars: `outcome`
    (`TrialOutcome`), `converged`, `convergence_time` (s; inf if not converged),
    `final_error` (|û - u| at the last valid sample, cm), `rms_error` (RMS of û - u over
    the last third of the valid time, cm), `end_time` (when the plant model stopped
    holding, s), `cone_broken`, `observer_status` (`GHOStatus` flags), `num_steps`.
    """

    t: Array
    s: Array
    u: Array
    omega: Array
    v_T: Array
    s_hat: Array
    u_hat: Array
    omega_hat: Array
    v_T_hat: Array
    valid: Array
    outcome: Array
    converged: Array
    convergence_time: Array
    final_error: Array
    rms_error: Array
    end_time: Array
    cone_broken: Array
    observer_status: Array
    num_steps: Array


class PlantRecord(NamedTuple):
    """The plant of one trial sampled at `t` `(K,)`: `states` `(K, 4)` = `(s, u, ω, v_T)`,
    `s_measured` `(K,)` (sensor readings, cm), `valid`, `outcome` (`_Plant`),
    `end_time`, `cone_broken`, `num_steps`."""

    t: Array
    states: Array
    s_measured: Array
    valid: Array
    outcome: Array
    end_time: Array
    cone_broken: Array
    num_steps: Array


# -- single trials ------------------------------------------------------------------------


def _observer(config: TrialConfig, trial: Trial) -> GHOObserver:
    return eqx.tree_at(lambda o: (o.push, o.lam), config.observer, (trial.push, trial.lam))


def _plant(config: TrialConfig, push: Push, t, x):
    _, v_F, a_F = finger_motion(push, t)
    if config.contact == "frictionless":
        return frictionless_vector_field(config.system, x, v_F, a_F)
    return rolling_vector_field(config.system, x, v_F, a_F)


def _violation(config: TrialConfig, x, force) -> Array:
    """Plant validity, < 0 while it holds: the edge ends (cm) and f_n ≥ 0 (in units of g)."""
    sys = config.system
    return jnp.stack([sys.u_lo - x[1], x[1] - sys.u_hi, -force.normal / sys.gravity])


_TINY = 1e-30  # the guard integral is exactly 0 until σ drops below its threshold

#: The observer is stopped (`GHOStatus.ESCAPED`, outcome `diverged`) once its estimate
#: û is more than this many edge lengths beyond an end of the contact edge: it has left
#: the model's domain and, left alone, runs off to infinity in finite time (measured:
#: û from -1.9 to -93 cm in 70 ms), which exhausts the solver's steps.
ESCAPE_EDGES = 2.0


def _escape(config: TrialConfig, u_hat) -> Array:
    """< 0 while û is within `ESCAPE_EDGES` edge lengths of the contact edge (cm)."""
    sys = config.system
    length = sys.u_hi - sys.u_lo
    return jnp.abs(u_hat - 0.5 * (sys.u_lo + sys.u_hi)) - (0.5 + ESCAPE_EDGES) * length


def _below(sigma, threshold) -> Array:
    """`(1 - σ/θ)₊²`: zero unless σ < θ, C¹ (a smooth indicator to integrate)."""
    return jnp.maximum(1.0 - sigma / threshold, 0.0) ** 2


def _cone_excess(config: TrialConfig, force) -> Array:
    if config.contact != "rolling":
        return jnp.zeros(())
    excess = jnp.abs(force.tangential) - config.cone_mu * force.normal
    return (jnp.maximum(excess, 0.0) / config.system.gravity) ** 2


def _full_state(config: TrialConfig, push: Push, t, x) -> Array:
    """`(s, u, ω, v_T)`: rolling fills in the no-slip `v_T = v_FT + d ω`."""
    if x.shape[-1] == 4:
        return x
    v_F = finger_motion(push, t)[1]
    v_T = jnp.dot(v_F, contact_frame(config.system, x[0])[2]) + config.system.d * x[2]
    return jnp.concatenate([x, v_T[None]])


def _conditions(
    config: TrialConfig, push: Push, n: int, guard_index, t, y, observer: bool = False
) -> Array:
    """Terminal conditions, each < 0 while the trial runs: the plant's validity
    (`_violation`, indices 0-2), with `observer` the estimate escaping (`_escape`,
    index 3, û at `y[n + 1]`), and, for the plain GHO, its guard integral at
    `y[guard_index]` becoming positive (σ reached `singular`, last)."""
    x = y[:n]
    _, force = _plant(config, push, t, x)
    value = _violation(config, x, force)
    if observer:
        value = jnp.concatenate([value, _escape(config, y[n + 1])[None]])
    if guard_index is not None:
        value = jnp.concatenate([value, (y[guard_index] - _TINY)[None]])
    return value


def _event(
    config: TrialConfig,
    push: Push,
    n: int,
    guard_index: int | None = None,
    observer: bool = False,
):
    def cond_fn(t, y, args, **kwargs):
        return jnp.max(_conditions(config, push, n, guard_index, t, y, observer))

    # No root finder: the trial ends at the end of the step in which a condition is
    # crossed (a root finder's lineax solve does not trace inside `shard_map`). Outcomes
    # need only which condition fired, not its exact time.
    return diffrax.Event(cond_fn)


def _solve(config, term, y0, ts, event, jumps, max_steps=None):
    """Tsit5 on `[0, duration]` with PID steps landing on `jumps`, saving at `ts` and
    at the end (the event time if `event` fired); `max_steps` defaults to the config's."""
    return diffrax.diffeqsolve(
        term,
        diffrax.Tsit5(),
        0.0,
        config.duration,
        1e-4,
        y0,
        saveat=diffrax.SaveAt(subs=[diffrax.SubSaveAt(ts=ts), diffrax.SubSaveAt(t1=True)]),
        stepsize_controller=diffrax.PIDController(
            rtol=config.rtol, atol=config.atol, jump_ts=jumps
        ),
        event=event,
        max_steps=config.max_steps if max_steps is None else max_steps,
        throw=False,
    )


def _finish(config: TrialConfig, sol, ts, n: int, width: int):
    """Final time/state, plant outcome and sanitised samples from a solve with events."""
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
    event = sol.result == diffrax.RESULTS.event_occurred
    ok = (sol.result == diffrax.RESULTS.successful) & t_ok
    return t_end, y_end, samples, valid, event, ok


def _plant_outcome(config, push, t_end, x_end, event, ok):
    _, force = _plant(config, push, t_end, x_end)
    which = jnp.argmax(_violation(config, x_end, force))
    on_edge = which < 2
    return jnp.where(
        event,
        jnp.where(on_edge, _Plant.LEFT_EDGE, _Plant.SEPARATED),
        jnp.where(ok & (t_end >= config.duration), _Plant.COMPLETED, _Plant.FAILED),
    ).astype(jnp.int32)


def _starts_invalid(config, push, x0):
    _, force = _plant(config, push, 0.0, x0)
    return jnp.max(_violation(config, x0, force)) >= 0


def _exact_trial(config: TrialConfig, trial: Trial) -> TrialResult:
    n = config.order
    obs = _observer(config, trial)
    push = trial.push
    near_th, guard_th = obs.near_singular, obs.guard_threshold

    def rhs(t, y, args):
        x, x_hat = y[:n], y[n : 2 * n]
        dx, force = _plant(config, push, t, x)
        dx_hat, corr = gho_vector_field(obs, t, x_hat, x[0])
        # With zero gain there is no correction, hence no singularity to report.
        active = obs.lam > 0
        extra = jnp.stack(
            [
                jnp.where(active, _below(corr.sigma, near_th), 0.0),
                jnp.where(active, _below(corr.sigma, guard_th), 0.0),
                _cone_excess(config, force),
            ]
        )
        return jnp.concatenate([dx, dx_hat, extra])

    ts = jnp.linspace(0.0, config.duration, config.num_saves)
    y0 = jnp.concatenate([trial.state0, trial.estimate0, jnp.zeros(3)])
    plain = config.observer.inverse == "plain"
    guard_index = 2 * n + 1 if plain else None
    # Steps land on the finger's acceleration jumps (the field is discontinuous there).
    sol = _solve(
        config,
        diffrax.ODETerm(rhs),
        y0,
        ts,
        _event(config, push, n, guard_index, observer=True),
        jump_times(push),
    )
    t_end, y_end, samples, valid, event, ok = _finish(config, sol, ts, n, 2 * n + 3)
    which = jnp.argmax(_conditions(config, push, n, guard_index, t_end, y_end, True))
    singular = event & (which == 4) if plain else jnp.asarray(False)
    escaped = event & (which == 3)
    stopped = singular | escaped
    outcome = _plant_outcome(config, push, t_end, y_end[:n], event & ~stopped, ok | stopped)
    outcome = jnp.where(stopped, _Plant.STOPPED, outcome)
    outcome = jnp.where(_starts_invalid(config, push, trial.state0), _Plant.SEPARATED, outcome)
    truth = jax.vmap(lambda t, x: _full_state(config, push, t, x))(ts, samples[:, :n])
    est = jax.vmap(lambda t, x: _full_state(config, push, t, x))(ts, samples[:, n : 2 * n])
    integrals = y_end[2 * n :]
    status = jnp.where(integrals[0] > 0, int(GHOStatus.NEAR_SINGULAR), 0)
    status = status | jnp.where((integrals[1] > 0) | singular, int(obs.guard_flag), 0)
    status = status | jnp.where(escaped, int(GHOStatus.ESCAPED), 0)
    status = status | jnp.where(outcome == _Plant.FAILED, int(GHOStatus.FAILED), 0)
    record = PlantRecord(
        t=ts,
        states=truth,
        s_measured=truth[:, 0],
        valid=valid,
        outcome=outcome,
        end_time=t_end,
        cone_broken=integrals[2] > 0,
        num_steps=sol.stats["num_steps"],
    )
    return trial_result(config, record, est, status, sol.stats["num_steps"])


def plant_record(config: TrialConfig, trial: Trial) -> PlantRecord:
    """The plant of `trial` sampled at the sensor's times (2000 Hz exact when no sensor).

    Same model and events as `gho_trial`; `s_measured` holds the sensor readings
    (noise and offset from `config.sensor`, keyed by `trial.key`).
    """
    n = config.order
    push = trial.push
    sensor = config.sensor if config.sensor is not None else AngleSensor(noise=0.0)
    ts = sample_times(sensor, config.duration)

    def rhs(t, y, args):
        dx, force = _plant(config, push, t, y[:n])
        return jnp.concatenate([dx, _cone_excess(config, force)[None]])

    y0 = jnp.concatenate([trial.state0, jnp.zeros(1)])
    sol = _solve(config, diffrax.ODETerm(rhs), y0, ts, _event(config, push, n), jump_times(push))
    t_end, y_end, samples, valid, event, ok = _finish(config, sol, ts, n, n + 1)
    outcome = _plant_outcome(config, push, t_end, y_end[:n], event, ok)
    outcome = jnp.where(_starts_invalid(config, push, trial.state0), _Plant.SEPARATED, outcome)
    states = jax.vmap(lambda t, x: _full_state(config, push, t, x))(ts, samples[:, :n])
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


def _sensor_trial(config: TrialConfig, trial: Trial) -> TrialResult:
    n = config.order
    obs = _observer(config, trial)
    record = plant_record(config, trial)
    ts = record.t
    near_th, guard_th = obs.near_singular, obs.guard_threshold

    def rhs(t, y, args):
        s_held = held_sample(ts, record.s_measured, t)
        dx_hat, corr = gho_vector_field(obs, t, y[:n], s_held)
        active = obs.lam > 0
        extra = jnp.stack(
            [
                jnp.where(active, _below(corr.sigma, near_th), 0.0),
                jnp.where(active, _below(corr.sigma, guard_th), 0.0),
            ]
        )
        return jnp.concatenate([dx_hat, extra])

    jumps = jnp.sort(jnp.concatenate([ts, jump_times(trial.push)]))
    y0 = jnp.concatenate([trial.estimate0, jnp.zeros(2)])
    plain = config.observer.inverse == "plain"

    def stop(t, y, args, **kw):
        escape = _escape(config, y[1])
        return jnp.maximum(escape, y[n + 1] - _TINY) if plain else escape

    event = diffrax.Event(stop)
    # Sample-and-hold steps: the solver lands on every sample time; the horizon is the
    # plant's (the observer runs only while the plant model holds).
    sol = _solve(
        config,
        diffrax.ODETerm(rhs),
        y0,
        ts,
        event,
        jumps,
        max_steps=config.max_steps + 2 * ts.shape[0],
    )
    samples = sol.ys[0]
    finite = jnp.all(jnp.isfinite(samples), axis=-1)
    stopped = sol.result == diffrax.RESULTS.event_occurred
    ok = (sol.result == diffrax.RESULTS.successful) | stopped
    last = jnp.maximum(jnp.sum(jnp.cumprod(finite)) - 1, 0)
    good = jnp.cumprod(finite).astype(bool)
    samples = jnp.where(good[:, None], samples, samples[last])
    est = jax.vmap(lambda t, x: _full_state(config, trial.push, t, x))(ts, samples[:, :n])
    y_end = sol.ys[1][0]
    integrals = jnp.where(jnp.all(jnp.isfinite(y_end)), y_end, samples[last])[n:]
    status = jnp.where(integrals[0] > 0, int(GHOStatus.NEAR_SINGULAR), 0)
    u_end = jnp.where(jnp.all(jnp.isfinite(y_end)), y_end[1], 0.0)
    escaped = stopped & (_escape(config, u_end) >= 0)
    status = status | jnp.where(integrals[1] > 0, int(obs.guard_flag), 0)
    status = status | jnp.where(escaped, int(GHOStatus.ESCAPED), 0)
    status = status | jnp.where(ok & (stopped | jnp.all(finite)), 0, int(GHOStatus.FAILED))
    return trial_result(config, record, est, status, sol.stats["num_steps"])


def gho_trial(config: TrialConfig, trial: Trial) -> TrialResult:
    """Run one GHO trial (pure and single-sample; see the module docs)."""
    if config.sensor is None:
        return _exact_trial(config, trial)
    return _sensor_trial(config, trial)


def trial_result(
    config: TrialConfig, record: PlantRecord, estimates, observer_status, num_steps
) -> TrialResult:
    """Build a `TrialResult` from a plant record and `(K, 4)` estimates at `record.t`.

    Applies the convergence rule of the module docs. `observer_status` is an integer of
    `GHOStatus` flags (an estimator may use `FAILED` alone); a `FAILED` status or a
    failed plant solve makes the outcome `FAILED`.
    """
    t = record.t
    truth = record.states
    estimates = jnp.asarray(estimates, dtype=float)
    finite = jnp.all(jnp.isfinite(estimates), axis=-1)
    observer_status = jnp.asarray(observer_status, jnp.int32) | jnp.where(
        jnp.all(finite | ~record.valid), 0, int(GHOStatus.FAILED)
    )
    estimates = jnp.where(finite[:, None], estimates, truth + 1e3)
    valid = record.valid
    err = jnp.abs(estimates[:, 1] - truth[:, 1])
    bad = (err >= config.tolerance) | ~valid
    idx = jnp.arange(t.shape[0])
    last_bad = jnp.max(jnp.where(bad, idx, -1))
    lb = jnp.clip(last_bad, 0, t.shape[0] - 2)
    e0, e1 = err[lb], err[lb + 1]
    # Linear interpolation of the last crossing of the tolerance; 0/0 cannot occur
    # since e0 >= tol > e1 there, but the unselected branch must stay finite.
    denom = jnp.where(e0 > e1, e0 - e1, 1.0)
    frac = jnp.clip((e0 - config.tolerance) / denom, 0.0, 1.0)
    t_cross = jnp.where(last_bad < 0, t[0], t[lb] + frac * (t[lb + 1] - t[lb]))
    completed = record.outcome == _Plant.COMPLETED
    failed = (record.outcome == _Plant.FAILED) | ((observer_status & GHOStatus.FAILED) != 0)
    singular = (observer_status & GHOStatus.SINGULAR) != 0
    converged = completed & ~failed & ~singular & ~bad[-1]
    outcome = jnp.where(
        failed,
        TrialOutcome.FAILED,
        jnp.where(
            singular,
            TrialOutcome.SINGULAR,
            jnp.where(
                record.outcome == _Plant.LEFT_EDGE,
                TrialOutcome.LEFT_EDGE,
                jnp.where(
                    record.outcome == _Plant.SEPARATED,
                    TrialOutcome.SEPARATED,
                    jnp.where(converged, TrialOutcome.CONVERGED, TrialOutcome.DIVERGED),
                ),
            ),
        ),
    ).astype(jnp.int32)
    last_valid = jnp.maximum(jnp.sum(valid) - 1, 0)
    tail = valid & (t >= (2.0 / 3.0) * record.end_time)
    rms = jnp.sqrt(jnp.sum(jnp.where(tail, err**2, 0.0)) / jnp.maximum(jnp.sum(tail), 1))
    return TrialResult(
        t=t,
        s=truth[:, 0],
        u=truth[:, 1],
        omega=truth[:, 2],
        v_T=truth[:, 3],
        s_hat=estimates[:, 0],
        u_hat=estimates[:, 1],
        omega_hat=estimates[:, 2],
        v_T_hat=estimates[:, 3],
        valid=valid,
        outcome=outcome,
        converged=converged,
        convergence_time=jnp.where(converged, t_cross, jnp.inf),
        final_error=err[last_valid],
        rms_error=rms,
        end_time=record.end_time,
        cone_broken=record.cone_broken,
        observer_status=observer_status,
        num_steps=jnp.asarray(num_steps, jnp.int32),
    )


# -- batches --------------------------------------------------------------------------------


def _estimator_fn(estimator: str) -> Callable[[TrialConfig, Trial], TrialResult]:
    if estimator == "gho":
        return gho_trial
    if estimator == "newton":
        from ._newton_trial import newton_trial  # here, since _newton_trial imports this module

        return newton_trial
    raise ValueError(f"estimator: must be 'gho' or 'newton', got {estimator!r}")


def _mesh() -> Mesh:
    return Mesh(np.array(jax.devices()), ("trials",))


@eqx.filter_jit
def _run_sharded(fn, config, trials, block: int, mesh: Mesh):
    def local(trials_local):
        count = jax.tree.leaves(trials_local)[0].shape[0]
        blocks = jax.tree.map(
            lambda a: a.reshape(count // block, block, *a.shape[1:]), trials_local
        )

        def body(carry, blk):
            out = jax.vmap(lambda tr: fn(config, tr))(blk)
            jax.debug.callback(_report_progress, out.outcome)
            return carry, out

        _, out = jax.lax.scan(body, 0, blocks)
        return jax.tree.map(lambda a: a.reshape(count, *a.shape[2:]), out)

    # check_vma=False: diffrax initialises its loop carries from unsharded constants.
    return jax.shard_map(
        local, mesh=mesh, in_specs=P("trials"), out_specs=P("trials"), check_vma=False
    )(trials)


# The progress callback of the run in flight (one at a time: `run_trials` holds the lock).
_PROGRESS: list[Callable[[int], None] | None] = [None]
_RUN_LOCK = threading.Lock()


def _report_progress(outcome):
    callback = _PROGRESS[0]
    if callback is not None:
        callback(int(np.size(outcome)))


def run_trials(
    config: TrialConfig,
    trials: Trial,
    *,
    estimator: str = "gho",
    block: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> TrialResult:
    """Run a batch of trials (leading axis) and return the batched `TrialResult` (NumPy).

    The batch is padded to a multiple of `devices × block` (padding repeats the first
    trial and is dropped), sharded over `jax.devices()` with a 1-D mesh, and on each
    device run `block` trials at a time (vmapped), block after block (`lax.scan`).
    Results do not depend on the device count or `block`. `block` defaults to the
    whole local batch on accelerators and to 8 on CPU, where a vmapped batch runs
    until its slowest trial finishes. `progress(done, total)` is called after each
    block (from JAX's callback thread).
    """
    fn = _estimator_fn(estimator)
    leaves = jax.tree.leaves(trials)
    total = int(leaves[0].shape[0])
    mesh = _mesh()
    ndev = mesh.devices.size
    per_device = -(-total // ndev)
    if block is None:
        block = 8 if jax.default_backend() == "cpu" else per_device
    block = max(1, min(int(block), per_device))
    per_device = -(-per_device // block) * block
    padded = per_device * ndev
    if padded != total:
        trials = jax.tree.map(
            lambda a: jnp.concatenate([a, jnp.broadcast_to(a[:1], (padded - total, *a.shape[1:]))]),
            trials,
        )
    sharding = NamedSharding(mesh, P("trials"))
    trials = jax.device_put(trials, sharding)
    done = [0]

    def bump(count):
        done[0] += count
        if progress is not None:
            progress(min(done[0], total), total)

    with _RUN_LOCK:
        _PROGRESS[0] = bump
        try:
            out = _run_sharded(fn, config, trials, block, mesh)
            out = jax.tree.map(lambda a: np.asarray(a)[:total], out)
        finally:
            _PROGRESS[0] = None
    return out


# -- Table 1 --------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Table1Row:
    """One row of the paper's Table 1 and the paper's result for it."""

    contact: str  # "frictionless" or "rolling"
    a_F: float  # finger acceleration, cm/s², north, for the first 0.5 s
    lam: float  # GHO λ
    paper_successes: int
    paper_mean_time: float  # s
    paper_tests: int = 30


#: The paper's Table 1 (Jia and Erdmann 1998, Section 6).
PAPER_TABLE1 = (
    Table1Row("frictionless", 0.0, 10.0, 29, 0.37),
    Table1Row("frictionless", 10.0, 10.0, 26, 0.41),
    Table1Row("rolling", 0.0, 10.0, 27, 0.22),
    Table1Row("rolling", 0.0, 5.0, 25, 0.56),
    Table1Row("rolling", 10.0, 10.0, 26, 0.25),
    Table1Row("rolling", 10.0, 5.0, 23, 0.57),
)

#: Table 1's push: the disk starts at 5 cm/s north and accelerates north for 0.5 s.
TABLE1_VELOCITY = (0.0, 5.0)
TABLE1_ACCELERATION_TIME = 0.5
#: u₀ and û₀ are drawn uniformly on the edge shrunk by this margin at each end (cm): on
#: the 6 cm edge 0 of PAPER_HEPTAGON the initial error is then at most 4.5 cm.
TABLE1_MARGIN = 0.75


def table1_system(contact: str) -> PushSystem:
    """PAPER_HEPTAGON pushed on edge 0 by a 1 cm disk, support friction 0.3; contact
    friction 0 (frictionless) or inf (rolling only)."""
    if contact not in ("frictionless", "rolling"):
        raise ValueError(f"contact: must be 'frictionless' or 'rolling', got {contact!r}")
    mu_c = 0.0 if contact == "frictionless" else math.inf
    return PushSystem(PAPER_HEPTAGON, edge=0, finger_radius=1.0, support_mu=0.3, contact_mu=mu_c)


def table1_config(contact: str, **options) -> TrialConfig:
    """The `TrialConfig` of Table 1's rows of one contact type (`options`: see TrialConfig)."""
    return TrialConfig(table1_system(contact), contact=contact, **options)


def make_trials(
    config: TrialConfig, pushes: Push, u0, u_hat0, lam, keys, normal_angle=math.pi / 2
) -> Trial:
    r"""Batch of trials starting at rest relative to the finger.

    True state: $s_0 = r\,$`normal_angle`, $u_0$, $\omega_0 = 0$, $v_{T0} = v_F\cdot T$ (the
    object moves with the finger). Estimate: the same $s_0$ (it is measured), $\hat u_0$,
    $\hat\omega_0 = 0$, $\hat v_{T0} = v_F\cdot T$. `pushes` is a batched `Push`; `u0`,
    `u_hat0`, `lam` are `(B,)`; `keys` `(B, 2)` uint32 key data.
    """
    r = config.system.finger_radius
    u0 = jnp.asarray(u0, dtype=float)
    s0 = jnp.full_like(u0, r * normal_angle)
    tangent = contact_frame(config.system, r * normal_angle)[2]
    v_T0 = pushes.velocity @ tangent
    zeros = jnp.zeros_like(u0)
    cols = [s0, u0, zeros, v_T0] if config.order == 4 else [s0, u0, zeros]
    hat = [s0, jnp.asarray(u_hat0, float), zeros, v_T0][: config.order]
    return Trial(
        push=pushes,
        state0=jnp.stack(cols, axis=-1),
        estimate0=jnp.stack(hat, axis=-1),
        lam=jnp.broadcast_to(jnp.asarray(lam, float), u0.shape),
        key=jnp.asarray(keys, jnp.uint32),
    )


def table1_trials(config: TrialConfig, row: Table1Row, num_trials: int, key) -> Trial:
    """`num_trials` random trials of `row`: u₀, û₀ uniform on the edge less `TABLE1_MARGIN`."""
    sys = config.system
    k_u, k_hat, k_noise = jax.random.split(key, 3)
    lo, hi = sys.u_lo + TABLE1_MARGIN, sys.u_hi - TABLE1_MARGIN
    u0 = jax.random.uniform(k_u, (num_trials,), minval=lo, maxval=hi)
    u_hat0 = jax.random.uniform(k_hat, (num_trials,), minval=lo, maxval=hi)
    keys = jax.random.key_data(jax.random.split(k_noise, num_trials))
    push = Push(TABLE1_VELOCITY, [[TABLE1_ACCELERATION_TIME, 0.0, row.a_F]])
    pushes = jax.tree.map(lambda a: jnp.broadcast_to(a, (num_trials, *a.shape)), push)
    return make_trials(config, pushes, u0, u_hat0, row.lam, keys)


def row_summary(result: TrialResult) -> dict:
    """Counts and averages of a batch of `TrialResult`s (NumPy), JSON-ready."""
    outcome = np.asarray(result.outcome)
    status = np.asarray(result.observer_status)
    conv = outcome == TrialOutcome.CONVERGED
    times = np.asarray(result.convergence_time)[conv]
    finals = np.asarray(result.rms_error)[conv]
    counts = {o.label: int(np.sum(outcome == o)) for o in TrialOutcome}
    return {
        "tests": int(outcome.size),
        "successes": counts["converged"],
        "mean_time": float(times.mean()) if times.size else None,
        "median_time": float(np.median(times)) if times.size else None,
        "diverged": counts["diverged"],
        "left_edge": counts["left_edge"],
        "separated": counts["separated"],
        "singular": counts["singular"],
        "failed": counts["failed"],
        "cone_broken": int(np.sum(np.asarray(result.cone_broken))),
        "cone_broken_successes": int(np.sum(np.asarray(result.cone_broken) & conv)),
        "near_singular": int(np.sum((status & GHOStatus.NEAR_SINGULAR) != 0)),
        "guarded": int(np.sum((status & GHOStatus.GUARDED) != 0)),
        "escaped": int(np.sum((status & GHOStatus.ESCAPED) != 0)),
        "rms_error_converged": float(np.sqrt(np.mean(finals**2))) if finals.size else None,
        "mean_steps": float(np.mean(np.asarray(result.num_steps))),
    }


def table1(
    num_trials: int = 30,
    seed: int = 0,
    *,
    estimators=("gho",),
    inverses=("plain",),
    rows=PAPER_TABLE1,
    contacts=("frictionless", "rolling"),
    progress: Callable[[str, int, int], None] | None = None,
    block: int | None = None,
    **options,
) -> tuple[list[dict], dict[tuple, TrialResult]]:
    """Run Table 1: every row × estimator × inverse on the same trials per row.

    Trials of the same contact type (and estimator and inverse) run as one batch
    (`run_trials`). Row `i`'s trials come from `fold_in(PRNGKey(seed), i)`, so every
    estimator and inverse sees the same u₀, û₀ and noise. `options` go to
    `TrialConfig` (e.g. `rtol`, `sensor`); `contacts` selects the rows by contact type.
    Returns the row records (`row_summary` plus
    the row's settings and the paper's numbers) and the raw results by
    `(row index, estimator, inverse)`.
    """
    base = jax.random.PRNGKey(seed)
    records, raw = [], {}
    for contact in contacts:
        idx = [i for i, r in enumerate(rows) if r.contact == contact]
        if not idx:
            continue
        for estimator in estimators:
            for inverse in inverses if estimator == "gho" else ("plain",):
                config = table1_config(contact, inverse=inverse, **options)
                parts = [
                    table1_trials(config, rows[i], num_trials, jax.random.fold_in(base, i))
                    for i in idx
                ]
                batch = jax.tree.map(lambda *a: jnp.concatenate(a), *parts)
                label = f"{contact} {estimator}" + (f" {inverse}" if estimator == "gho" else "")
                report = None if progress is None else (lambda d, t, lb=label: progress(lb, d, t))
                result = run_trials(
                    config, batch, estimator=estimator, block=block, progress=report
                )
                for k, i in enumerate(idx):
                    part = jax.tree.map(
                        lambda a, k=k: a[k * num_trials : (k + 1) * num_trials], result
                    )
                    raw[(i, estimator, inverse)] = part
                    row = rows[i]
                    records.append(
                        {
                            "contact": row.contact,
                            "a_F": row.a_F,
                            "lambda": row.lam,
                            "estimator": estimator,
                            "inverse": inverse if estimator == "gho" else None,
                            **row_summary(part),
                            "paper_tests": row.paper_tests,
                            "paper_successes": row.paper_successes,
                            "paper_mean_time": row.paper_mean_time,
                        }
                    )
    order = {(r.contact, r.a_F, r.lam): i for i, r in enumerate(rows)}
    records.sort(key=lambda d: (order[(d["contact"], d["a_F"], d["lambda"])], d["estimator"]))
    return records, raw


def figure1_trial(
    *,
    contact="rolling",
    lam=5.0,
    u0=None,
    error=4.5,
    a_F=0.0,
    duration=0.71,
    inverse="plain",
    num_saves=None,
    on_start=None,
):
    """Run the Figure 1 trial; returns `(config, push, result)` (result as NumPy).

    `on_start`, if given, is called with no arguments once the inputs are validated,
    just before the (long) compile and run: the CLI prints its progress line there, so
    that a bad option gives one error line and nothing else.

    Defaults follow the paper's Figure 1: a 1 cm disk at constant velocity 5 cm/s north
    pushes PAPER_HEPTAGON (edge 0, support friction 0.3) in rolling contact, observed for
    0.71 s from an estimate 4.5 cm away along the edge. λ = 5 is our reading: Table 1's
    rolling λ = 5 rows converge in 0.56 s on average, the time the caption quotes.
    `u0` defaults to the edge's lower end plus Table 1's 0.75 cm margin, and the
    estimate to `u0 + error`.
    """
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"--duration: must be a number > 0 s, got {duration}")
    if not (math.isfinite(lam) and lam >= 0):
        raise ValueError(f"--lam: must be a number >= 0, got {lam}")
    samples = num_saves if num_saves is not None else int(round(duration * 1000)) + 1
    config = table1_config(contact, duration=duration, num_saves=samples, inverse=inverse)
    lo, hi = float(config.system.u_lo), float(config.system.u_hi)
    u0 = lo + TABLE1_MARGIN if u0 is None else float(u0)
    u_hat0 = u0 + float(error)
    for name, value in [("--u0", u0), ("--u0 + --error", u_hat0)]:
        if not lo < value < hi:
            raise ValueError(
                f"{name}: {value:.4g} cm is not on the contact edge ({lo:.4g}, {hi:.4g}) cm"
            )
    push = Push(TABLE1_VELOCITY, [[TABLE1_ACCELERATION_TIME, 0.0, a_F]])
    pushes = jax.tree.map(lambda a: a[None], push)
    trials = make_trials(
        config, pushes, jnp.array([u0]), jnp.array([u_hat0]), lam, jnp.zeros((1, 2), jnp.uint32)
    )
    if on_start is not None:
        on_start()
    result = run_trials(config, trials, block=1)
    return config, push, jax.tree.map(lambda a: np.asarray(a)[0], result)
