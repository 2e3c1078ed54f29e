r"""The estimator interface: what every observer or estimator of the contact state provides.

An estimator turns sampled contact measurements $\tilde s_i$ at times $t_i$ (cm, s),
for a known `pushjax.PushSystem` and finger motion (`pushjax.Push`), into estimates of
the reduced state $\hat x(t_i) = (\hat s, \hat u, \hat\omega, \hat v_T)$. Subclasses of
`AbstractEstimator` implement `estimate`; the experiments layer (`pushjax.run_trials`,
`pushjax.table1`) runs any subclass on the same trials with no dispatch of its own, as
diffrax runs any `AbstractSolver`.

A continuous-time observer, $\dot{\hat x} = F(t, \hat x, s)$, subclasses
`AbstractContinuousObserver` and implements `observer_field`. It then gets `estimate`
for free (the zero-order hold of the samples, integrated by diffrax with steps landing
on every sample time), and, when the measurement is exact, the experiments integrate
it together with the plant as one ODE.

Status flags are neutral (`EstimatorStatus`): what the trial scoring needs from any
estimator. Each estimator keeps its own diagnostic flags (`pushjax.GHOStatus`,
`pushjax.NewtonStatus`) in `EstimatorRun.flags`.
"""

from __future__ import annotations

import abc
import enum
import math
from typing import Any, NamedTuple

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp

from .._errors import InputError
from .._model._dynamics import contact_frame
from .._model._push import Push, finger_motion, jump_times
from .._model._system import PushSystem
from .._simulation._hold import held_sample
from .._simulation._solve import solve_fixed_mode
from .._types import Array

__all__ = [
    "ESCAPE_EDGES",
    "AbstractContinuousObserver",
    "AbstractEstimator",
    "EstimatorRun",
    "EstimatorStatus",
    "SolverSettings",
]


def positive_number(value, where: str, *, allow_zero: bool = False) -> float:
    """`value` as a float, checked finite and > 0 (≥ 0 with `allow_zero`), at
    construction outside jit; otherwise `pushjax.InputError` naming `where`."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{where}: must be a number, got {value!r}") from None
    if not math.isfinite(x) or x < 0 or (x == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise InputError(f"{where}: must be a finite number {bound}, got {value!r}")
    return x


class EstimatorStatus(enum.IntFlag):
    """Neutral per-run flags of any estimator (combined with `|`; 0 is a clean run).

    The values of the shared flags equal those of `pushjax.GHOStatus`, so a GHO
    observer's own flags and its neutral status agree bit for bit.
    """

    OK = 0
    SINGULAR = 2  # the estimator reached a point where it is undefined, and stopped
    FAILED = 8  # non-finite estimate, or the solver gave up (too many steps)
    ESCAPED = 16  # the estimate ran off the contact edge (`ESCAPE_EDGES`), and was stopped

    @property
    def label(self) -> str:
        return "|".join(f.name.lower() for f in EstimatorStatus if f and f in self) or "ok"


#: An estimate is stopped (`EstimatorStatus.ESCAPED`) once û is more than this many
#: edge lengths beyond an end of the contact edge: it has left the model's domain and,
#: left alone, a GHO observer's runs off to infinity in finite time (measured: û from
#: -1.9 to -93 cm in 70 ms), which exhausts the solver's steps.
ESCAPE_EDGES = 2.0


def escape_distance(system: PushSystem, u_hat) -> Array:
    """How far (cm) û is past `ESCAPE_EDGES` edge lengths beyond the contact edge.

    Negative while $|\\hat u - \\bar u| < (\\tfrac12 + \\text{ESCAPE\\_EDGES})\\,\\ell$, with
    $\\bar u$ the edge's midpoint and $\\ell = u_{hi} - u_{lo}$ its length.
    """
    length = system.u_hi - system.u_lo
    return jnp.abs(u_hat - 0.5 * (system.u_lo + system.u_hi)) - (0.5 + ESCAPE_EDGES) * length


def full_state(system: PushSystem, push: Push, t, x) -> Array:
    """`(s, u, ω, v_T)` at time `t` from a state of either model.

    Frictionless contact's state `(4,)` is returned as is; rolling contact's `(3,)`
    gets the no-slip $v_T = v_F\\cdot T + d\\,\\omega$ (cm/s).
    """
    if x.shape[-1] == 4:
        return x
    v_F = finger_motion(push, t)[1]
    v_T = jnp.dot(v_F, contact_frame(system, x[0])[2]) + system.d * x[2]
    return jnp.concatenate([x, v_T[None]])


#: The first step (s) of the trials' and observers' solves: short against the push's
#: time scales (the observer's 1/λ ≥ 0.1 s, the finger's 0.5 s segment) and adapted by
#: the PID controller from the first step on. It is the value Table 1's counts were
#: measured with; another value changes every trial's step sequence at round-off level.
FIRST_STEP = 1e-4


class SolverSettings(NamedTuple):
    """diffrax settings an estimator's solves may use.

    `rtol`, `atol`: the PID controller's tolerances (default 1e-8); `max_steps`: the
    step budget of a run (default 20000), to which a held-sample solve adds two steps
    per sample.
    """

    rtol: float = 1e-8
    atol: float = 1e-8
    max_steps: int = 20000


class EstimatorRun(NamedTuple):
    """What `AbstractEstimator.estimate` returns for one run.

    - `states`: `(K, 4)` estimates `(s, u, ω, v_T)` (cm, cm, rad/s, cm/s) at the
      measurement times; non-finite rows mark samples without a usable estimate.
    - `status`: `EstimatorStatus` flags (int).
    - `flags`: the estimator's own diagnostic flags (int; e.g. `pushjax.GHOStatus`).
    - `num_steps`: solver steps or model solves spent (int).
    - `details`: estimator-specific diagnostics (a pytree, or None).
    - `std`: `(K, 4)` standard errors of `states` (same units), for estimators that
      give an uncertainty (a Laplace covariance, a Kalman filter's); None for those
      that do not. Finite, or inf where a component has no bound.
    - `edge`: the contact edge the estimate refers to at the end (int), for estimators
      that hypothesise the edge; None for those that take `system.edge` as known.
    """

    states: Array
    status: Array
    flags: Array
    num_steps: Array
    details: Any = None
    std: Array | None = None
    edge: Array | None = None


class AbstractEstimator(eqx.Module):
    """Base class of the contact-state estimators (an immutable pytree).

    Subclasses have the fields `system` (`pushjax.PushSystem`), `push` (the known
    finger motion) and `contact` (static: `"frictionless"`, state `(s, u, ω, v_T)`,
    `"rolling"`, state `(s, u, ω)`, or, for the maximum-likelihood estimator only,
    `"coulomb"`, the 4-state with sliding and sticking), and implement `estimate`.
    """

    system: eqx.AbstractVar[PushSystem]
    push: eqx.AbstractVar[Push]
    contact: eqx.AbstractVar[str]

    #: A short name used in tables and progress lines.
    name: eqx.AbstractClassVar[str]

    @property
    def order(self) -> int:
        """n: the state dimension, 3 for rolling contact and 4 otherwise."""
        return 3 if self.contact == "rolling" else 4

    def for_trial(self, push: Push, lam) -> AbstractEstimator:
        """This estimator for one trial's finger motion and gain λ (1/s).

        The default takes the push and ignores λ; estimators with a gain override it.
        """
        del lam
        return eqx.tree_at(lambda e: e.push, self, push)

    def check_sample_rate(self, rate: float, where: str) -> None:
        """Raise a `ValueError` naming `where` if the estimator cannot use samples at
        `rate` Hz (default: any rate will do)."""
        del rate, where

    def flag_names(self) -> dict[str, int]:
        """The estimator's own flags to count in a table: `{label: bit}` (default none)."""
        return {}

    @abc.abstractmethod
    def estimate(
        self,
        times: Array,
        s_measured: Array,
        valid: Array,
        estimate0: Array,
        solver: SolverSettings,
    ) -> EstimatorRun:
        """Estimate the state at `times` `(K,)` (s) from the readings `s_measured` `(K,)`
        (cm; only samples where `valid` is True count) and the initial estimate
        `estimate0` `(n,)`. Pure and single-sample (vmap from outside)."""


class AbstractContinuousObserver(AbstractEstimator):
    r"""An observer that is an ODE driven by the measurement, $\dot{\hat x} = F(t, \hat x, s)$.

    Subclasses implement `observer_field`, which returns $F$ and a vector of
    nonnegative *diagnostic integrands* whose time integrals the run accumulates
    (e.g. how long the observer spent near a singular set), and `run_flags`, which
    turns the integrals into flags. `stop_condition` may end a run early.
    """

    #: The number of diagnostic integrands `observer_field` returns.
    num_diagnostics: eqx.AbstractClassVar[int]

    @abc.abstractmethod
    def observer_field(self, t, x_hat: Array, s) -> tuple[Array, Array]:
        """`(dx̂/dt (n,), diagnostics (num_diagnostics,))` at time `t` with measurement `s`."""

    def stop_condition(self, integrals: Array) -> Array | None:
        """A scalar that becomes ≥ 0 when the observer must stop (`SINGULAR`), or None."""
        del integrals
        return None

    @abc.abstractmethod
    def run_flags(self, integrals: Array, singular) -> tuple[Array, Array]:
        """`(status, flags)` of a run from its final diagnostic integrals and whether
        `stop_condition` fired: neutral `EstimatorStatus` bits and the observer's own."""

    def estimate(self, times, s_measured, valid, estimate0, solver: SolverSettings):
        """Integrate the observer with a zero-order hold of the samples.

        The solver's steps land on every sample time and acceleration jump, so each held
        value drives the observer over its own interval and no step straddles a jump.
        The run stops when `stop_condition` fires or û escapes (`escape_distance`).
        Invalid samples are held like the others: the caller ends the horizon there.
        """
        del valid
        n = self.order
        m = self.num_diagnostics

        def rhs(t, y, args):
            s_held = held_sample(times, s_measured, t)
            dx_hat, diag = self.observer_field(t, y[:n], s_held)
            return jnp.concatenate([dx_hat, diag])

        def stop(t, y, args, **kwargs):
            escape = escape_distance(self.system, y[1])
            own = self.stop_condition(y[n:])
            return escape if own is None else jnp.maximum(escape, own)

        jumps = jnp.sort(jnp.concatenate([times, jump_times(self.push)]))
        y0 = jnp.concatenate([jnp.asarray(estimate0, dtype=float), jnp.zeros(m)])
        sol = _held_solve(rhs, y0, times, jumps, diffrax.Event(stop), solver)
        samples = sol.ys[0]
        finite = jnp.all(jnp.isfinite(samples), axis=-1)
        stopped = sol.result == diffrax.RESULTS.event_occurred
        ok = (sol.result == diffrax.RESULTS.successful) | stopped
        good = jnp.cumprod(finite).astype(bool)
        last = jnp.maximum(jnp.sum(good) - 1, 0)
        samples = jnp.where(good[:, None], samples, samples[last])
        states = jax.vmap(lambda t, x: full_state(self.system, self.push, t, x))(
            times, samples[:, :n]
        )
        y_end = sol.ys[1][0]
        end_finite = jnp.all(jnp.isfinite(y_end))
        integrals = jnp.where(end_finite, y_end, samples[last])[n:]
        u_end = jnp.where(end_finite, y_end[1], 0.0)
        escaped = stopped & (escape_distance(self.system, u_end) >= 0)
        status, flags = self.run_flags(integrals, jnp.asarray(False))
        status = status | jnp.where(escaped, int(EstimatorStatus.ESCAPED), 0)
        failed = jnp.where(ok & (stopped | jnp.all(finite)), 0, int(EstimatorStatus.FAILED))
        return EstimatorRun(
            states=states,
            status=(status | failed).astype(jnp.int32),
            flags=(flags | jnp.where(escaped, int(EstimatorStatus.ESCAPED), 0) | failed).astype(
                jnp.int32
            ),
            num_steps=sol.stats["num_steps"],
        )


def _held_solve(rhs, y0, times, jumps, event, solver: SolverSettings):
    """Tsit5 on `[0, times[-1]]`, PID steps landing on `jumps`, saved at `times` and at
    the end; each sample adds up to two steps (`max_steps` grows by `2 K`)."""
    return solve_fixed_mode(
        diffrax.ODETerm(rhs),
        y0,
        0.0,
        times[-1],
        ts=times,
        save_t1=True,
        dt0=FIRST_STEP,
        jumps=jumps,
        event=event,
        rtol=solver.rtol,
        atol=solver.atol,
        max_steps=solver.max_steps + 2 * times.shape[0],
    )
