"""Simulation of one push with diffrax, with contact-mode switching and events.

`simulate` integrates MODEL.md's reduced 4-state `(s, u, omega, v_T)` segment by
segment. A segment ends at the next jump of the finger acceleration (so steps land
exactly on every jump), at the end of the push, or at the first event
(`_events.Condition`):

- the contact reaching an end of the edge (`u = u_lo` or `u = u_hi`): stop, `LEFT_EDGE`;
- separation (`f_n` crossing 0 downwards): stop, `SEPARATED`;
- stick → slip (`|f_t|` reaching `μ_c f_n` while rolling): continue sliding with
  `σ = -sign f_t`;
- slip → stick (the slip velocity reaching 0 while sliding): re-select the mode at
  zero slip (rolling if its force is inside the cone, else sliding the other way);
- the object coming to rest on the table: stop, `AT_REST`;
- the sliding denominator `ρ² + u (u + σ μ_c d)` falling to (just above) 0, where the
  sliding mode becomes ill-posed (Painlevé): stop, `INCONSISTENT`.

All event conditions are folded into one scalar "violation" (the largest of the
active ones, each negative while the model holds), located to ~1e-13 s by bisection on
the solver's interpolant within the step. At each segment start the current mode is checked
again against the new acceleration: rolling whose force leaves the cone slides, and
`f_n < 0` is a separation at that instant.

Each segment is one `solve_fixed_mode` call (`_solve.py`); the loop over segments is
`_simulate`, built from the named steps below.

Value-dependent failures are never exceptions: they become the trial's `outcome`
(`Outcome`), and every returned number is finite.
"""

from __future__ import annotations

from typing import NamedTuple

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp

from .._model._dynamics import (
    SLIP_TOLERANCE,
    Mode,
    contact_frame,
    frozen_friction,
    mode_vector_field,
    select_mode,
    sliding_denominator,
    slip_velocity,
)
from .._model._push import Push, finger_motion, jump_times
from .._model._system import PushSystem
from .._types import Array, ContactState
from ._events import Condition, painleve_margin, segment_event, violations
from ._solve import solve_fixed_mode
from ._trajectory import Outcome, Trajectory, trajectory

__all__ = ["simulate"]

#: Relative margin (of `1 + |t|`) within which an acceleration jump just after `t`
#: counts as already reached. An event located a rounding error before a jump would
#: otherwise leave a segment of ~1e-12 s or less, within ten times the event root
#: finder's resolution (`ROOT_ATOL`): a solve spent on nothing. Skipping it applies the
#: next segment's acceleration (read at the segment's midpoint, `_segment_inputs`) at
#: most ~1e-12 s early, far below the solver's tolerances.
JUMP_MARGIN = 1e-12

#: Span (s) of the placeholder solve that a finished lane of a vmapped batch still
#: runs (a `while_loop` body runs for every lane while any lane goes on). Positive (an
#: ordinary solve rather than diffrax's special case `t1 = t0`) and far shorter than any
#: real step, so that the placeholder (a frictionless contact at rest, mid-edge) takes
#: one step.
IDLE_SPAN = 1e-9


def simulate(
    system: PushSystem,
    push: Push,
    state0: ContactState,
    duration,
    *,
    num_samples: int = 301,
    rtol: float = 1e-10,
    atol: float = 1e-10,
    max_steps: int = 4096,
    max_switches: int = 16,
    solver: diffrax.AbstractSolver | None = None,
    adjoint: diffrax.AbstractAdjoint | None = None,
) -> Trajectory:
    """Simulate one push for `duration` seconds from `state0 = (s, u, omega, v_T)`.

    The initial mode is `pushjax.select_mode` at `state0`. Samples are
    `linspace(0, duration, num_samples)`, interpolated within steps by diffrax (Tsit5
    by default, adaptive PID steps with `rtol`, `atol`). Pure and single-sample: `jax.vmap` it
    over systems, pushes, initial states or durations; one jit serves the batch. A
    trial's failure is its own `outcome` and cannot turn its neighbours into NaN.
    Returns a `Trajectory`.

    **Arguments** (besides the system, push, initial state and duration in s):

    - `num_samples`: the number of samples (static: a new value recompiles).
    - `rtol`, `atol`: the step-size controller's tolerances on the state.
    - `max_steps`: diffrax's bound on the steps of each segment's solve; a segment
      that needs more ends the push as `SOLVER_FAILED`.
    - `max_switches`: the most contact-mode switches allowed; a push that needs more
      ends as `TOO_MANY_SWITCHES` (a chattering contact).
    - `solver`: a diffrax solver in place of `diffrax.Tsit5()`.

    Differentiation: the default (`adjoint=None`, diffrax's
    `RecursiveCheckpointAdjoint` inside a checkpointed segment loop) supports
    `jax.grad`; pass `adjoint=diffrax.ForwardMode()` for `jax.jvp`/`jax.jacfwd`, which
    is cheaper for a few parameters. Gradients flow through event times (diffrax
    differentiates the root find implicitly).
    """
    # Arrays, so that new values of a Python float duration do not recompile
    # (eqx.filter_jit treats Python scalars as static).
    return _simulate(
        system,
        push,
        jnp.asarray(state0, dtype=float),
        jnp.asarray(duration, dtype=float),
        num_samples=num_samples,
        rtol=rtol,
        atol=atol,
        max_steps=max_steps,
        max_switches=max_switches,
        solver=solver,
        adjoint=adjoint,
    )


class _Carry(NamedTuple):
    """The segment loop's state: where the push is, and the samples recorded so far."""

    segment: Array  # segments run so far
    t: Array  # start of the next segment (s)
    y: Array  # state (4,) then
    mode: Array  # `Mode` then
    done: Array  # the push has ended (its outcome is final)
    outcome: Array  # `Outcome`
    switches: Array  # contact-mode switches so far
    samples: Array  # states (N, 4) at the sample times recorded so far
    sample_modes: Array  # modes (N,) there
    sample_valid: Array  # (N,) which samples are recorded


class _SegmentEnd(NamedTuple):
    """How far one segment's solve got."""

    t_end: Array  # the segment's end (s): t_stop, the event time, or where it failed
    y_end: Array  # the state (4,) then
    hit: Array  # an event ended the segment
    failed: Array  # the solve failed (max_steps, a stalled step, a non-finite state)
    samples: Array  # states (N, 4) at the sample times (finite; meaningful inside)
    recorded: Array  # (N,) sample times inside `[t, t_end]` that this segment reached


@eqx.filter_jit
# Counts its traces (eqx.debug.get_num_traces), so that a test can check that new
# values of the same shapes reuse the compiled program; free at run time.
@eqx.debug.assert_max_traces(max_traces=None)
def _simulate(
    system,
    push,
    state0,
    duration,
    *,
    num_samples,
    rtol,
    atol,
    max_steps,
    max_switches,
    solver,
    adjoint,
):
    """The segment loop of `simulate` (arguments as there, `state0` and `duration` arrays)."""
    ts = jnp.linspace(0.0, duration, num_samples)
    jumps = jump_times(push)
    max_segments = max_switches + jumps.shape[0] + 1
    term = diffrax.ODETerm(_segment_field(system))
    event = segment_event(system)

    def body(carry: _Carry) -> _Carry:
        t, y, mode = carry.t, carry.y, carry.mode
        t_stop = _segment_end(jumps, t, duration)
        v_F, a_F = _segment_inputs(push, t, t_stop)
        mode, separated, inconsistent, switched = _start_segment(system, y, mode, v_F, a_F)
        stop_now = separated | inconsistent
        outcome = jnp.where(
            stop_now,
            jnp.where(separated, Outcome.SEPARATED, Outcome.INCONSISTENT),
            carry.outcome,
        )
        active = ~carry.done & ~stop_now
        end = _solve_segment(
            system,
            term,
            event,
            ts,
            t,
            t_stop,
            y,
            mode,
            v_F,
            a_F,
            active,
            rtol=rtol,
            atol=atol,
            max_steps=max_steps,
            solver=solver,
            adjoint=adjoint,
        )
        samples = jnp.where(end.recorded[:, None], end.samples, carry.samples)
        sample_modes = jnp.where(end.recorded, mode, carry.sample_modes)
        sample_valid = carry.sample_valid | end.recorded
        new_mode, new_y, event_switch, finished, segment_outcome = _after_segment(
            system, end, mode, t, v_F, a_F, duration
        )
        outcome = jnp.where(active, jnp.where(finished, segment_outcome, outcome), outcome)
        return _Carry(
            segment=carry.segment + 1,
            t=jnp.where(active, end.t_end, t),
            y=jnp.where(active, new_y, y),
            mode=jnp.where(active, new_mode, mode),
            done=carry.done | stop_now | (active & finished),
            outcome=outcome,
            switches=carry.switches
            + jnp.where(active, event_switch.astype(int) + switched.astype(int), 0),
            samples=samples,
            sample_modes=sample_modes,
            sample_valid=sample_valid,
        )

    def cond(carry: _Carry):
        return ~carry.done & (carry.segment < max_segments)

    carry = _initial_carry(system, push, state0, jumps, duration, num_samples)
    if isinstance(adjoint, diffrax.ForwardMode):
        final = jax.lax.while_loop(cond, body, carry)
    else:
        # Reverse mode needs a loop with a static bound (jax.lax.while_loop has none).
        final = eqx.internal.while_loop(
            cond, body, carry, max_steps=max_segments, kind="checkpointed"
        )
    return _finish(system, push, ts, final)


def _segment_field(system: PushSystem):
    r"""The vector field `(t, y, args) -> dy/dt` of a segment.

    `args = (mode, t_seg, v_seg, a_seg)`. Over a segment the finger acceleration is
    constant, $a_{seg}$, so its velocity is $v_F(t) = v_{seg} + a_{seg}(t - t_{seg})$;
    the field is `mode_vector_field` of `mode`.
    """

    def field(t, y, args):
        mode, t_seg, v_seg, a_seg = args
        return mode_vector_field(system, mode, y, v_seg + a_seg * (t - t_seg), a_seg)[0]

    return field


def _placeholder_state(system: PushSystem) -> Array:
    """A well-posed state for lanes with nothing (left) to simulate: at rest, mid-edge."""
    return jnp.array([0.0, 0.5 * (system.u_lo + system.u_hi), 0.0, 0.0])


def _initial_carry(system: PushSystem, push: Push, state0, jumps, duration, num_samples) -> _Carry:
    """The loop's start: the initial mode (`select_mode`) and an outcome for bad starts.

    A non-finite `state0`, or a contact outside `(u_lo, u_hi)`, is `INVALID_INITIAL`;
    a slipping start with rolling-only contact (`μ_c = ∞`, which allows no slip) is
    `INCONSISTENT`. Either ends the push at t = 0, from a placeholder state.
    """
    v_F0, a_F0 = _segment_inputs(push, 0.0, _segment_end(jumps, 0.0, duration))
    valid0 = jnp.all(jnp.isfinite(state0)) & (state0[1] > system.u_lo) & (state0[1] < system.u_hi)
    state_safe = jnp.where(valid0, state0, _placeholder_state(system))
    mode0 = select_mode(system, state_safe, v_F0, a_F0)
    slipping_rolling_only = jnp.isinf(system.contact_mu) & (
        jnp.abs(slip_velocity(system, state_safe, v_F0))
        > SLIP_TOLERANCE * (1.0 + jnp.linalg.norm(v_F0))
    )
    outcome0 = jnp.where(
        ~valid0,
        Outcome.INVALID_INITIAL,
        jnp.where(slipping_rolling_only, Outcome.INCONSISTENT, Outcome.COMPLETED),
    )
    return _Carry(
        segment=0,
        t=jnp.asarray(0.0),
        y=state_safe,
        mode=mode0,
        done=outcome0 != Outcome.COMPLETED,
        outcome=outcome0.astype(jnp.int32),
        switches=0,
        samples=jnp.broadcast_to(state_safe, (num_samples, 4)),
        sample_modes=jnp.full((num_samples,), mode0, dtype=jnp.int32),
        sample_valid=jnp.zeros((num_samples,), dtype=bool),
    )


def _segment_end(jumps, t, duration):
    """The next acceleration jump after `t` (beyond `JUMP_MARGIN`), or the push's end."""
    if jumps.shape[0] == 0:
        return jnp.asarray(duration, dtype=float)
    later = jumps > t + JUMP_MARGIN * (1.0 + jnp.abs(t))
    return jnp.minimum(jnp.min(jnp.where(later, jumps, jnp.inf)), duration)


def _segment_inputs(push: Push, t, t_stop):
    """Finger velocity at `t`, and the acceleration held over the segment `[t, t_stop]`.

    The acceleration is read at the segment's midpoint, so a segment start that lands
    a rounding error before a jump still gets the acceleration after it.
    """
    _, v_F, _ = finger_motion(push, t)
    _, _, a_F = finger_motion(push, 0.5 * (t + t_stop))
    return v_F, a_F


def _start_segment(system: PushSystem, y, mode, v_F, a_F):
    r"""Re-check `mode` against the acceleration of the segment that starts now.

    Rolling whose force is off the cone ($|f_t| > \mu_c f_n$, finite $\mu_c$) slides
    with $\sigma = -\operatorname{sign} f_t$. Then the mode's $f_n < 0$ is a separation
    at this instant, and a sliding denominator $\le$ `painleve_margin` (Painlevé, as the
    event `Condition.PAINLEVE`) an inconsistency.
    Returns `(mode, separated, inconsistent, switched)`.
    """
    # One support friction for both modes' forces (the same state).
    friction = frozen_friction(system, y, v_F, a_F)
    _, force = mode_vector_field(system, mode, y, v_F, a_F, friction=friction)
    mu_c = system.contact_mu
    # Rolling-only contact (mu_c = inf) never leaves the cone. Without the isfinite
    # guard, a rolling f_n < 0 gives inf * f_n = -inf < |f_t|: the contact would "slide"
    # with the zero friction the sliding field uses for an infinite mu_c, instead of
    # separating.
    off_cone = (
        (mode == Mode.ROLLING)
        & jnp.isfinite(mu_c)
        & (jnp.abs(force.tangential) > mu_c * force.normal)
    )
    slide = jnp.where(force.tangential > 0, Mode.SLIDING_NEGATIVE, Mode.SLIDING_POSITIVE)
    mode = jnp.where(off_cone, slide, mode).astype(jnp.int32)
    _, force = mode_vector_field(system, mode, y, v_F, a_F, friction=friction)
    separated = force.normal < 0
    inconsistent = sliding_denominator(system, mode, y[1]) <= painleve_margin(system)
    return mode, separated, inconsistent, off_cone


def _solve_segment(
    system,
    term,
    event,
    ts,
    t,
    t_stop,
    y,
    mode,
    v_F,
    a_F,
    active,
    *,
    rtol,
    atol,
    max_steps,
    solver,
    adjoint,
) -> _SegmentEnd:
    """Solve one segment `[t, t_stop]` in `mode` (`solve_fixed_mode`), up to its first event.

    An inactive lane (its push has ended) solves the placeholder over `IDLE_SPAN`
    instead, and records nothing. On a failure (max_steps, a stalled step) diffrax
    returns the time it reached: the samples up to there are kept, and the push ends
    at that time (at `t` if even that is not finite).
    """
    # Finished lanes of a vmapped batch still run the (selected-away) body: give
    # them a trivial, well-posed step so they cannot slow or poison the batch.
    t_stop = jnp.where(active, t_stop, t + IDLE_SPAN)
    y_safe = jnp.where(active, y, _placeholder_state(system))
    mode_safe = jnp.where(active, mode, Mode.FRICTIONLESS)
    sol = solve_fixed_mode(
        term,
        y_safe,
        t,
        t_stop,
        args=(mode_safe, t, v_F, a_F),
        rtol=rtol,
        atol=atol,
        max_steps=max_steps,
        # Samples at the requested times inside this segment (diffrax interpolates
        # them within each step), not dense output: its buffers scale with
        # max_steps, which dominates memory and time in large batches. No jumps: the
        # segment ends at the next one.
        ts=jnp.clip(ts, t, t_stop),
        save_t1=True,
        event=event,
        solver=solver,
        adjoint=adjoint,
    )
    (_, ts_last), (ys_samples, ys_last) = sol.ts, sol.ys
    hit = sol.result == diffrax.RESULTS.event_occurred
    t_end = jnp.where(hit, ts_last[-1], t_stop)
    y_end = ys_last[-1]
    failed = ~((sol.result == diffrax.RESULTS.successful) | hit) | ~jnp.all(jnp.isfinite(y_end))
    t_reached = ts_last[-1]
    reached_ok = failed & jnp.isfinite(t_reached) & jnp.all(jnp.isfinite(y_end))
    t_end = jnp.where(failed, jnp.where(reached_ok, t_reached, t), t_end)
    y_end = jnp.where(failed & ~reached_ok, y, y_end)
    # Samples inside this segment; those past an event or a failure are inf.
    recorded = active & (ts >= t) & (ts <= t_end) & (~failed | reached_ok)
    samples = jnp.where(jnp.isfinite(ys_samples), ys_samples, y_end)
    return _SegmentEnd(t_end, y_end, hit, failed, samples, recorded)


def _after_segment(system: PushSystem, end: _SegmentEnd, mode, t, v_F, a_F, duration):
    """What ended the segment, and how the push goes on from its end.

    The event is the `Condition` with the largest violation at the end state (the one
    that crossed zero). Returns `(mode, y, switched, finished, outcome)`: the mode and
    state to go on with (`_switch_mode`, after an event), whether an event switched the
    mode, and `_segment_outcome`'s `(finished, outcome)`.
    """
    v_end = v_F + a_F * (end.t_end - t)
    # One support friction at the end state for the conditions and the switch.
    friction = frozen_friction(system, end.y_end, v_end, a_F)
    which = jnp.argmax(violations(system, mode, end.y_end, v_end, a_F, friction=friction))
    new_mode, new_y, switched = _switch_mode(
        system, which, mode, end.y_end, v_end, a_F, friction=friction
    )
    new_mode = jnp.where(end.hit, new_mode, mode).astype(jnp.int32)
    # A failed solve keeps the state it reached; the push ends there.
    new_y = jnp.where(end.hit & ~end.failed, new_y, end.y_end)
    finished, outcome = _segment_outcome(end, which, duration)
    return new_mode, new_y, end.hit & switched, finished, outcome


def _switch_mode(system: PushSystem, which, mode, y, v_F, a_F, *, friction=None):
    r"""The mode (and state) after an event `which` (a `Condition`) at the state `y`.

    - Stick → slip (`CONE`): friction at the cone limit, sliding opposite to $f_t$.
    - Slip → stick (`SLIP`): the slip is snapped to exactly zero
      ($v_T = v_{FT} + d\omega$), then `select_mode` hypothesises rolling (or slides
      the other way if rolling's force is off the cone).
    - Any other event leaves the mode as it is (it ends the push).

    Returns `(mode, y, switched)`, `switched` True for the two switching events.
    `friction`: the support friction at `y` if already evaluated (`frozen_friction`).
    """
    _, force = mode_vector_field(system, mode, y, v_F, a_F, friction=friction)
    mode_cone = jnp.where(force.tangential > 0, Mode.SLIDING_NEGATIVE, Mode.SLIDING_POSITIVE)
    tangent = contact_frame(system, y[0])[2]
    y_stuck = y.at[3].set(jnp.dot(v_F, tangent) + system.d * y[2])
    mode_slip = select_mode(system, y_stuck, v_F, a_F)
    cone, slip = which == Condition.CONE, which == Condition.SLIP
    new_mode = jnp.where(cone, mode_cone, jnp.where(slip, mode_slip, mode))
    return new_mode, jnp.where(slip, y_stuck, y), cone | slip


#: The outcome of each event that ends the push (the others switch the mode).
_ENDING_EVENTS = {
    Condition.EDGE_LO: Outcome.LEFT_EDGE,
    Condition.EDGE_HI: Outcome.LEFT_EDGE,
    Condition.SEPARATION: Outcome.SEPARATED,
    Condition.REST: Outcome.AT_REST,
    Condition.PAINLEVE: Outcome.INCONSISTENT,
}


def _segment_outcome(end: _SegmentEnd, which, duration):
    """Whether the push ends with this segment, and its `Outcome` if so.

    A failed solve is `SOLVER_FAILED`; an event that ends the push has its outcome in
    `_ENDING_EVENTS`; a segment that reached `duration` without either `COMPLETED`.
    Returns `(finished, outcome)`.
    """
    # Per Condition: the ending event's outcome, or -1 for a switching event.
    table = jnp.array([_ENDING_EVENTS.get(c, -1) for c in Condition], dtype=jnp.int32)
    ending = end.hit & (table[which] >= 0)
    completed = ~end.hit & ~end.failed & (end.t_end >= duration)
    outcome = jnp.where(
        end.failed,
        Outcome.SOLVER_FAILED,
        jnp.where(ending, table[which], Outcome.COMPLETED),
    )
    return end.failed | ending | completed, outcome


def _finish(
    system: PushSystem, push: Push, ts, final: _Carry, forces=None, final_force=None
) -> Trajectory:
    """The `Trajectory` from the loop's final carry.

    A push still going after its segment budget is `TOO_MANY_SWITCHES`. A push that
    ended early gets one more sample, exactly at its end time, so the trajectory shows
    where it stopped; samples past it hold the final state. `forces` `(N, 2)` and
    `final_force` `(2,)`: the contact forces per unit mass at the samples and at the
    end, where the caller has them (`trajectory`'s `forces`).
    """
    outcome = jnp.where(final.done, final.outcome, Outcome.TOO_MANY_SWITCHES)
    num_samples = ts.shape[0]
    first_unrecorded = jnp.sum(final.sample_valid)
    add_end = (outcome != Outcome.COMPLETED) & (outcome != Outcome.INVALID_INITIAL)
    end_row = add_end & (jnp.arange(num_samples) == first_unrecorded)
    ts = jnp.where(end_row, final.t, ts)
    valid = final.sample_valid | end_row
    held = ~valid | end_row
    states = jnp.where(held[:, None], final.y, final.samples)
    modes = jnp.where(held, final.mode, final.sample_modes)
    if forces is not None:
        forces = jnp.where(held[:, None], final_force, forces)
    return trajectory(
        system,
        push,
        ts,
        states,
        modes,
        valid,
        outcome,
        end_time=final.t,
        final_state=final.y,
        num_switches=final.switches,
        forces=forces,
    )
