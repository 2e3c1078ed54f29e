"""Simulation of one push with diffrax, with contact-mode switching and events.

`simulate` integrates MODEL.md's reduced 4-state `(s, u, omega, v_T)` segment by
segment. A segment ends at the next jump of the finger acceleration (so steps land
exactly on every jump), at the end of the push, or at the first event:

- the contact reaching an end of the edge (`u = u_lo` or `u = u_hi`): stop, `LEFT_EDGE`;
- separation (`f_n` crossing 0 downwards): stop, `SEPARATED`;
- stick → slip (`|f_t|` reaching `μ_c f_n` while rolling): continue sliding with
  `σ = -sign f_t`;
- slip → stick (the slip velocity reaching 0 while sliding): re-select the mode at
  zero slip (rolling if its force is inside the cone, else sliding the other way).

All event conditions are folded into one scalar "violation" (the largest of the
active ones, each negative while the model holds), located to ~1e-13 s by bisection on
the solver's interpolant within the step. At each segment start the current mode is checked
again against the new acceleration: rolling whose force leaves the cone slides, and
`f_n < 0` is a separation at that instant.

Value-dependent failures are never exceptions: they become the trial's `outcome`
(`Outcome`), and every returned number is finite.
"""

from __future__ import annotations

import enum

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx
from optimistix._solver.bisection import _BisectionState

from .._model._dynamics import (
    Mode,
    contact_frame,
    mode_vector_field,
    select_mode,
    sliding_denominator,
    slip_velocity,
    world_pose,
)
from .._model._push import Push, finger_motion, jump_times
from .._model._system import PushSystem
from .._types import Array, ContactState

__all__ = ["Outcome", "Trajectory", "simulate", "TRAJECTORY_COLUMNS"]

TRAJECTORY_COLUMNS = ("t", "s", "u", "omega", "v_T", "x", "y", "theta", "f_n", "f_t", "mode")


class Outcome(enum.IntEnum):
    """How a simulated push ended (a per-trial status, never an exception)."""

    COMPLETED = 0
    LEFT_EDGE = 1  # the contact reached an end of the edge at `end_time`
    SEPARATED = 2  # f_n < 0: the finger lost contact at `end_time`
    SOLVER_FAILED = 3  # max_steps reached or a non-finite state
    TOO_MANY_SWITCHES = 4  # more mode switches than `max_switches` (chattering)
    INCONSISTENT = 5  # no consistent contact mode (Painlevé sliding, or slip when rolling only)
    INVALID_INITIAL = 6  # initial state non-finite or contact not inside the edge
    AT_REST = 7  # the object came to rest on the table (static friction: outside the model)

    @property
    def label(self) -> str:
        return self.name.lower()


class Trajectory(eqx.Module):
    """A simulated push sampled at `t` (shape `(N,)` per field; `(B, N)` when vmapped).

    Columns follow `TRAJECTORY_COLUMNS`: `t, s, u, omega, v_T` (the reduced state),
    `x, y, theta` (world pose, see `pushjax.world_pose`), `f_n, f_t` (contact force on
    the object along `n` and `T`, in dyn) and `mode` (`pushjax.Mode`). `t` is the
    sample grid `linspace(0, duration, N)`, except that a push that ended early
    (an event) gets one extra valid sample exactly at `end_time`, in place of the
    first grid point after it. Later samples have `valid = False` and hold the final
    values (finite, never NaN).

    `outcome` is an `Outcome` integer, `end_time` the time the push ended (the event
    time, or the duration), `final_state` the state then, and `num_switches` the
    number of contact-mode switches.
    """

    t: Array
    s: Array
    u: Array
    omega: Array
    v_T: Array
    x: Array
    y: Array
    theta: Array
    f_n: Array
    f_t: Array
    mode: Array
    valid: Array
    outcome: Array
    end_time: Array
    final_state: Array
    num_switches: Array

    def columns(self) -> dict[str, Array]:
        return {name: getattr(self, name) for name in TRAJECTORY_COLUMNS}


class _EventBisection(optx.Bisection):
    """Bisection on diffrax's event bracket that never raises and stops on the bracket.

    diffrax root-finds on every lane of a vmapped batch once any lane has an event;
    lanes without one give a decreasing function whose root is the step end.
    `optx.Bisection(flip="detect")` raises for a bracket without a sign change, and
    its stopping test also asks `|f| < atol`, which round-off can forbid for forces of
    a few hundred cm/s². Here the direction is detected per lane and the iteration
    stops once the bracket is shorter than `atol + rtol |t|`.
    """

    def init(self, fn, y, args, options, f_struct, aux_struct, tags):
        lower = jnp.asarray(options["lower"], f_struct.dtype)
        upper = jnp.asarray(options["upper"], f_struct.dtype)
        lower_val, _ = fn(lower, args)
        upper_val, _ = fn(upper, args)
        return _BisectionState(
            lower=lower,
            upper=upper,
            flip=lower_val > upper_val,
            error=jnp.array(jnp.inf, f_struct.dtype),
        )

    def terminate(self, fn, y, args, options, state, tags):
        scale = self.atol + self.rtol * jnp.abs(y)
        return jnp.abs(state.lower - state.upper) < scale, optx.RESULTS.successful


def _segment_inputs(push: Push, t, t_stop):
    """Finger velocity at `t`, and the acceleration held over the segment `[t, t_stop]`.

    The acceleration is read at the segment's midpoint, so a segment start that lands
    a rounding error before a jump still gets the acceleration after it.
    """
    _, v_F, _ = finger_motion(push, t)
    _, _, a_F = finger_motion(push, 0.5 * (t + t_stop))
    return v_F, a_F


def _segment_end(jumps, t, duration):
    """The next acceleration jump after `t` (beyond rounding), or the push's end."""
    if jumps.shape[0] == 0:
        return jnp.asarray(duration, dtype=float)
    later = jumps > t + 1e-12 * (1.0 + jnp.abs(t))
    return jnp.minimum(jnp.min(jnp.where(later, jumps, jnp.inf)), duration)


def _violations(system: PushSystem, mode, y, v_F, a_F):
    """Event conditions, each < 0 while the model holds: edge ends, separation, cone, slip."""
    _, force = mode_vector_field(system, mode, y, v_F, a_F)
    mu_c = system.contact_mu
    rolling = mode == Mode.ROLLING
    sliding = (mode == Mode.SLIDING_POSITIVE) | (mode == Mode.SLIDING_NEGATIVE)
    sigma = jnp.where(mode == Mode.SLIDING_POSITIVE, 1.0, -1.0)
    # Rolling-only contact (mu_c = inf) never leaves the cone; keep the value finite.
    cone = jnp.where(
        rolling & jnp.isfinite(mu_c),
        jnp.abs(force.tangential) - jnp.where(jnp.isfinite(mu_c), mu_c, 0.0) * force.normal,
        -1.0,
    )
    slip = jnp.where(sliding, -sigma * slip_velocity(system, y, v_F), -1.0)
    # The object coming to rest on the table: kinetic support friction (the model)
    # ends and static friction (outside it) begins. Speed of the fastest point, roughly.
    _, n, tangent = contact_frame(system, y[0])
    v_n = jnp.dot(v_F, n) - y[1] * y[2]
    speed2 = y[3] ** 2 + v_n**2
    # sqrt has an infinite derivative at 0; the event sits well above it.
    speed = jnp.sqrt(jnp.where(speed2 > 0, speed2, 1.0)) * (speed2 > 0)
    rest = REST_SPEED - (speed + system.polygon.circumradius * jnp.abs(y[2]))
    return jnp.stack([system.u_lo - y[1], y[1] - system.u_hi, -force.normal, cone, slip, rest])


_EDGE_LO, _EDGE_HI, _SEPARATION, _CONE, _SLIP, _REST = range(6)

#: Object speed (cm/s, centroid speed + circumradius · |ω|) below which the push is
#: reported as `AT_REST`: the object has stopped sliding on the table.
REST_SPEED = 1e-6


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


@eqx.filter_jit
def _simulate(
    system, push, state0, duration, *, num_samples, rtol, atol, max_steps, max_switches,
    solver, adjoint,
):
    solver = diffrax.Tsit5() if solver is None else solver
    ts = jnp.linspace(0.0, duration, num_samples)
    jumps = jump_times(push)
    max_segments = max_switches + jumps.shape[0] + 1

    def field(t, y, args):
        mode, t_seg, v_seg, a_seg = args
        return mode_vector_field(system, mode, y, v_seg + a_seg * (t - t_seg), a_seg)[0]

    def event_fn(t, y, args, **kwargs):
        mode, t_seg, v_seg, a_seg = args
        return jnp.max(_violations(system, mode, y, v_seg + a_seg * (t - t_seg), a_seg))

    term = diffrax.ODETerm(field)
    # Bisection on the bracketing step is slower than Newton but cannot fail: the folded
    # violation is only piecewise smooth, where Newton may stall at round-off.
    event = diffrax.Event(
        event_fn, root_finder=_EventBisection(rtol=1e-14, atol=1e-13), direction=True
    )
    controller = diffrax.PIDController(rtol=rtol, atol=atol)

    def start_segment(y, mode, v_F, a_F):
        """Re-check the mode against the acceleration of the segment that starts now."""
        _, force = mode_vector_field(system, mode, y, v_F, a_F)
        mu_c = system.contact_mu
        off_cone = (mode == Mode.ROLLING) & (jnp.abs(force.tangential) > mu_c * force.normal)
        slide = jnp.where(force.tangential > 0, Mode.SLIDING_NEGATIVE, Mode.SLIDING_POSITIVE)
        mode = jnp.where(off_cone, slide, mode).astype(jnp.int32)
        _, force = mode_vector_field(system, mode, y, v_F, a_F)
        separated = force.normal < 0
        inconsistent = sliding_denominator(system, mode, y[1]) <= 0
        return mode, separated, inconsistent, off_cone

    def body(carry):
        i, t, y, mode, done, outcome, switches, out_y, out_mode, out_valid = carry
        t_stop = _segment_end(jumps, t, duration)
        v_F, a_F = _segment_inputs(push, t, t_stop)
        mode, separated, inconsistent, switched = start_segment(y, mode, v_F, a_F)
        stop_now = separated | inconsistent
        outcome = jnp.where(
            stop_now, jnp.where(separated, Outcome.SEPARATED, Outcome.INCONSISTENT), outcome
        )
        active = ~done & ~stop_now
        # Finished lanes of a vmapped batch still run the (selected-away) body: give
        # them a trivial, well-posed step so they cannot slow or poison the batch.
        t_stop = jnp.where(active, t_stop, t + 1e-9)
        y_safe = jnp.where(active, y, jnp.array([0.0, 0.5 * (system.u_lo + system.u_hi), 0.0, 0.0]))
        mode_safe = jnp.where(active, mode, Mode.FRICTIONLESS)
        sol = diffrax.diffeqsolve(
            term,
            solver,
            t0=t,
            t1=t_stop,
            dt0=None,
            y0=y_safe,
            args=(mode_safe, t, v_F, a_F),
            # Samples at the requested times inside this segment (diffrax interpolates
            # them within each step), not dense output: its buffers scale with
            # max_steps, which dominates memory and time in large batches.
            saveat=diffrax.SaveAt(
                subs=(diffrax.SubSaveAt(t1=True), diffrax.SubSaveAt(ts=jnp.clip(ts, t, t_stop)))
            ),
            stepsize_controller=controller,
            event=event,
            max_steps=max_steps,
            throw=False,
            **({} if adjoint is None else {"adjoint": adjoint}),
        )
        (ts_last, _), (ys_last, ys_samples) = sol.ts, sol.ys
        hit = sol.result == diffrax.RESULTS.event_occurred
        t_end = jnp.where(hit, ts_last[-1], t_stop)
        y_end = ys_last[-1]
        failed = ~((sol.result == diffrax.RESULTS.successful) | hit) | ~jnp.all(jnp.isfinite(y_end))
        # On failure (max_steps, a stalled step) diffrax returns the time it reached;
        # keep the samples up to there and end the push at that time.
        t_reached = ts_last[-1]
        reached_ok = failed & jnp.isfinite(t_reached) & jnp.all(jnp.isfinite(y_end))
        t_end = jnp.where(failed, jnp.where(reached_ok, t_reached, t), t_end)
        y_end = jnp.where(failed & ~reached_ok, y, y_end)
        # Samples inside this segment; those past an event or a failure are inf.
        in_seg = active & (ts >= t) & (ts <= t_end) & (~failed | reached_ok)
        y_samples = jnp.where(jnp.isfinite(ys_samples), ys_samples, y_end)
        out_y = jnp.where(in_seg[:, None], y_samples, out_y)
        out_mode = jnp.where(in_seg, mode, out_mode)
        out_valid = out_valid | in_seg
        # What ended the segment.
        v_end = v_F + a_F * (t_end - t)
        which = jnp.argmax(_violations(system, mode, y_end, v_end, a_F))
        left = hit & ((which == _EDGE_LO) | (which == _EDGE_HI))
        sep = hit & (which == _SEPARATION)
        rest = hit & (which == _REST)
        cone = hit & (which == _CONE)
        slip0 = hit & (which == _SLIP)
        # Stick -> slip: friction at the cone limit, sliding opposite to f_t.
        _, f_end = mode_vector_field(system, mode, y_end, v_end, a_F)
        mode_cone = jnp.where(f_end.tangential > 0, Mode.SLIDING_NEGATIVE, Mode.SLIDING_POSITIVE)
        # Slip -> stick: snap the slip to exactly zero, then hypothesise rolling.
        tangent = contact_frame(system, y_end[0])[2]
        y_stuck = y_end.at[3].set(jnp.dot(v_end, tangent) + system.d * y_end[2])
        mode_slip = select_mode(system, y_stuck, v_end, a_F)
        new_mode = jnp.where(cone, mode_cone, jnp.where(slip0, mode_slip, mode)).astype(jnp.int32)
        new_y = jnp.where(slip0, y_stuck, y_end)
        completed = ~hit & ~failed & (t_end >= duration)
        seg_outcome = jnp.where(
            failed,
            Outcome.SOLVER_FAILED,
            jnp.where(
                left,
                Outcome.LEFT_EDGE,
                jnp.where(
                    sep,
                    Outcome.SEPARATED,
                    jnp.where(rest, Outcome.AT_REST, Outcome.COMPLETED),
                ),
            ),
        )
        finished = failed | left | sep | rest | completed
        outcome = jnp.where(active, jnp.where(finished, seg_outcome, outcome), outcome)
        t = jnp.where(active, t_end, t)
        y = jnp.where(active, jnp.where(failed, y_end, new_y), y)
        switches = switches + jnp.where(
            active, (cone | slip0).astype(int) + switched.astype(int), 0
        )
        mode = jnp.where(active, new_mode, mode)
        done = done | stop_now | (active & finished)
        return i + 1, t, y, mode, done, outcome, switches, out_y, out_mode, out_valid

    def cond(carry):
        i, done = carry[0], carry[4]
        return ~done & (i < max_segments)

    v_F0, a_F0 = _segment_inputs(push, 0.0, _segment_end(jumps, 0.0, duration))
    valid0 = jnp.all(jnp.isfinite(state0)) & (state0[1] > system.u_lo) & (state0[1] < system.u_hi)
    state_safe = jnp.where(
        valid0, state0, jnp.array([0.0, 0.5 * (system.u_lo + system.u_hi), 0.0, 0.0])
    )
    mode0 = select_mode(system, state_safe, v_F0, a_F0)
    slipping_rolling_only = jnp.isinf(system.contact_mu) & (
        jnp.abs(slip_velocity(system, state_safe, v_F0)) > 1e-9 * (1.0 + jnp.linalg.norm(v_F0))
    )
    outcome0 = jnp.where(
        ~valid0,
        Outcome.INVALID_INITIAL,
        jnp.where(slipping_rolling_only, Outcome.INCONSISTENT, Outcome.COMPLETED),
    )
    done0 = outcome0 != Outcome.COMPLETED
    carry = (
        0,
        jnp.asarray(0.0),
        state_safe,
        mode0,
        done0,
        outcome0.astype(jnp.int32),
        0,
        jnp.broadcast_to(state_safe, (num_samples, 4)),
        jnp.full((num_samples,), mode0, dtype=jnp.int32),
        jnp.zeros((num_samples,), dtype=bool),
    )
    if isinstance(adjoint, diffrax.ForwardMode):
        final = jax.lax.while_loop(cond, body, carry)
    else:
        # Reverse mode needs a loop with a static bound (jax.lax.while_loop has none).
        final = eqx.internal.while_loop(
            cond, body, carry, max_steps=max_segments, kind="checkpointed"
        )
    _, t_end, y_end, mode_end, done, outcome, switches, out_y, out_mode, out_valid = final
    outcome = jnp.where(done, outcome, Outcome.TOO_MANY_SWITCHES)
    # A push that ended early gets one more sample, exactly at its end time, so the
    # trajectory shows where it stopped; samples past it hold the final state.
    first_invalid = jnp.sum(out_valid)
    add_end = (outcome != Outcome.COMPLETED) & (outcome != Outcome.INVALID_INITIAL)
    end_row = add_end & (jnp.arange(num_samples) == first_invalid)
    ts = jnp.where(end_row, t_end, ts)
    out_valid = out_valid | end_row
    out_y = jnp.where(out_valid[:, None] & ~end_row[:, None], out_y, y_end)
    out_mode = jnp.where(out_valid & ~end_row, out_mode, mode_end)
    # Derived columns: world pose and contact force at each sample.
    p_F, v_F, a_F = jax.vmap(finger_motion, in_axes=(None, 0))(push, jnp.minimum(ts, t_end))
    pose = jax.vmap(world_pose, in_axes=(None, 0, 0))(system, out_y, p_F)
    _, force = jax.vmap(mode_vector_field, in_axes=(None, 0, 0, 0, 0))(
        system, out_mode, out_y, v_F, a_F
    )
    return Trajectory(
        t=ts,
        s=out_y[:, 0],
        u=out_y[:, 1],
        omega=out_y[:, 2],
        v_T=out_y[:, 3],
        x=pose[:, 0],
        y=pose[:, 1],
        theta=pose[:, 2],
        f_n=system.mass * force.normal,
        f_t=system.mass * force.tangential,
        mode=out_mode,
        valid=out_valid,
        outcome=outcome.astype(jnp.int32),
        end_time=t_end,
        final_state=y_end,
        num_switches=jnp.asarray(switches),
    )
