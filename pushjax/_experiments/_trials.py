r"""Trial types: the settings of a batch, one trial, a sampled plant, a result, outcomes.

A *trial* is one push of the plant from a true initial state, observed by an estimator
(any `pushjax.AbstractEstimator`) from an initial estimate. `TrialConfig` holds what a
batch of trials shares, `Trial` what varies per trial, `PlantRecord` the sampled plant
with its sensor readings, and `TrialResult` what the scoring (`pushjax.trial_result`)
makes of an estimator's run.
"""

from __future__ import annotations

import enum
import math
from typing import NamedTuple

import equinox as eqx
import jax.numpy as jnp

from .._errors import InputError
from .._estimators._base import AbstractEstimator
from .._estimators._gho import GHOObserver
from .._model._dynamics import contact_frame
from .._model._push import Push
from .._model._system import PushSystem
from .._sensing._angle_sensor import AngleSensor
from .._types import Array

__all__ = [
    "PlantOutcome",
    "PlantRecord",
    "Trial",
    "TrialConfig",
    "TrialOutcome",
    "TrialResult",
    "make_trials",
]


class TrialOutcome(enum.IntEnum):
    """How a trial ended (exclusive), in this priority.

    `INVALID_INITIAL` (the true initial state is already outside the model: contact
    off the edge, or a pulling contact force; the trial measures nothing), `FAILED`
    (the solve gave up: too many steps, or a non-finite state), `SINGULAR` (the
    estimator reached a point where it is undefined and stopped), `LEFT_EDGE` and
    `SEPARATED` (the *true*
    contact left the edge or lost contact before the horizon: the trial does not count
    as a success even if the estimate had converged), then `CONVERGED` or `DIVERGED`.
    """

    CONVERGED = 0
    DIVERGED = 1  # the plant stayed valid to the horizon but |û - u| did not settle
    LEFT_EDGE = 2  # the true contact reached an end of the edge before the horizon
    SEPARATED = 3  # the true contact force reached f_n = 0 before the horizon
    SINGULAR = 4  # the estimator reached a point where it is undefined, and stopped
    FAILED = 5  # the solve gave up (max steps / non-finite)
    INVALID_INITIAL = 6  # the true initial state violates the model (off the edge, f_n < 0)

    @property
    def label(self) -> str:
        return self.name.lower()


class PlantOutcome(enum.IntEnum):
    """How the plant of a trial ended (`PlantRecord.outcome`).

    `COMPLETED` (valid to the horizon), `LEFT_EDGE`, `SEPARATED`, `FAILED` (the solve
    gave up), `STOPPED` (the estimator stopped the joint solve early),
    `INVALID_INITIAL` (the true initial state is outside the model).
    """

    COMPLETED = 0
    LEFT_EDGE = 1
    SEPARATED = 2
    FAILED = 3
    STOPPED = 4  # the record ends early because the estimator stopped (SINGULAR, ESCAPED)
    INVALID_INITIAL = 5  # the initial state is outside the model (off the edge, f_n < 0)


def _finite_positive(value, where: str, unit: str) -> float:
    x = float(value)
    if not (math.isfinite(x) and x > 0):
        raise InputError(f"{where}: must be a finite number > 0{unit}, got {value!r}")
    return x


class TrialConfig(eqx.Module):
    """Settings shared by a batch of trials (an immutable pytree).

    **Arguments**

    - `system`: the `PushSystem`.
    - `estimator`: any `pushjax.AbstractEstimator` (its `push` is replaced per trial).
      Default: a `pushjax.GHOObserver` of `system` built from `contact`, `inverse`,
      `map_inputs`, `guard`, `damping`, `damping_threshold`, `near_singular` (which
      must be left at their defaults when `estimator` is given).
    - `duration`: horizon, s (default 1.5, the paper's).
    - `tolerance`: convergence tolerance on |û - u|, cm (default 0.05).
    - `num_saves`: samples of the exact-measurement trajectories on `[0, duration]`
      (default 1501, every 1 ms); with a sensor, the sample times are used instead.
    - `sensor`: `None` (exact s) or an `AngleSensor`.
    - `cone_mu`: nominal μ_c for the rolling-cone check (default 1.0).
    - `rtol`, `atol`: diffrax tolerances (default 1e-8); `max_steps` (default 20000).
    - `observer_options`: `inverse`, `map_inputs`, `guard`, `damping`,
      `damping_threshold`, `near_singular` of the default `pushjax.GHOObserver`.
    """

    system: PushSystem
    estimator: AbstractEstimator
    tolerance: Array
    cone_mu: Array
    sensor: AngleSensor | None
    duration: float = eqx.field(static=True)
    num_saves: int = eqx.field(static=True)
    rtol: float = eqx.field(static=True)
    atol: float = eqx.field(static=True)
    max_steps: int = eqx.field(static=True)

    def __init__(
        self,
        system: PushSystem,
        *,
        estimator: AbstractEstimator | None = None,
        contact: str | None = None,
        duration: float = 1.5,
        tolerance: float = 0.05,
        num_saves: int = 1501,
        sensor: AngleSensor | None = None,
        cone_mu: float = 1.0,
        rtol: float = 1e-8,
        atol: float = 1e-8,
        max_steps: int = 20000,
        **observer_options,
    ):
        if estimator is None:
            estimator = GHOObserver(
                system, Push([0.0, 0.0]), 0.0, contact=contact, **observer_options
            )
        elif not isinstance(estimator, AbstractEstimator):
            raise InputError(f"estimator: must be an AbstractEstimator, got {estimator!r}")
        elif observer_options:
            raise InputError(
                f"{sorted(observer_options)}: GHO options apply only to the default "
                "estimator; set them on the estimator you pass instead"
            )
        elif contact is not None and contact != estimator.contact:
            raise InputError(
                f"contact: {contact!r} differs from the estimator's {estimator.contact!r}"
            )
        duration = _finite_positive(duration, "duration", " s")
        tolerance = _finite_positive(tolerance, "tolerance", " cm")
        if int(num_saves) != num_saves or num_saves < 2:
            raise InputError(f"num_saves: must be an integer >= 2, got {num_saves!r}")
        for name, value in [("rtol", rtol), ("atol", atol)]:
            _finite_positive(value, name, "")
        cone_mu = float(cone_mu)
        if not cone_mu > 0:
            raise InputError(f"cone_mu: must be > 0, got {cone_mu!r}")
        if sensor is not None and not isinstance(sensor, AngleSensor):
            raise InputError(f"sensor: must be None or an AngleSensor, got {sensor!r}")
        estimator.check_sample_rate(
            float(sensor.rate) if sensor is not None else 2000.0, "estimator"
        )
        self.system = system
        self.estimator = estimator
        self.tolerance = jnp.asarray(tolerance)
        self.cone_mu = jnp.asarray(cone_mu)
        self.sensor = sensor
        self.duration = duration
        self.num_saves = int(num_saves)
        self.rtol = float(rtol)
        self.atol = float(atol)
        self.max_steps = int(max_steps)

    @property
    def contact(self) -> str:
        """The estimator's contact model: `"frictionless"` or `"rolling"`."""
        return self.estimator.contact

    @property
    def order(self) -> int:
        """n, the plant's and the estimator's state dimension (4 or 3)."""
        return self.estimator.order

    def replace(self, **changes) -> TrialConfig:
        """A copy with some constructor arguments changed (re-validated)."""
        kwargs = dict(
            duration=self.duration,
            tolerance=float(self.tolerance),
            num_saves=self.num_saves,
            sensor=self.sensor,
            cone_mu=float(self.cone_mu),
            rtol=self.rtol,
            atol=self.atol,
            max_steps=self.max_steps,
        )
        system = changes.pop("system", self.system)
        observer = {k: changes.pop(k) for k in list(changes) if k in _GHO_OPTIONS}
        if "estimator" in changes:
            kwargs["estimator"] = changes.pop("estimator")
        elif isinstance(self.estimator, GHOObserver) and (observer or system is not self.system):
            # The default estimator is rebuilt with the changed options.
            obs = self.estimator
            kwargs.update(
                contact=obs.contact,
                **{k: getattr(obs, k) for k in _GHO_OPTIONS if k not in observer},
                **observer,
            )
            for key in ("guard", "damping", "damping_threshold", "near_singular"):
                kwargs[key] = float(kwargs[key])
        elif observer:
            raise InputError(f"{sorted(observer)}: the estimator is not the default GHO")
        else:
            kwargs["estimator"] = self.estimator
        unknown = set(changes) - set(kwargs)
        if unknown:
            raise TypeError(f"unknown TrialConfig fields: {sorted(unknown)}")
        kwargs.update(changes)
        return TrialConfig(system, **kwargs)


_GHO_OPTIONS = (
    "inverse",
    "map_inputs",
    "guard",
    "damping",
    "damping_threshold",
    "near_singular",
)


class Trial(NamedTuple):
    """One trial (or a batch: every leaf with a leading trial axis).

    - `push`: the finger motion, a `Push` (all trials of a batch with the same number
      of acceleration segments).
    - `state0`: true initial state, `(n,)`: `(s, u, ω, v_T)` frictionless, `(s, u, ω)`
      rolling.
    - `estimate0`: the estimator's initial estimate, `(n,)`.
    - `lam`: the estimator's gain λ (1/s; the GHO's rate, ignored by estimators
      without one).
    - `key`: `(2,)` uint32 PRNG key data for the sensor noise.
    """

    push: Push
    state0: Array
    estimate0: Array
    lam: Array
    key: Array


class TrialResult(NamedTuple):
    """Result of one trial (leading trial axis when batched). Shared by all estimators.

    Trajectories `(K,)` at times `t` (s): `s, u, omega, v_T` (truth; cm, cm, rad/s,
    cm/s) and `s_hat, u_hat, omega_hat, v_T_hat` (estimate); `valid` marks samples
    where the plant model held (later samples repeat the last valid values). Scalars:
    `outcome` (`TrialOutcome`), `converged`, `convergence_time` (s; inf if not
    converged), `final_error` (|û - u| at the last valid sample, cm), `rms_error` (RMS
    of û - u over the last third of the valid time, cm), `end_time` (when the plant
    model stopped holding, s), `cone_broken`, `status` (neutral
    `pushjax.EstimatorStatus` flags), `flags` (the estimator's own flags, e.g.
    `pushjax.GHOStatus`), `num_steps`.

    Uncertainty: `u_hat_std` `(K,)` the estimator's standard error of û (cm; inf for
    estimators without one), `crlb_u` the Cramér–Rao standard deviation of u at the
    last valid sample from the same readings (cm; `pushjax.mle_information` with
    u₀ and s₀ unknown and the object starting at rest; 0 for exact measurements),
    `plant_valid` (the plant stayed valid to the horizon), `edge` (the contact edge
    the estimate refers to at the end: the system's own for estimators that know it).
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
    status: Array
    flags: Array
    num_steps: Array
    u_hat_std: Array
    crlb_u: Array
    plant_valid: Array
    edge: Array


class PlantRecord(NamedTuple):
    """The plant of one trial sampled at `t` `(K,)` (s).

    `states` `(K, 4)` = `(s, u, ω, v_T)`, `s_measured` `(K,)` (sensor readings, cm),
    `valid`, `outcome` (`PlantOutcome`), `end_time` (s), `cone_broken`, `num_steps`.
    """

    t: Array
    states: Array
    s_measured: Array
    valid: Array
    outcome: Array
    end_time: Array
    cone_broken: Array
    num_steps: Array


def make_trials(
    config: TrialConfig, pushes: Push, u0, u_hat0, lam, keys, normal_angle=math.pi / 2
) -> Trial:
    r"""Batch of trials starting at rest relative to the finger.

    True state: $s_0 = r\,$`normal_angle`, $u_0$, $\omega_0 = 0$, $v_{T0} = v_F\cdot T$ (the
    object moves with the finger). Estimate: the same $s_0$ (it is measured), $\hat u_0$,
    $\hat\omega_0 = 0$, $\hat v_{T0} = v_F\cdot T$. `pushes` is a batched `Push`; `u0`,
    `u_hat0` (cm), `lam` (1/s) are `(B,)`; `keys` `(B, 2)` uint32 key data;
    `config` gives the system and the state dimension;
    `normal_angle` in rad. Returns a batched `Trial`.

    Compiled as one function (per config and shapes), not op by op: that was a dozen
    small compiles in every first Table 1 run.
    """
    # (The Push's leaves are arrays already, which the jitted function takes as they are.)
    u0, u_hat0 = jnp.asarray(u0, dtype=float), jnp.asarray(u_hat0, dtype=float)
    lam, keys = jnp.asarray(lam, dtype=float), jnp.asarray(keys, jnp.uint32)
    return _make_trials(config, pushes, u0, u_hat0, lam, keys, normal_angle)


@eqx.filter_jit
def _make_trials(config, pushes, u0, u_hat0, lam, keys, normal_angle) -> Trial:
    r = config.system.finger_radius
    s0 = jnp.full_like(u0, r * normal_angle)
    tangent = contact_frame(config.system, r * normal_angle)[2]
    v_T0 = pushes.velocity @ tangent
    zeros = jnp.zeros_like(u0)
    cols = [s0, u0, zeros, v_T0] if config.order == 4 else [s0, u0, zeros]
    hat = [s0, u_hat0, zeros, v_T0][: config.order]
    return Trial(
        push=pushes,
        state0=jnp.stack(cols, axis=-1),
        estimate0=jnp.stack(hat, axis=-1),
        lam=jnp.broadcast_to(lam, u0.shape),
        key=keys,
    )
