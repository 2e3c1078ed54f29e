r"""Simulation of one push on a fixed time grid: Runge–Kutta steps synchronous with the
samples, with the contact mode chosen at the start of each step.

`simulate_grid` integrates the model of `pushjax.simulate` (MODEL.md's reduced 4-state
$x = (s, u, \omega, v_T)$, the same modes and the same rules for choosing them) on a
grid fixed before the solve, as one `jax.lax.scan` of a fixed length:

- **The grid.** The samples $t_i = i\,T/(K-1)$ (`linspace(0, duration, K)`), each
  interval cut into `substeps` equal steps of $h = T/((K-1)\,n)$, and the finger's
  acceleration jumps (`pushjax.jump_times`) inserted as grid points, so that the
  finger acceleration $a$ is constant over each step (it is read at the step's
  midpoint) and its velocity exact, $v_F(t_j + \tau) = v_F(t_j) + a\tau$.
- **The mode of a step** is chosen at its start $(t_j, x_j)$ by the model's rule,
  `pushjax.select_mode`, with the simulator's memory of the slip's sign: a contact
  that rolled, or that slid with sign $\sigma$ and whose slip
  $\sigma(v_T - d\omega - v_{FT})$ has reached zero or turned within the last step,
  is stuck: its state goes onto the no-slip manifold, $v_T = v_F\cdot T + d\,\omega$
  (which a rolling step keeps only to $O(h^5)$, and which a sliding step overshoots
  by its last part), and rolling is kept while its force is inside the cone, else
  the contact slides the way the force needs. A contact that still slips its way
  slides on.
- **A step** is the classical Runge–Kutta step of order 4 in that mode (Kutta 1901;
  Hairer, Nørsett and Wanner, *Solving ODEs I*, §II.1), local error $O(h^5)$:
  $k_1 = f_m(t_j, x_j)$, $k_2 = f_m(t_j + h/2, x_j + h k_1/2)$,
  $k_3 = f_m(t_j + h/2, x_j + h k_2/2)$, $k_4 = f_m(t_j + h, x_j + h k_3)$,
  $x_{j+1} = x_j + h(k_1 + 2k_2 + 2k_3 + k_4)/6$. It is stable for
  $\lambda h < 2.78$, and support friction makes the model stiff at low speed,
  $\lambda = \mu g/|v|$: `grid_substeps` chooses $n$ from the push's speed.
- **The ends** are the simulator's conditions (`_events.violations`, each
  $g_c < 0$ while the model holds), checked at each step's start $t_j$: a condition
  that crossed zero within the last step, evaluated in that step's mode and
  acceleration, $g_c(x_{j-1}) \le 0 < g_c(x_j)$, ends the push at the secant's time
  $t_{j-1} + h\,g_c(x_{j-1})/(g_c(x_{j-1}) - g_c(x_j))$ with the state interpolated
  linearly there (errors $O(h^2)$: at most $h^2|\ddot g|/(8|\dot g|)$ in the time);
  separation ($f_n < 0$) and the Painlevé margin also end it on their level at $t_j$,
  in the new mode and acceleration (as the simulator checks a segment's start: a jump
  of the finger's acceleration may make the force tensile at once). The outcome is
  the simulator's.
- **One evaluation per stage.** The scan runs over the stages, four per step: each
  evaluates support friction (`pushjax.contact_friction`) once, and at a step's
  first stage the same values serve the mode's choice, the conditions, the slope and
  the sample's contact force, so the compiled program holds the model once; the
  first stage's extra work is a `lax.cond` on the stage's index, which every lane of
  a vmap (over trials, or `jax.jacfwd`'s tangents) shares. After an end, the first
  stages evaluate the final state with the finger's inputs at the end time: the force
  of the held samples, as `pushjax.simulate` reports it.

**What differs from `pushjax.simulate`.** The step size is fixed rather than controlled
by a tolerance, and a mode switch falls on a step's start rather than at its root (the
simulator locates its events to ~1e-13 s): the error is $O(h^4)$ between switches, and
a switch is up to one step $h$ late. Sticking to slipping changes the vector field
continuously (the force is on the cone's edge in both modes), so its lateness costs
$O(h^2)$ in the state; slipping to sticking changes $\dot\omega$ by a jump $\Delta$,
which costs up to $h\,\Delta$ in ω until friction damps it. The derivative (`jax.jvp`,
`jax.jacfwd`) is that of the fixed steps, with the mode of each step held fixed: it
leaves out the motion of a switch time with the parameters (the simulator's root find
includes it), a term of the same order, $h\,\Delta$; the motion of an end is in it
(through the secant). In exchange the program has no while loop of unknown length, no
step-size controller and no root finder: it compiles several times faster, and its
cost is known in advance (but it takes every step: at 250 Hz it runs a few times
slower than the simulator, whose steps are tens of ms long on a smooth push). A
chattering contact needs no switch budget (`TOO_MANY_SWITCHES` is never reported): a
step has one mode.

On the square of the MIT data (tests/test_grid_simulation.py), one 4 ms step per
sample at 10 cm/s keeps the contact force within ~150 dyn of `pushjax.simulate`
(against the readings' noise of 10⁴–2·10⁴ dyn) and the pose within ~1e-3 cm.

Value-dependent failures are never exceptions: a non-finite state ends the push as
`SOLVER_FAILED` at the start of the step that produced it, and every returned number
is finite.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._model._dynamics import (
    Mode,
    contact_frame,
    frozen_friction,
    mode_vector_field,
    select_mode,
    slip_velocity,
)
from .._model._push import Push, finger_motion, jump_times
from .._model._system import PushSystem
from .._types import Array, ContactState
from ._events import Condition, violations
from ._simulate import _ENDING_EVENTS, _Carry, _finish, _initial_carry, _placeholder_state
from ._trajectory import Outcome, Trajectory

__all__ = ["grid_substeps", "simulate_grid"]

#: The longest step (s) `grid_substeps` allows.
MAX_STEP = 5e-3
#: The step `grid_substeps` allows, as a multiple of support friction's relaxation
#: time $|v|/(\mu g)$ (module docs): a push at MIT Push's 10 cm/s, whose window starts
#: at 1 cm/s, takes one step per 4 ms sample interval ($\lambda h = 1.2$).
STIFF_STEP = 1.2
#: The most steps per sample interval `grid_substeps` gives.
MAX_SUBSTEPS = 64

#: The conditions that end the push (`_events.violations`), and their outcomes.
_ENDS = (
    Condition.EDGE_LO,
    Condition.EDGE_HI,
    Condition.SEPARATION,
    Condition.REST,
    Condition.PAINLEVE,
)
_END_OUTCOMES = tuple(int(_ENDING_EVENTS[c]) for c in _ENDS)
#: Which end on their level at a step's start (as the simulator checks a segment's
#: start: a tensile force, or an ill-posed sliding mode, under a new acceleration),
#: and which only on crossing zero (an end of the edge, rest: a start already there is
#: not one).
_LEVEL = tuple(c in (Condition.SEPARATION, Condition.PAINLEVE) for c in _ENDS)
#: The classical Runge–Kutta stages: where each is evaluated (fraction of the step,
#: from the previous stage's slope) and its weight in the step.
_STAGE_AT = (0.0, 0.5, 0.5, 1.0)
_STAGE_WEIGHT = (1.0, 2.0, 2.0, 1.0)


def simulate_grid(
    system: PushSystem,
    push: Push,
    state0: ContactState,
    duration,
    *,
    num_samples: int = 301,
    substeps: int = 4,
) -> Trajectory:
    """Simulate one push for `duration` seconds from `state0 = (s, u, omega, v_T)` on a
    fixed grid of Runge–Kutta steps (module docs).

    The initial mode is `pushjax.select_mode` at `state0`, and a bad start ends as in
    `pushjax.simulate`. Samples are `linspace(0, duration, num_samples)`, and every
    sample interval is `substeps` equal steps (one more where an acceleration jump of
    the finger cuts a step). Pure and single-sample: vmap it over systems, pushes,
    initial states or durations; one jit serves the batch.

    **Arguments** (besides the system, push, initial state and duration in s):

    - `num_samples`: the number of samples K (static: a new value recompiles).
    - `substeps`: Runge–Kutta steps per sample interval n (static). The error is
      $O(h^4)$ in the step $h$ = `duration / ((num_samples - 1) n)`, and a contact
      mode switch is up to one step late (module docs);
      `tests/test_grid_simulation.py` measures both against `pushjax.simulate`.

    **Returns** a `pushjax.Trajectory` with the simulator's conventions: after an
    early end, one extra valid sample at `end_time`, then the final state held;
    `outcome` one of the simulator's (never `TOO_MANY_SWITCHES`); `num_switches` the
    contact-mode switches. Differentiable by `jax.jvp`, `jax.jacfwd` and `jax.grad`
    as it stands (no adjoint to choose), with the mode of each step held fixed.
    """
    if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
        raise ValueError(f"simulate_grid: substeps must be an integer >= 1, got {substeps!r}")
    # Arrays, so that new values of a Python float duration do not recompile.
    return _simulate_grid(
        system,
        push,
        jnp.asarray(state0, dtype=float),
        jnp.asarray(duration, dtype=float),
        num_samples=num_samples,
        substeps=substeps,
    )


def grid_substeps(system: PushSystem, push: Push, interval: float) -> int:
    r"""Runge–Kutta steps per sample interval for `simulate_grid`, from concrete values
    (outside `jit`).

    Support friction makes the model stiff at low speed: a perturbation of the object's
    velocity $v$ turns the friction force $-\mu g\,\hat v$ and relaxes at the rate
    $\lambda = \mu g/|v|$ (294 s⁻¹ at 1 cm/s for μ = 0.3). The classical Runge–Kutta
    step is stable for $\lambda h < 2.78$ and, on the MIT square, keeps the contact
    force within ~150 dyn of `pushjax.simulate` for $\lambda h \le$ `STIFF_STEP` = 1.2
    (tests/test_grid_simulation.py; 10 cm/s pushes, windows starting at 1 cm/s), a
    percent or two of the force sensor's noise. The speed is the finger's at t = 0 (the
    object moves with it then), at least a tenth of its largest (at a segment's end),
    since a push from rest is slow only briefly.

    **Arguments:** `system` (its `support_mu` and `gravity`), `push` and `interval`, the
    sample interval (s).

    **Returns** the fewest steps per interval, between 1 and `MAX_SUBSTEPS`, that keep
    each within `MAX_STEP` and $\lambda h \le$ `STIFF_STEP`. Raises
    `jax.errors.ConcretizationTypeError` (or `TracerArrayConversionError`) for traced
    values.
    """
    v0 = np.asarray(push.velocity, dtype=float)
    steps = np.asarray(push.durations, dtype=float)[:, None] * np.asarray(
        push.accelerations, dtype=float
    )
    speeds = np.linalg.norm(v0 + np.concatenate([np.zeros((1, 2)), np.cumsum(steps, 0)]), axis=1)
    speed = max(float(speeds[0]), 0.1 * float(speeds.max()))
    rate = float(system.support_mu) * float(system.gravity)
    # A finger at rest throughout, or no support friction: nothing stiff.
    step = MAX_STEP if speed == 0 or rate <= 0 else min(MAX_STEP, STIFF_STEP * speed / rate)
    return int(min(MAX_SUBSTEPS, max(1, math.ceil(float(interval) / step - 1e-9))))


class _GridCarry(NamedTuple):
    """The scan's state, between two Runge–Kutta stages."""

    y: Array  # state (4,) at the current step's start
    mode: Array  # `Mode` of the current step
    stepping: Array  # the current step integrates (the push goes on)
    slope: Array  # the last stage's slope (4,)
    total: Array  # the weighted sum of the step's slopes so far (4,)
    done: Array  # the push has ended (its outcome is final)
    outcome: Array  # `Outcome`
    t_end: Array  # when it ended (s); meaningful once done
    switches: Array  # contact-mode switches so far
    t_last: Array  # the last step's start (s) and length (s)
    dt_last: Array
    y_last: Array  # the state (4,) at its start
    g_last: Array  # the ending conditions (`_ENDS`) there
    a_last: Array  # the finger acceleration (2,) over it
    v_end: Array  # the finger velocity (2,) and acceleration (2,) at the end
    a_end: Array


class _Stage(NamedTuple):
    """The scanned input of one stage: its step and the finger over that step."""

    t: Array  # the step's start (s)
    dt: Array  # the step's length (s)
    v0: Array  # finger velocity (2,) at the step's start, cm/s
    a: Array  # finger acceleration (2,) over the step, cm/s²
    index: Array  # the stage, 0 to 3


@eqx.filter_jit
# Counts its traces (eqx.debug.get_num_traces), for no-recompile checks; free at run time.
@eqx.debug.assert_max_traces(max_traces=None)
def _simulate_grid(system, push, state0, duration, *, num_samples, substeps):
    """The scan of `simulate_grid` (arguments as there, `state0` and `duration` arrays)."""
    ts = jnp.linspace(0.0, duration, num_samples)
    times, steps, rows = _step_grid(push, ts, substeps)
    v0 = jax.vmap(lambda t: finger_motion(push, t)[1])(times)
    a = jax.vmap(lambda t: finger_motion(push, t)[2])(times + 0.5 * steps)
    stages = len(_STAGE_AT)
    scanned = _Stage(
        t=jnp.repeat(times, stages),
        dt=jnp.repeat(steps, stages),
        v0=jnp.repeat(v0, stages, axis=0),
        a=jnp.repeat(a, stages, axis=0),
        index=jnp.tile(jnp.arange(stages), times.shape[0]),
    )
    start = _initial_carry(system, push, state0, jump_times(push), duration, 1)
    zeros = jnp.zeros(4)
    carry = _GridCarry(
        y=start.y,
        mode=start.mode,
        stepping=jnp.asarray(False),
        slope=zeros,
        total=zeros,
        done=start.done,
        outcome=start.outcome,
        t_end=jnp.zeros(()),
        switches=jnp.zeros((), jnp.int32),
        t_last=jnp.zeros(()),
        dt_last=jnp.zeros(()),
        y_last=start.y,
        # Positive: nothing crossed before the first step (a violated level
        # condition, separation or Painlevé, still ends the push at t = 0).
        g_last=jnp.ones(len(_ENDS)),
        a_last=jnp.zeros(2),
        v_end=jnp.zeros(2),
        a_end=jnp.zeros(2),
    )
    final, (ys, modes, forces) = jax.lax.scan(
        lambda c, stage: _grid_stage(system, push, c, stage), carry, scanned
    )
    t_end = jnp.where(final.done, final.t_end, duration)
    # After an early end, the samples up to it (the simulator's end sample then
    # stands at `t_end`); none after an invalid start.
    recorded = (ts <= t_end) & (final.outcome != Outcome.INVALID_INITIAL)
    # Sample i is the first stage of its grid point.
    at = rows * stages
    # The simulator's final carry (`_simulate._finish`): the same end sample and hold.
    return _finish(
        system,
        push,
        ts,
        _Carry(
            segment=jnp.zeros((), jnp.int32),
            t=t_end,
            y=final.y,
            mode=final.mode,
            done=jnp.asarray(True),
            outcome=final.outcome,
            switches=final.switches,
            samples=ys[at],
            sample_modes=modes[at],
            sample_valid=recorded,
        ),
        forces=forces[at],
        # The last point's first stage: the force at the end (a held push's).
        final_force=forces[-stages],
    )


def _step_grid(push: Push, ts: Array, substeps: int) -> tuple[Array, Array, Array]:
    """The grid of steps: `(times (G,), lengths (G,), rows (K,))`.

    `substeps` points per sample interval, the acceleration jumps in `[0, duration]`
    (those past it are clipped to the end: steps of length 0) and the end once more,
    sorted; the last point has a step of length 0. `rows[i]` is the grid point of
    sample `i`: the first at its time (a jump at the same instant follows as a step of
    length 0, and the sample's acceleration is the one after it, as `finger_motion` is
    right-continuous).
    """
    fraction = jnp.arange(substeps) / substeps
    base = (ts[:-1, None] + (ts[1:] - ts[:-1])[:, None] * fraction).reshape(-1)
    base = jnp.concatenate([base, ts[-1:]])
    jumps = jnp.sort(jnp.clip(jump_times(push), 0.0, ts[-1]))
    # One more point at the end: its first stage gives the force at the end state.
    times = jnp.sort(jnp.concatenate([base, jumps, ts[-1:]]))
    steps = jnp.concatenate([jnp.diff(times), jnp.zeros(1)])
    rows = jnp.arange(ts.shape[0]) * substeps + jnp.searchsorted(jumps, ts, side="left")
    return times, steps, rows


def _no_slip(system: PushSystem, y, v_F) -> Array:
    """`y` with $v_T = v_F\\cdot T + d\\,\\omega$ (zero slip)."""
    tangent = contact_frame(system, y[0])[2]
    return y.at[3].set(jnp.dot(v_F, tangent) + system.d * y[2])


def _stuck(system: PushSystem, mode, y, v_F) -> Array:
    """Whether the contact is stuck at the start of a step: it rolled, or it slid and
    its slip has reached zero or turned since (module docs)."""
    sliding = (mode == Mode.SLIDING_POSITIVE) | (mode == Mode.SLIDING_NEGATIVE)
    sigma = jnp.where(mode == Mode.SLIDING_POSITIVE, 1.0, -1.0)
    return (mode == Mode.ROLLING) | (sliding & (sigma * slip_velocity(system, y, v_F) <= 0.0))


def _step_start(
    system: PushSystem, push: Push, carry: _GridCarry, stage: _Stage, y0, x, friction
) -> tuple[_GridCarry, Array]:
    """A step's start (module docs): the mode, and the ends since the last step's start.

    `y0` is the step's start state (on the no-slip manifold when stuck), `x` the same
    where the push goes on (else the placeholder) and `friction` the support friction
    there. Returns `(carry, sample_mode)`: the carry with the step's state (the end
    state if the push ends), its mode and whether it integrates, and the mode of the
    sample at this point.
    """
    going = ~carry.done
    chosen = select_mode(system, x, stage.v0, stage.a, friction=friction)
    mode = jnp.where(going, chosen, carry.mode).astype(jnp.int32)
    ends_at = jnp.asarray(_ENDS)
    # The ends: a condition that crossed zero within the last step (in its mode and
    # acceleration, in which it is continuous), or a level condition violated now (in
    # the new mode and acceleration: a jump of the finger's may make the force tensile).
    g = violations(system, mode, x, stage.v0, stage.a, friction=friction)[ends_at]
    g_end = violations(system, carry.mode, x, stage.v0, carry.a_last, friction=friction)[ends_at]
    crossed = going & (carry.g_last <= 0.0) & (g_end > 0.0)
    fires = crossed | (going & jnp.asarray(_LEVEL) & (g > 0.0))
    # Where it crossed, the secant's fraction g_last / (g_last - g_end) of the last step
    # lies in [0, 1]; elsewhere the difference may be 0 (0/0, NaN derivatives): use -1.
    gap = jnp.where(crossed, carry.g_last - g_end, -1.0)
    fraction = jnp.where(fires, jnp.where(crossed, carry.g_last / gap, 1.0), jnp.inf)
    which = jnp.argmin(fraction)
    ends = jnp.any(fires)
    part = jnp.where(ends, fraction[which], 1.0)
    moves = going & ~ends
    # An end inside the last step keeps that step's mode; one on its level, now, the
    # mode chosen now. The sample here is the last step's end, in its mode, unless the
    # push goes on (the simulator records a sample at a segment's end in the segment's
    # mode).
    sample_mode = jnp.where(moves, mode, carry.mode)
    mode = jnp.where(ends & crossed[which], carry.mode, mode)
    t_end = jnp.where(crossed[which], carry.t_last + part * carry.dt_last, stage.t)
    _, v_end, a_end = finger_motion(push, t_end)
    new = carry._replace(
        y=jnp.where(ends, carry.y_last + part * (y0 - carry.y_last), y0),
        mode=mode,
        stepping=moves,
        done=carry.done | ends,
        outcome=jnp.where(ends, jnp.asarray(_END_OUTCOMES)[which], carry.outcome).astype(
            jnp.int32
        ),
        t_end=jnp.where(ends, t_end, carry.t_end),
        v_end=jnp.where(ends, v_end, carry.v_end),
        a_end=jnp.where(ends, a_end, carry.a_end),
        switches=carry.switches + (moves & (mode != carry.mode)).astype(jnp.int32),
        t_last=jnp.where(going, stage.t, carry.t_last),
        dt_last=jnp.where(going, stage.dt, carry.dt_last),
        y_last=jnp.where(going, y0, carry.y_last),
        g_last=jnp.where(going, g, carry.g_last),
        a_last=jnp.where(going, stage.a, carry.a_last),
    )
    return new, sample_mode


def _grid_stage(system: PushSystem, push: Push, carry: _GridCarry, stage: _Stage):
    """One Runge–Kutta stage; at a step's first, `_step_start` too. Returns `(carry,
    (y, mode, force))`: the sample at the step's start, `force` `(2,)` its contact force
    `(f_n, f_t)` per unit mass (for an ended push, the force at the end state with the
    finger's inputs at the end time, as `pushjax.simulate` holds it).

    Support friction is evaluated once per stage, at the stage's point (at the first,
    the step's start), and serves the mode's choice, the ends, the slope and the force:
    the program holds the model once. `_step_start` is a `lax.cond` on the stage's
    index, which is the same for every lane of a vmap (over trials or tangents), so
    that only a step's first stage pays for it.
    """
    first = stage.index == 0
    going = ~carry.done
    held = first & carry.done
    at = jnp.asarray(_STAGE_AT)[stage.index]
    stuck = going & _stuck(system, carry.mode, carry.y, stage.v0)
    y0 = jnp.where(stuck, _no_slip(system, carry.y, stage.v0), carry.y)
    live = jnp.where(first, going, carry.stepping)
    x = jnp.where(first, y0, carry.y + at * stage.dt * carry.slope)
    # Lanes with nothing to integrate evaluate a well-posed placeholder (a
    # frictionless contact at rest, mid-edge), whose results are discarded.
    x = jnp.where(live | held, x, _placeholder_state(system))
    v_F = jnp.where(held, carry.v_end, stage.v0 + at * stage.dt * stage.a)
    a_F = jnp.where(held, carry.a_end, stage.a)
    friction = frozen_friction(system, x, v_F, a_F)
    carry, sample_mode = jax.lax.cond(
        first,
        lambda c: _step_start(system, push, c, stage, y0, x, friction),
        lambda c: (c, c.mode),
        carry,
    )
    # The slope of the step's mode; at the first stage also the sample's force (an
    # ended push's at its end).
    mode = jnp.where(
        first & going, sample_mode, jnp.where(carry.stepping | held, carry.mode, Mode.FRICTIONLESS)
    )
    slope, force = mode_vector_field(system, mode, x, v_F, a_F, friction=friction)
    weight = jnp.asarray(_STAGE_WEIGHT)[stage.index]
    total = jnp.where(first, slope, carry.total + weight * slope)
    # The step's end, at its last stage.
    y_next = carry.y + stage.dt / 6.0 * total
    finishes = (stage.index == len(_STAGE_AT) - 1) & carry.stepping
    failed = finishes & ~jnp.all(jnp.isfinite(y_next))
    new = carry._replace(
        y=jnp.where(finishes & ~failed, y_next, carry.y),
        stepping=carry.stepping & ~failed,
        slope=slope,
        total=total,
        done=carry.done | failed,
        outcome=jnp.where(failed, Outcome.SOLVER_FAILED, carry.outcome).astype(jnp.int32),
        t_end=jnp.where(failed, stage.t, carry.t_end),
        v_end=jnp.where(failed, stage.v0, carry.v_end),
        a_end=jnp.where(failed, stage.a, carry.a_end),
    )
    return new, (carry.y, mode, jnp.stack([force.normal, force.tangential]))
