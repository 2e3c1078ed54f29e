r"""One trial of any estimator: the plant, the estimator's run on it, and the score.

**Sampled measurements** (any `pushjax.AbstractEstimator`, and every estimator when
`TrialConfig.sensor` is an `AngleSensor`). The plant is solved first and sampled at
the sensor rate (2000 Hz, noise-free, when there is no sensor), the readings get
noise and offset (`pushjax.plant_record`), and the estimator runs on them
(`AbstractEstimator.estimate`).

**Exact measurements with a continuous-time observer** (`TrialConfig.sensor is None`
and a `pushjax.AbstractContinuousObserver`, e.g. the GHO observer). The plant and the
observer are one diffrax ODE,
$y = (x, \hat x, I_1, \dots, I_m, I_{\text{cone}})$: Tsit5, adaptive PID steps that
land on the push's acceleration jumps, and a terminal event for the plant's validity,
the estimate escaping the edge (`pushjax.ESCAPE_EDGES`) and the observer's own stop
condition. The observer is driven by the plant's own $s(t)$. The integrals are the
observer's diagnostics (`observer_field`) and the nominal cone's excess
(`pushjax.plant_record`), measured without a sampling grid.

The trial's outcome follows the convergence rule of `pushjax.trial_result`.
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp

from .._estimators._base import (
    AbstractContinuousObserver,
    EstimatorRun,
    EstimatorStatus,
    SolverSettings,
    full_state,
)
from .._estimators._mle import MLEData, MLEEstimator, mle_information
from .._model._push import jump_times
from .._types import Array
from ._plant import (
    ESCAPE,
    STOP,
    PlantOutcome,
    cone_excess,
    event,
    finish,
    plant_field,
    plant_outcome,
    plant_record,
    solve,
)
from ._scoring import trial_result
from ._trials import PlantRecord, Trial, TrialConfig, TrialResult

__all__ = ["estimator_trial", "gho_trial"]


def estimator_trial(config: TrialConfig, trial: Trial) -> TrialResult:
    """Run one trial of `config.estimator` (pure and single-sample; see the module docs).

    Vmap it over a batch of trials, or use `pushjax.run_trials`, which also shards.
    A joint trial (exact readings, a continuous-time observer) differentiates in
    forward mode only (`jax.jvp`, `jax.jacfwd`): its solve uses
    `diffrax.ForwardMode()`.
    """
    estimator = config.estimator.for_trial(trial.push, trial.lam)
    if runs_jointly(config):
        return _joint_trial(config, estimator, trial)
    record = plant_record(config, trial)
    solver = SolverSettings(config.rtol, config.atol, config.max_steps)
    run = estimator.estimate(record.t, record.s_measured, record.valid, trial.estimate0, solver)
    return trial_result(config, record, run, crlb_u(config, trial, record))


def runs_jointly(config: TrialConfig) -> bool:
    """Whether `estimator_trial` solves plant and estimator as one ODE: exact readings
    (no sensor) and a continuous-time observer (the module docs)."""
    return config.sensor is None and isinstance(config.estimator, AbstractContinuousObserver)


def crlb_u(config: TrialConfig, trial: Trial, record: PlantRecord) -> Array:
    r"""The Cramér–Rao standard deviation of u at the record's last valid sample, cm.

    The bound of any unbiased estimate from the same readings (`record.valid`, the
    sensor's σ) when u₀ and s₀ are the unknowns and the object starts at rest relative
    to the finger, as Table 1's trials do (`pushjax.mle_information` at the truth,
    `trial.state0`). The information is computed for σ = 1° and scaled, since the
    bound is proportional to σ. 0 for exact measurements (no sensor, or σ = 0).
    """
    if config.sensor is None:
        return jnp.zeros(())
    unit = MLEEstimator(
        config.system, trial.push, noise=1.0, contact=config.contact, rtol=1e-8, atol=1e-8
    )
    data = MLEData(record.t, jnp.zeros_like(record.t), record.valid)
    _, std = mle_information(unit, data, trial.state0[:2])
    last = jnp.maximum(jnp.sum(record.valid) - 1, 0)
    noise = config.sensor.noise
    bound = std[last, 1] * jnp.where(noise > 0, noise, 1.0)
    # A bound the data cannot give (singular information) is inf, never NaN.
    return jnp.where(noise > 0, jnp.where(jnp.isfinite(bound), bound, jnp.inf), 0.0)


def gho_trial(config: TrialConfig, trial: Trial) -> TrialResult:
    """Run one trial of the GHO observer of `config` (`estimator_trial`, by its old name).

    `config.estimator` is the GHO observer `TrialConfig` builds by default.
    """
    return estimator_trial(config, trial)


@eqx.filter_jit
def _joint_field(config: TrialConfig, obs: AbstractContinuousObserver, push, t, y) -> Array:
    """The joint ODE's field: plant, observer, its diagnostics and the cone's excess.

    Jitted on its own so that its trace is made once and reused: diffrax evaluates the
    vector field in several traced places (initial step, first stage, the loop body,
    which Equinox's while loop traces more than once), and each re-trace of the GHO
    observer's nested derivatives costs seconds.
    """
    n = config.order
    x, x_hat = y[:n], y[n : 2 * n]
    dx, force = plant_field(config, push, t, x)
    dx_hat, diagnostics = obs.observer_field(t, x_hat, x[0])
    return jnp.concatenate([dx, dx_hat, diagnostics, cone_excess(config, force)[None]])


def _joint_trial(config: TrialConfig, obs: AbstractContinuousObserver, trial: Trial) -> TrialResult:
    """Plant and continuous-time observer as one ODE, driven by the exact `s(t)`."""
    n = config.order
    m = obs.num_diagnostics
    push = trial.push

    def rhs(t, y, args):
        return _joint_field(config, obs, push, t, y)

    def own_stop(y):
        return obs.stop_condition(y[2 * n : 2 * n + m])

    stop = None if obs.stop_condition(jnp.zeros(m)) is None else own_stop
    ts = jnp.linspace(0.0, config.duration, config.num_saves)
    y0 = jnp.concatenate([trial.state0, trial.estimate0, jnp.zeros(m + 1)])
    # Steps land on the finger's acceleration jumps (the field is discontinuous there).
    # ForwardMode: the same compiled loop as diffrax's default adjoint, which traces
    # its body more times to prepare for reverse mode (about 13% of the trial's
    # tracing); the trial is differentiable forward (jax.jvp, jax.jacfwd) only.
    sol = solve(
        config,
        rhs,
        y0,
        ts,
        event(config, push, n, stop, escape=True),
        jump_times(push),
        adjoint=diffrax.ForwardMode(),
    )
    t_end, y_end, samples, valid, cause, ok = finish(config, sol, ts, n, 2 * n + m + 1)
    singular = cause[STOP] if stop is not None else jnp.asarray(False)
    escaped = cause[ESCAPE]
    stopped = singular | escaped
    outcome = plant_outcome(config, push, trial.state0, t_end, cause, ok | stopped)
    outcome = jnp.where(
        stopped & (outcome != PlantOutcome.INVALID_INITIAL), PlantOutcome.STOPPED, outcome
    )
    truth = jax.vmap(lambda t, x: full_state(config.system, push, t, x))(ts, samples[:, :n])
    est = jax.vmap(lambda t, x: full_state(config.system, push, t, x))(ts, samples[:, n : 2 * n])
    integrals = y_end[2 * n :]
    status, flags = obs.run_flags(integrals[:m], singular)
    extra = jnp.where(escaped, int(EstimatorStatus.ESCAPED), 0) | jnp.where(
        outcome == PlantOutcome.FAILED, int(EstimatorStatus.FAILED), 0
    )
    record = PlantRecord(
        t=ts,
        states=truth,
        s_measured=truth[:, 0],
        valid=valid,
        outcome=outcome,
        end_time=t_end,
        cone_broken=integrals[m] > 0,
        num_steps=sol.stats["num_steps"],
    )
    steps = sol.stats["num_steps"]
    run = EstimatorRun(states=est, status=status | extra, flags=flags | extra, num_steps=steps)
    return trial_result(config, record, run)
