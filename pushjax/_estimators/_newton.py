r"""Zimmer's state estimator: on-line minimisation of the output error over a moving window.

Jia and Erdmann (ICRA 1998, Section 1) cite Zimmer's estimator (G. Zimmer, "State
observation by on-line minimization", Int. J. Control 60(4), 1994) as the alternative
to the GHO observer: instead of integrating an observer ODE, it fits the model's
output to the last stretch of measurements with Newton's method, a fixed number of
steps per window, and carries the fit forward as the next window's starting guess.

**Model.** The contact mode is known (as for GHO). Frictionless contact has the state
$x = (s, u, \omega, v_T)$ and `pushjax.frictionless_vector_field`; rolling contact has
$x = (s, u, \omega)$ and `pushjax.rolling_vector_field`, with $v_T = v_{FT} + d\,\omega$
(docs/model.md). Both are driven by the known finger motion.

**Window problem.** With measurements $\tilde s_i$ at $t_i = i/f_s$ (the sensor rate
$f_s$, 2000 Hz), window $k$ holds the samples $j_k, \dots, j_k + W$ with $j_k = kS$
($W$ the window and $S$ the stride, in samples). Its unknown is the state at the
window start, $p = \hat x(t_{j_k})$, and the output error is

$$r_i(p) = s(t_{j_k + i};\, p) - \tilde s_{j_k + i},\qquad i = 0,\dots,W,$$

where $s(t; p)$ is the model's contact coordinate from a diffrax solve of the window
(Tsit5, adaptive steps that step over the finger's acceleration jumps). $s$ is kept
free rather than pinned to the first sample, so that one noisy sample cannot bias
the fit.

**Newton steps.** Projected Levenberg–Marquardt (Gauss–Newton with Marquardt's scaled
damping) on $\tfrac12\lVert r\rVert^2$, with $J = \partial r/\partial p$ from `jax.jacfwd`
through the diffrax solve (`diffrax.ForwardMode`):

$$\big(J^\top J + \lambda\,\operatorname{diag} J^\top J\big)\,\delta = -J^\top r,
\qquad p \leftarrow \Pi(p + \delta),$$

with $\Pi$ the projection on the box of possible states (the contact on the edge,
bounded $\omega$ and tangential slip; see `NewtonEstimator`). A step is kept if it
does not increase the cost ($\lambda \leftarrow \lambda/3$), and is otherwise
rejected ($\lambda \leftarrow 4\lambda$); the step, with a floor on Marquardt's
diagonal, is `pushjax._estimators._least_squares`'s, which the calibration's
optimiser (`pushjax.levenberg_marquardt`) shares. Each window tries exactly `iterations`
steps (the first window, whose guess is the initial estimate rather than a
propagated fit, `first_iterations`), so the estimator is a fixed-shape `lax.scan`
that jits and vmaps; $\lambda$ starts at 1 and is carried from window to window.

**Warm start and output.** Each window's solve runs $S$ samples past its end. The
fitted trajectory at sample $S$ is the next window's starting guess (Zimmer's
propagation of the estimate), and the trajectory after sample $W$ is the on-line
estimate over the next stride. So `newton_run`'s estimate at $t_i$ uses only the
measurements up to $t_i$. Before the first window is full ($t < W/f_s$) the estimate
is the model run open-loop from $\hat x_0$.

**Initial pose** (Jia and Erdmann, "Pose and motion from contact", IJRR 18(5), 1999).
For a push that starts with the object at rest relative to the finger
($\omega_0 = 0$, $v_{T0} = v_{FT}$), the unknowns are $u_0$ and the nuisance $s_0$.
`initial_pose` fits them to the first samples by the same Levenberg–Marquardt steps,
from a grid of starting points across the edge, and keeps the best fit. The grid
picks the basin. In frictionless contact, at rest
$\dot\omega_0 = -u F_n/(u^2 + \rho^2)$ takes the same value at $u$ and $\rho^2/u$, so the
cost has two basins whenever both lie on the edge, and only the window's
higher-order terms tell them apart.

**Status.** Failures that depend on values are `NewtonStatus` flags, per window and
per run, never an exception or a NaN. A non-finite candidate is rejected. A window
whose every model solve fails holds the last finite estimate, and one whose output
error is not finite (a NaN sample marked valid) keeps propagating: both are
`FAILED`. A window whose RMS output error stays above `residual_tolerance` after its
steps is `DIVERGED`. An estimated contact off the edge is `OUTSIDE_EDGE`.

**Trials.** `newton_trial` is the Newton counterpart of `pushjax.gho_trial`: the same
`TrialConfig`, `Trial`, plant record, sensor readings and `TrialResult`, so both run on
the same trials (`pushjax.run_trials` with `TrialConfig(estimator=NewtonEstimator(...))`).
"""

from __future__ import annotations

import enum
from typing import ClassVar, NamedTuple

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx

from .._errors import InputError
from .._model._dynamics import contact_frame, frictionless_vector_field, rolling_vector_field
from .._model._push import Push, finger_motion, jump_times
from .._model._system import PushSystem, known_contact
from .._simulation._solve import solve_fixed_mode
from .._types import Array
from ._base import AbstractEstimator, EstimatorRun, EstimatorStatus, full_state, positive_number
from ._least_squares import projected_levenberg_marquardt

__all__ = [
    "NewtonDetails",
    "newton_estimate",
    "InitialPose",
    "NewtonEstimator",
    "NewtonRun",
    "NewtonState",
    "NewtonStatus",
    "initial_pose",
    "newton_init",
    "newton_run",
    "newton_step",
    "rest_state",
    "window_residual",
]

SOLVERS = ("projected", "optimistix")
INITIALS = ("pose", "estimate")


class NewtonStatus(enum.IntFlag):
    """Health of a window fit, as flags (combined with `|`; 0 is a clean fit).

    A run's status (`NewtonRun.status`) is `FAILED` if any window failed, combined
    with the flags of its last window that held valid data.
    """

    OK = 0
    OUTSIDE_EDGE = 1  # the estimated contact u is off the edge (u_lo, u_hi)
    DIVERGED = 2  # RMS output error above `residual_tolerance` after the window's steps
    FAILED = 4  # the window's solves failed (estimate held) or its output error is NaN

    @property
    def label(self) -> str:
        return "|".join(f.name.lower() for f in NewtonStatus if f and f in self) or "ok"


class NewtonEstimator(AbstractEstimator):
    """Parameters of Zimmer's moving-window Newton estimator (an immutable pytree).

    **Arguments**

    - `system`, `push`: the plant model and the known finger motion.
    - `window`: window length in seconds (default 0.1 s), rounded to `W` samples.
    - `stride`: time between window updates in seconds (default 0.02 s), rounded to
      `S` samples; `1 ≤ S ≤ W`.
    - `iterations`: Levenberg–Marquardt steps per window (default 2).
    - `first_iterations`: steps for the first window (default 10), whose starting
      guess is the initial estimate rather than a propagated fit.
    - `sample_rate`: the sensor rate `f_s` in Hz (default 2000, the paper's sensor).
    - `contact`: `"frictionless"` (state `(s, u, ω, v_T)`) or `"rolling"` (state
      `(s, u, ω)`). Default: from `system.contact_mu` (0 → frictionless,
      inf → rolling); a finite nonzero μ_c must say which.
    - `damping`: the initial λ (default 1: cautious first steps, since a full
      Gauss–Newton step from a poor guess tends to jump to the end of the edge).
    - `residual_tolerance`: RMS output error (cm) above which a window is `DIVERGED`
      (default 0.05 cm, i.e. 2.9° on a 1 cm finger: six times the paper's 0.5° noise).
    - `omega_bound`, `velocity_bound`: the search box. Candidates are projected on
      `u_lo ≤ u ≤ u_hi` (the contact is on the edge), `|ω| ≤ omega_bound` rad/s
      (default 20) and, for frictionless contact, `|v_T - v_FT| ≤ velocity_bound` cm/s
      (default `None`: `2|v_F(t)| + 1` at the window start). Without the box, a
      0.1 s window has spurious minima far off the edge (u at twice the edge length,
      v_T at tens of cm/s) that fit it to 1e-4 cm.
    - `rtol`, `atol`, `max_steps`: the diffrax settings of the window solves.
    - `solver`: the window's Levenberg–Marquardt steps. `"projected"` (default): the
      projected, Marquardt-scaled steps described in the module docstring, every
      candidate kept in the search box. `"optimistix"`: `optimistix.LevenbergMarquardt`
      (trust-region damping, QR solves), stepped `iterations + 1` times per window by
      its own `init`/`step` (so the count may be traced and the loop stays fixed-shape),
      with the result projected on the box only at the end of each window; the initial
      pose (`initial_pose`) always uses the projected steps, whose Jacobian it needs.
    - `initial`: how `estimate` starts its first window. `"pose"` (default): from the
      initial pose solved on that window's samples (`initial_pose`, which assumes the
      push starts with the object at rest relative to the finger), with `pose_starts`
      grid starts (default 8) plus the initial estimate's `u`, `pose_iterations` steps
      each (default 10). `"estimate"`: from the initial estimate (Zimmer's estimator
      alone).
    """

    name: ClassVar[str] = "newton"

    system: PushSystem
    push: Push
    damping: Array
    residual_tolerance: Array
    omega_bound: Array
    velocity_bound: Array | None
    window: int = eqx.field(static=True)
    stride: int = eqx.field(static=True)
    iterations: int = eqx.field(static=True)
    first_iterations: int = eqx.field(static=True)
    sample_rate: float = eqx.field(static=True)
    contact: str = eqx.field(static=True)
    rtol: float = eqx.field(static=True)
    atol: float = eqx.field(static=True)
    max_steps: int = eqx.field(static=True)
    solver: str = eqx.field(static=True)
    initial: str = eqx.field(static=True)
    pose_starts: int = eqx.field(static=True)
    pose_iterations: int = eqx.field(static=True)

    def __init__(
        self,
        system: PushSystem,
        push: Push,
        *,
        window: float = 0.1,
        stride: float = 0.02,
        iterations: int = 2,
        first_iterations: int = 10,
        sample_rate: float = 2000.0,
        contact: str | None = None,
        damping: float = 1.0,
        residual_tolerance: float = 0.05,
        omega_bound: float = 20.0,
        velocity_bound: float | None = None,
        rtol: float = 1e-8,
        atol: float = 1e-8,
        max_steps: int = 256,
        solver: str = "projected",
        initial: str = "pose",
        pose_starts: int = 8,
        pose_iterations: int = 10,
    ):
        sample_rate = positive_number(sample_rate, "newton.sample_rate")
        w = round(positive_number(window, "newton.window") * sample_rate)
        s = round(positive_number(stride, "newton.stride") * sample_rate)
        if w < 2:
            raise InputError(
                f"newton.window: {window} s is {w} samples at {sample_rate:g} Hz; a window "
                "needs at least 2 samples beyond its first"
            )
        if not 1 <= s <= w:
            raise InputError(
                f"newton.stride: {stride} s is {s} samples at {sample_rate:g} Hz; it must be "
                f"between 1 sample and the window ({w} samples)"
            )
        for name, value in [("iterations", iterations), ("first_iterations", first_iterations)]:
            if isinstance(value, bool) or int(value) != value or value < 1:
                raise InputError(f"newton.{name}: must be an integer >= 1, got {value!r}")
        contact = known_contact(system, contact, "newton.contact", "the estimator")
        if solver not in SOLVERS:
            raise InputError(f"newton.solver: must be one of {SOLVERS}, got {solver!r}")
        self.system = system
        self.push = push
        self.damping = jnp.asarray(positive_number(damping, "newton.damping"))
        self.residual_tolerance = jnp.asarray(
            positive_number(residual_tolerance, "newton.residual_tolerance")
        )
        self.omega_bound = jnp.asarray(positive_number(omega_bound, "newton.omega_bound"))
        self.velocity_bound = (
            None
            if velocity_bound is None
            else jnp.asarray(positive_number(velocity_bound, "newton.velocity_bound"))
        )
        self.window = w
        self.stride = s
        self.iterations = int(iterations)
        self.first_iterations = int(first_iterations)
        self.sample_rate = sample_rate
        self.contact = contact
        self.rtol = positive_number(rtol, "newton.rtol")
        self.atol = positive_number(atol, "newton.atol")
        self.max_steps = int(max_steps)
        self.solver = solver
        if initial not in INITIALS:
            raise InputError(f"newton.initial: must be one of {INITIALS}, got {initial!r}")
        for name, value in [("pose_starts", pose_starts), ("pose_iterations", pose_iterations)]:
            if isinstance(value, bool) or int(value) != value or value < 1:
                raise InputError(f"newton.{name}: must be an integer >= 1, got {value!r}")
        self.initial = initial
        self.pose_starts = int(pose_starts)
        self.pose_iterations = int(pose_iterations)

    def check_sample_rate(self, rate: float, where: str) -> None:
        """The windows count samples at `sample_rate`: the measurements must match it."""
        if float(rate) != self.sample_rate:
            raise InputError(
                f"{where}.sample_rate: {self.sample_rate:g} Hz, but the samples come at "
                f"{float(rate):g} Hz"
            )

    def flag_names(self) -> dict[str, int]:
        """The Newton flags counted in tables: windows off the edge, diverged windows."""
        return {
            "outside_edge": int(NewtonStatus.OUTSIDE_EDGE),
            "window_diverged": int(NewtonStatus.DIVERGED),
        }

    def estimate(self, times, s_measured, valid, estimate0, solver=None) -> EstimatorRun:
        """Run the estimator on samples at `t_i = i / sample_rate` (see `newton_estimate`)."""
        del times, solver  # the samples are at i / sample_rate; the window solves are own
        return newton_estimate(self, s_measured, valid, estimate0)


def _window_trajectory(est: NewtonEstimator, x0: Array, j, num: int) -> tuple[Array, Array]:
    """Model states `(num + 1, n)` at samples `j..j+num`, from the state `x0` at `t_j`.

    Returns `(states, ok)`. `ok` is False where the solve failed or went non-finite,
    and the states are then zeros.
    """
    ts = (j + jnp.arange(num + 1)) / est.sample_rate
    vector_field = (
        frictionless_vector_field if est.contact == "frictionless" else rolling_vector_field
    )

    def field(t, y, args):
        _, v_F, a_F = finger_motion(est.push, t)
        return vector_field(est.system, y, v_F, a_F)[0]

    sol = solve_fixed_mode(
        diffrax.ODETerm(field),
        x0,
        ts[0],
        ts[-1],
        rtol=est.rtol,
        atol=est.atol,
        max_steps=est.max_steps,
        # The finger acceleration jumps where the push's segments end: steps stop just
        # before and restart just after each jump, so that no Runge–Kutta stage
        # straddles one.
        jumps=jump_times(est.push),
        # Dense output evaluated at the samples at once: far quicker to compile (and to
        # run under vmap) than SaveAt(ts=...)'s per-step saving loop.
        dense=True,
        # Forward mode, because the Jacobian is taken by jax.jacfwd (few parameters).
        adjoint=diffrax.ForwardMode(),
    )
    ys = jax.vmap(sol.evaluate)(ts)
    ok = (sol.result == diffrax.RESULTS.successful) & jnp.all(jnp.isfinite(ys))
    return jnp.where(ok, ys, 0.0), ok


def window_residual(
    est: NewtonEstimator, x0: Array, j, s_measured: Array, valid: Array, extra: int = 0
) -> tuple[Array, tuple[Array, Array]]:
    r"""The output error $r_i = s(t_{j+i}; x_0) - \tilde s_{j+i}$ over one window, in cm.

    `x0` is the state `(n,)` at $t_j = j/f_s$. `s_measured` and `valid` have the
    shape `(M,)` of the window's samples. An invalid sample gives $r_i = 0$ whatever
    its value, NaN included. The model is solved `extra` samples past the window.
    Returns `(r, (states, ok))`, where `states` has the shape `(M + extra, n)`.
    """
    m = s_measured.shape[0]
    states, ok = _window_trajectory(est, x0, j, m - 1 + extra)
    # An invalid sample may hold NaN: select it away before subtracting.
    s_safe = jnp.where(valid, s_measured, 0.0)
    r = jnp.where(valid, states[:m, 0] - s_safe, 0.0)
    return r, (states, ok)


def _project(est: NewtonEstimator, x: Array, t) -> Array:
    """Project a candidate window start onto the search box (see `NewtonEstimator`)."""
    x = x.at[1].set(jnp.clip(x[1], est.system.u_lo, est.system.u_hi))
    x = x.at[2].set(jnp.clip(x[2], -est.omega_bound, est.omega_bound))
    if est.contact == "rolling":
        return x
    v_F = finger_motion(est.push, t)[1]
    v_FT = jnp.dot(v_F, contact_frame(est.system, x[0])[2])
    bound = est.velocity_bound
    bound = 2.0 * jnp.linalg.norm(v_F) + 1.0 if bound is None else bound
    return x.at[3].set(jnp.clip(x[3], v_FT - bound, v_FT + bound))


def _optimistix_levenberg_marquardt(residual, p0: Array, iterations, project):
    """`iterations` steps of `optimistix.LevenbergMarquardt` on `½|r(p)|²` from `p0`.

    Driven by the solver's own `init`/`step` inside a `fori_loop`, so `iterations` may
    be traced (the first window takes more) and every lane of a vmapped batch does the
    same work. Each optimistix step evaluates one candidate (the first, `p0` itself),
    so `iterations + 1` steps match `projected_levenberg_marquardt`'s evaluations. The
    Jacobian is forward-mode (`options={"jac": "fwd"}`), through the window's diffrax
    solve. Returns `(p, r, aux, ok, accepted)` at the last accepted point, projected
    on the search box.
    """
    solver = optx.LevenbergMarquardt(rtol=1e-12, atol=1e-12)
    options = {"jac": "fwd"}
    tags = frozenset()

    def fn(p, args):
        del args
        r, (aux, ok) = residual(p)
        # A failed window solve gives zero states: a large residual, never a NaN.
        return r, (aux, ok)

    # As optimistix's own loop does: closure-convert `fn`, so that the Jacobian's jaxpr
    # in the solver state is static and the same at every step; carry only the arrays.
    fn = eqx.filter_closure_convert(fn, p0, None)
    f_struct, aux_struct = jax.eval_shape(lambda p: fn(p, None), p0)
    state = solver.init(fn, p0, None, options, f_struct, aux_struct, tags)
    dynamic, static = eqx.partition(state, eqx.is_array)

    def body(i, carry):
        y, dynamic = carry
        y, st, _ = solver.step(fn, y, None, options, eqx.combine(dynamic, static), tags)
        return y, eqx.filter(st, eqx.is_array)

    y, dynamic = jax.lax.fori_loop(0, iterations + 1, body, (p0, dynamic))
    state = eqx.combine(dynamic, static)
    p = project(y)
    p = jnp.where(jnp.all(jnp.isfinite(p)), p, p0)
    r, (aux, ok) = residual(p)
    return p, r, aux, ok, state.num_accepted_steps.astype(jnp.int32)


class NewtonState(NamedTuple):
    """The estimator's state between windows (`newton_step` maps one to the next).

    - `index`: sample index `j` of the next window's start.
    - `start`: the state estimate `(n,)` at `t_j`, the next window's starting guess.
    - `estimate`: the latest on-line estimate `(n,)`, at the end of the last window
      (at t = 0 before the first).
    - `cost`: RMS output error of the last window's fit, cm.
    - `damping`: the Levenberg–Marquardt λ carried to the next window.
    - `accepted`: the number of steps the last window accepted.
    - `status`: `NewtonStatus` flags of the last window.
    """

    index: Array
    start: Array
    estimate: Array
    cost: Array
    damping: Array
    accepted: Array
    status: Array


def newton_init(est: NewtonEstimator, x_hat0: Array) -> NewtonState:
    """The state before the first window, from the initial estimate `(n,)` at t = 0.

    A non-finite `x_hat0` is replaced by the object at rest mid-edge, so that the
    outputs stay finite; `newton_run` flags such a run `FAILED`.
    """
    x_hat0 = jnp.asarray(x_hat0, dtype=float)
    mid = 0.5 * (est.system.u_lo + est.system.u_hi)
    x_hat0 = jnp.where(jnp.all(jnp.isfinite(x_hat0)), x_hat0, rest_state(est, 0.0 * mid, mid))
    return NewtonState(
        index=jnp.asarray(0, jnp.int32),
        start=x_hat0,
        estimate=x_hat0,
        cost=jnp.asarray(0.0),
        damping=est.damping,
        accepted=jnp.asarray(0, jnp.int32),
        status=jnp.asarray(NewtonStatus.OK, jnp.int32),
    )


def _fit_status(est: NewtonEstimator, ok, rms, u_hat) -> Array:
    off_edge = (u_hat <= est.system.u_lo) | (u_hat >= est.system.u_hi)
    flags = jnp.where(off_edge, int(NewtonStatus.OUTSIDE_EDGE), 0)
    flags = flags | jnp.where(rms > est.residual_tolerance, int(NewtonStatus.DIVERGED), 0)
    return jnp.where(ok, flags, int(NewtonStatus.FAILED)).astype(jnp.int32)


def newton_step(
    est: NewtonEstimator, state: NewtonState, s_measured: Array, valid: Array, iterations=None
) -> tuple[NewtonState, Array]:
    r"""Fit one window and move on by one stride: a pure step, like optax's `update`.

    `s_measured`, `valid`: the `(W + 1,)` samples `j..j+W` of the window that starts
    at `state.index = j`. Invalid samples are ignored. Runs `iterations` (default
    `est.iterations`; may be traced) Levenberg–Marquardt steps on the output error
    from `state.start`. Returns the new
    state (the start guess at `j + S`, the estimate at `j + W`) and the on-line
    estimates `(S, n)` at the samples `j + W + 1, …, j + W + S`.
    """
    W, S = est.window, est.stride
    j = state.index
    t_j = j / est.sample_rate
    start = jnp.where(jnp.all(jnp.isfinite(state.start)), state.start, state.estimate)

    def residual(x0):
        return window_residual(est, x0, j, s_measured, valid, extra=S)

    def project(x):
        return _project(est, x, t_j)

    iterations = est.iterations if iterations is None else iterations
    if est.solver == "optimistix":
        _, r, states, ok, accepted = _optimistix_levenberg_marquardt(
            residual, project(start), iterations, project
        )
        lam = state.damping  # optimistix keeps its trust region inside each window
    else:
        _, r, _, states, ok, lam, accepted = projected_levenberg_marquardt(
            residual, project(start), state.damping, iterations, project
        )
    rms = jnp.sqrt(jnp.sum(r**2) / jnp.maximum(jnp.sum(valid), 1))
    # A NaN measurement marked valid leaves the fit undefined but the propagation fine.
    fit_ok = ok & jnp.isfinite(rms)
    estimate = jnp.where(ok, states[W], state.estimate)
    # A failed window holds the last finite estimate over the stride.
    prediction = jnp.where(ok, states[W + 1 :], jnp.broadcast_to(state.estimate, (S, est.order)))
    new_state = NewtonState(
        index=j + S,
        start=jnp.where(ok, states[S], state.start),
        estimate=estimate,
        cost=jnp.where(fit_ok, rms, jnp.inf),
        damping=lam,
        accepted=accepted,
        status=_fit_status(est, fit_ok, rms, estimate[1]),
    )
    return new_state, prediction


class NewtonRun(NamedTuple):
    """A run of the estimator over a record of `N` samples (see `newton_run`).

    - `states`: `(N, 4)` on-line estimates `(s, u, ω, v_T)` at `t_i = i / f_s`.
    - `window_end`: `(K,)` the sample index at which each window's fit is available.
    - `window_cost`: `(K,)` RMS output error of each window's fit, cm (inf if failed).
    - `window_status`: `(K,)` `NewtonStatus` flags of each window.
    - `accepted`: `(K,)` accepted Levenberg–Marquardt steps per window.
    - `status`: the run's `NewtonStatus` (see there).
    """

    states: Array
    window_end: Array
    window_cost: Array
    window_status: Array
    accepted: Array
    status: Array


def num_windows(est: NewtonEstimator, num_samples: int) -> int:
    """The number of windows that make the on-line estimate cover `num_samples` samples."""
    return max(0, -(-(num_samples - 1 - est.window) // est.stride))


def newton_run(
    est: NewtonEstimator,
    x_hat0: Array,
    s_measured: Array,
    valid: Array | None = None,
    *,
    start: Array | None = None,
) -> NewtonRun:
    """Run the estimator over measurements `s_measured` `(N,)` (cm) at `t_i = i / f_s`.

    `x_hat0` is the initial estimate `(n,)` at t = 0 (a 4-state's `v_T` is dropped for
    rolling). It is run open-loop until the first window is full, and is the first
    window's starting guess unless `start` `(n,)` (a state at t = 0 found from that
    window's samples, such as `initial_pose`'s) replaces it. `valid` `(N,)` marks the
    usable samples (default: all). Windows whose last sample is invalid still
    propagate the estimate but do not set the run's status. Pure and single-sample:
    vmap it over trials.
    """
    s_measured = jnp.asarray(s_measured, dtype=float)
    x_hat0 = jnp.asarray(x_hat0, dtype=float)[: est.order]
    n = s_measured.shape[0]
    valid = jnp.ones(n, bool) if valid is None else jnp.asarray(valid, bool)
    W, S = est.window, est.stride
    K = num_windows(est, n)
    pad = max(0, W + K * S + 1 - n)
    s_pad = jnp.concatenate([s_measured, jnp.zeros(pad)])
    valid_pad = jnp.concatenate([valid, jnp.zeros(pad, bool)])
    state0 = newton_init(est, x_hat0)
    # Before the first full window, the estimate is the model run open-loop from x_hat0.
    open_loop, ok0 = _window_trajectory(est, state0.start, 0, min(W, n - 1))
    open_loop = jnp.where(ok0, open_loop, state0.start)
    ok0 = ok0 & jnp.all(jnp.isfinite(x_hat0))
    if start is not None:
        start = jnp.asarray(start, dtype=float)[: est.order]
        state0 = state0._replace(start=jnp.where(jnp.all(jnp.isfinite(start)), start, state0.start))

    def body(state, k):
        j = k * S
        s_win = jax.lax.dynamic_slice(s_pad, (j,), (W + 1,))
        v_win = jax.lax.dynamic_slice(valid_pad, (j,), (W + 1,))
        iterations = jnp.where(k == 0, est.first_iterations, est.iterations)
        new, prediction = newton_step(est, state, s_win, v_win, iterations)
        return new, (prediction, new.cost, new.status, new.accepted)

    _, (pred, cost, status, accepted) = jax.lax.scan(body, state0, jnp.arange(K, dtype=jnp.int32))
    states = jnp.concatenate([open_loop, pred.reshape(K * S, est.order)])[:n]
    ts = jnp.arange(n) / est.sample_rate
    states = jax.vmap(lambda x, t: full_state(est.system, est.push, t, x))(states, ts)
    window_end = W + jnp.arange(K) * S
    active = valid_pad[window_end]
    failed = ~ok0 | jnp.any((status & int(NewtonStatus.FAILED)) != 0)
    last = jnp.max(jnp.where(active, jnp.arange(K), -1), initial=-1)
    last_status = jnp.where(last >= 0, status[jnp.maximum(last, 0)], 0)
    run_status = last_status | jnp.where(failed, int(NewtonStatus.FAILED), 0)
    return NewtonRun(
        states=states,
        window_end=window_end,
        window_cost=cost,
        window_status=status,
        accepted=accepted,
        status=run_status.astype(jnp.int32),
    )


class InitialPose(NamedTuple):
    r"""The result of `initial_pose`.

    - `u`, `s`: the fitted `u₀` and `s₀`, cm.
    - `u_std`: the Gauss–Newton standard error of `u₀`,
      $\hat\sigma\,[(J^\top J)^{-1}]_{uu}^{1/2}$ with $\hat\sigma$ the RMS output error
      (the linearised covariance for i.i.d. Gaussian noise), cm.
    - `cost`: the best start's RMS output error, cm (inf if every start failed).
    - `start_u`, `start_cost`: every start's fitted `u₀` and RMS error.
    - `status`: `NewtonStatus`: `FAILED` if no start gave a finite fit, `DIVERGED` if
      the best RMS error is above the tolerance, `OUTSIDE_EDGE` if `u₀` is on an end
      of the edge.
    """

    u: Array
    s: Array
    u_std: Array
    cost: Array
    start_u: Array
    start_cost: Array
    status: Array


def rest_state(est: NewtonEstimator, s0, u0) -> Array:
    """The state `(n,)` at rest relative to the finger at t = 0: `ω = 0`, `v_T = v_FT`."""
    if est.contact == "rolling":
        return jnp.stack([s0, u0, jnp.zeros_like(u0)])
    v_F = finger_motion(est.push, 0.0)[1]
    v_T = jnp.dot(v_F, contact_frame(est.system, s0)[2])
    return jnp.stack([s0, u0, jnp.zeros_like(u0), v_T])


def initial_pose(
    est: NewtonEstimator,
    s_measured: Array,
    valid: Array | None = None,
    *,
    starts: int = 8,
    iterations: int = 10,
    u_guess=None,
) -> InitialPose:
    r"""Solve for the initial contact `u₀` from the first contact samples (IJRR 1999).

    The push starts with the object at rest relative to the finger, so the state is
    $x_0 = (s_0, u_0, 0, v_{FT})$ and only $u_0$, with the nuisance $s_0$, is unknown.
    Minimises $\sum_i (s(t_i; s_0, u_0) - \tilde s_i)^2$ over the samples `s_measured`
    `(M,)` at $t_i = i/f_s$ from t = 0 (e.g. the first 20–100 ms). It runs
    `iterations` Levenberg–Marquardt steps from each of `starts` points evenly spaced
    inside the edge (plus `u_guess`, if given), with $s_0$ started at the first
    sample, and returns the best fit. The grid picks the basin (see the module
    docstring). Pure and single-sample.
    """
    s_measured = jnp.asarray(s_measured, dtype=float)
    m = s_measured.shape[0]
    valid = jnp.ones(m, bool) if valid is None else jnp.asarray(valid, bool)
    lo, hi = est.system.u_lo, est.system.u_hi
    grid = lo + (hi - lo) * (jnp.arange(starts) + 0.5) / starts
    if u_guess is not None:
        u_guess = jnp.asarray(u_guess, float)
        # A NaN guess would start a solve at NaN: fall back to the middle of the edge.
        u_guess = jnp.where(jnp.isfinite(u_guess), jnp.clip(u_guess, lo, hi), 0.5 * (lo + hi))
        grid = jnp.concatenate([grid, u_guess[None]])
    s_first = jnp.where(valid[0], s_measured[0], 0.0)

    def residual(q):
        r, (_, ok) = window_residual(est, rest_state(est, q[0], q[1]), 0, s_measured, valid)
        return r, (jnp.zeros(()), ok)

    def project(q):
        return q.at[1].set(jnp.clip(q[1], lo, hi))

    def solve(u_start):
        q, r, J, _, ok, _, _ = projected_levenberg_marquardt(
            residual, jnp.stack([s_first, u_start]), est.damping, iterations, project
        )
        rms = jnp.sqrt(jnp.sum(r**2) / jnp.maximum(jnp.sum(valid), 1))
        return q, jnp.where(ok, rms, jnp.inf), J

    # Starts one after the other: on CPU a vmap of the window solve is several times
    # slower than a loop over it.
    qs, costs, jacobians = jax.lax.map(solve, grid)
    best = jnp.argmin(costs)
    q, cost, J = qs[best], costs[best], jacobians[best]
    finite = jnp.isfinite(cost)
    # A fit that the projection pinned to an end of the edge is OUTSIDE_EDGE.
    status = _fit_status(est, finite, cost, q[1])
    JtJ = J.T @ J
    # det(JᵀJ) = 0 (a window that cannot see u₀) would make the inverse inf or NaN.
    det = JtJ[0, 0] * JtJ[1, 1] - JtJ[0, 1] ** 2
    regular = finite & (det > 1e-300)
    var_u = JtJ[0, 0] / jnp.where(regular, det, 1.0)
    u_std = jnp.where(regular, jnp.where(finite, cost, 0.0) * jnp.sqrt(var_u), jnp.inf)
    return InitialPose(
        u=q[1],
        s=q[0],
        u_std=u_std,
        cost=cost,
        start_u=qs[:, 1],
        start_cost=costs,
        status=status,
    )


def newton_estimate(
    est: NewtonEstimator, s_measured: Array, valid: Array, estimate0: Array, use_pose=None
) -> EstimatorRun:
    """Zimmer's estimator `est` over one run of samples, started as `est.initial` says.

    `s_measured` `(N,)` are the readings (cm) at `t_i = i / est.sample_rate`, `valid`
    `(N,)` marks the usable ones, `estimate0` `(n,)` is the initial estimate.

    The first window's samples give the initial pose (`initial_pose`); with
    `initial="pose"` its fit starts the first window when it succeeded, otherwise (or
    with `initial="estimate"`) `estimate0` does. Returns the on-line estimates
    (`newton_run`) as an `EstimatorRun`, with the `NewtonRun` flags in `flags`,
    `FAILED` in the neutral status, and the `NewtonDetails` in `details`. `use_pose`
    (a bool, may be traced: both starts are computed and one is selected) overrides
    `est.initial`.
    """
    num = s_measured.shape[0]
    if num < est.window + 1:
        raise InputError(
            f"newton.window: {est.window / est.sample_rate} s is longer than the "
            f"{(num - 1) / est.sample_rate} s of samples"
        )
    first = slice(0, est.window + 1)
    guess = jnp.asarray(estimate0, dtype=float)
    pose = initial_pose(
        est,
        s_measured[first],
        valid[first],
        starts=est.pose_starts,
        iterations=est.pose_iterations,
        u_guess=guess[1],
    )
    pose_ok = (pose.status & int(NewtonStatus.FAILED)) == 0
    use_pose = est.initial == "pose" if use_pose is None else use_pose
    start = jnp.where(use_pose & pose_ok, rest_state(est, pose.s, pose.u), guess)
    run = newton_run(est, guess, s_measured, valid, start=start)
    solves = num_windows(est, num) * (est.iterations + 1) + est.first_iterations - est.iterations
    failed = (run.status & int(NewtonStatus.FAILED)) != 0
    return EstimatorRun(
        states=run.states,
        status=jnp.where(failed, int(EstimatorStatus.FAILED), 0).astype(jnp.int32),
        flags=jnp.asarray(run.status, jnp.int32),
        num_steps=jnp.asarray(solves, jnp.int32),
        details=NewtonDetails(status=run.status, pose=pose, window_cost=run.window_cost),
    )


class NewtonDetails(NamedTuple):
    """The Newton estimator's own diagnostics of one run (`EstimatorRun.details`).

    - `status`: the run's `NewtonStatus` flags (`NewtonRun.status`).
    - `pose`: the `InitialPose` solved on the first window (for either `initial`).
    - `window_cost`: `(K,)` RMS output error of each window, cm.
    """

    status: Array
    pose: InitialPose
    window_cost: Array
