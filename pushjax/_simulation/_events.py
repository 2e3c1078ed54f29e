r"""The events that end or switch a contact mode, and the root finder that locates them.

Each condition is a scalar that is negative while the mode's model holds
(`violations`, indexed by `Condition`); a segment's solve folds them into their
largest, and diffrax stops the step in which it crosses zero upwards, locating the
crossing by `EventBisection` on the step's interpolant.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from typing import Any, ClassVar

import diffrax
import equinox as eqx
import jax.numpy as jnp
import optimistix as optx

from .._model._dynamics import (
    Mode,
    contact_frame,
    mode_vector_field,
    sliding_denominator,
    slip_velocity,
)
from .._model._system import PushSystem
from .._types import Array

__all__ = [
    "Condition",
    "EventBisection",
    "PAINLEVE_MARGIN",
    "painleve_margin",
    "segment_event",
    "violations",
]

#: Object speed (cm/s, centroid speed + circumradius · |ω|) below which the push is
#: reported as `AT_REST`: the object has stopped sliding on the table.
REST_SPEED = 1e-6

#: The event root finder's tolerances: it stops once the bracket on the event time is
#: shorter than `ROOT_ATOL + ROOT_RTOL |t|` (s). 1e-13 s locates the event to well below
#: anything observable; the relative part keeps the bracket some 50 float64 ulps wide at
#: `t ~ 1 s` (ulp 2.2e-16 s), so bisection ends before its midpoint stops moving.
ROOT_RTOL = 1e-14
ROOT_ATOL = 1e-13


#: The Painlevé event fires where the sliding denominator D falls to `PAINLEVE_MARGIN ρ²`,
#: just before its zero. At the zero, the sliding $\dot\omega$ and $f_n$ (both N / D)
#: pass through a pole (or 0/0) and change sign: the solver steps across with a
#: spurious jump of ω while the separation condition turns positive at the same
#: instant, so the push used to end as `SEPARATED` (or `SOLVER_FAILED`, where the solver
#: stalls at the pole). A millionth of ρ² before the zero, the forces are finite and of
#: the right sign, so the event is located and told apart cleanly. The model has no
#: continuation past the zero (physically, an impulsive "tangential impact": Génot and
#: Brogliato 1999).
PAINLEVE_MARGIN = 1e-6


class Condition(enum.IntEnum):
    """Index of each event condition in `violations` (each < 0 while the model holds)."""

    EDGE_LO = 0  # u_lo - u: the contact reaching the lower end of the edge
    EDGE_HI = 1  # u - u_hi: ... the upper end
    SEPARATION = 2  # -f_n: the contact force turning tensile
    CONE = 3  # |f_t| - μ_c f_n, rolling: the rolling force leaving the friction cone
    SLIP = 4  # -σ · slip, sliding: the slip velocity reaching zero
    REST = 5  # REST_SPEED - speed: the object coming to rest on the table
    PAINLEVE = 6  # margin - (ρ² + u (u + σ μ_c d)), sliding: the mode becoming ill-posed


def violations(system: PushSystem, mode, y, v_F, a_F, *, friction=None) -> Array:
    r"""The event conditions `(len(Condition),)` of `mode` at the state `y`, indexed by `Condition`.

    `v_F`, `a_F` are the world-frame finger velocity (cm/s) and acceleration (cm/s²).
    Inactive conditions (the cone outside rolling, the slip and the Painlevé
    denominator outside sliding) are -1. `friction`: as for `pushjax.mode_vector_field`
    (e.g. support friction already evaluated at `y`).

    - Edge ends: $u_{lo} - u$ and $u - u_{hi}$ (cm).
    - Separation: $-f_n$ (cm/s², per unit mass).
    - Cone (rolling with finite $\mu_c$): $|f_t| - \mu_c f_n$.
    - Slip (sliding with sign $\sigma$): $-\sigma(v_T - d\omega - v_{FT})$ (cm/s).
    - Rest: `REST_SPEED` minus the speed bound $\sqrt{v_T^2 + v_n^2} + R|\omega|$, with
      $v_n = v_F\cdot n - u\omega$ and $R$ the circumradius (cm/s).
    - Painlevé (sliding): $\epsilon\rho^2 - D$ (cm²), with $D = \rho^2 + u(u + \sigma\mu_c d)$
      the denominator of the sliding $\dot\omega$ (MODEL.md, "Sliding") and
      $\epsilon$ = `PAINLEVE_MARGIN`. Where $D$ reaches zero, $\dot\omega$ and $f_n$
      diverge: the sliding mode has no solution past it (Painlevé's paradox).
    """
    _, force = mode_vector_field(system, mode, y, v_F, a_F, friction=friction)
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
    _, n, _ = contact_frame(system, y[0])
    v_n = jnp.dot(v_F, n) - y[1] * y[2]
    speed2 = y[3] ** 2 + v_n**2
    # sqrt has an infinite derivative at 0; the event sits well above it.
    speed = jnp.sqrt(jnp.where(speed2 > 0, speed2, 1.0)) * (speed2 > 0)
    rest = REST_SPEED - (speed + system.polygon.circumradius * jnp.abs(y[2]))
    painleve = jnp.where(
        sliding, painleve_margin(system) - sliding_denominator(system, mode, y[1]), -1.0
    )
    conditions = {
        Condition.EDGE_LO: system.u_lo - y[1],
        Condition.EDGE_HI: y[1] - system.u_hi,
        Condition.SEPARATION: -force.normal,
        Condition.CONE: cone,
        Condition.SLIP: slip,
        Condition.REST: rest,
        Condition.PAINLEVE: painleve,
    }
    return jnp.stack([conditions[c] for c in Condition])


def painleve_margin(system: PushSystem) -> Array:
    """`PAINLEVE_MARGIN ρ²` (cm²): the sliding denominator at which sliding is inconsistent."""
    return PAINLEVE_MARGIN * system.rho**2


def segment_event(system: PushSystem) -> diffrax.Event:
    """The `diffrax.Event` of a simulator segment: the largest of the `violations`.

    The segment's `args` are `(mode, t_seg, v_seg, a_seg)`: the mode, the segment's
    start time, and the finger velocity then and the acceleration held over it, so
    that $v_F(t) = v_{seg} + a_{seg}(t - t_{seg})$.
    """

    def largest_violation(t, y, args, **kwargs):
        mode, t_seg, v_seg, a_seg = args
        return jnp.max(violations(system, mode, y, v_seg + a_seg * (t - t_seg), a_seg))

    # Bisection on the bracketing step is slower than Newton but cannot fail: the folded
    # violation is only piecewise smooth, where Newton may stall at round-off.
    root_finder = EventBisection(rtol=ROOT_RTOL, atol=ROOT_ATOL)
    return diffrax.Event(largest_violation, root_finder=root_finder, direction=True)


class BisectionState(eqx.Module):
    """`EventBisection`'s state: the bracket `[lower, upper]` on the root.

    `flip` is True where the function decreases over the initial bracket, so that
    `lower` is always the end at which the function, times `(-1)^flip`, is negative.
    """

    lower: Array
    upper: Array
    flip: Array


class EventBisection(optx.AbstractRootFinder):
    """Bisection on diffrax's event bracket that never raises and stops on the bracket.

    diffrax root-finds on every lane of a vmapped batch once any lane has an event;
    lanes without one give a decreasing function whose root is the step end.
    `optx.Bisection(flip="detect")` raises for a bracket without a sign change, and
    its stopping test also asks `|f| < atol`, which round-off can forbid for forces of
    a few hundred cm/s². Here the direction is detected per lane (from the function's
    values at the bracket's ends), a bracket without a sign change simply shrinks onto
    one of its ends, and the iteration stops once the bracket is shorter than
    `atol + rtol |t|`.

    Options (passed by diffrax): `lower`, `upper`, the bracket's ends.
    """

    rtol: float
    atol: float
    # All norms are the same for scalars.
    norm: ClassVar[Callable[[Any], Array]] = jnp.abs

    def init(self, fn, y, args, options, f_struct, aux_struct, tags) -> BisectionState:
        del y, aux_struct, tags
        lower = jnp.asarray(options["lower"], f_struct.dtype)
        upper = jnp.asarray(options["upper"], f_struct.dtype)
        lower_value, _ = fn(lower, args)
        upper_value, _ = fn(upper, args)
        return BisectionState(lower=lower, upper=upper, flip=lower_value > upper_value)

    def step(self, fn, y, args, options, state: BisectionState, tags):
        """Keep the half of the bracket whose ends have opposite (oriented) signs."""
        del options, tags
        value, aux = fn(y, args)
        negative = state.flip ^ (value < 0)
        lower = jnp.where(negative, y, state.lower)
        upper = jnp.where(negative, state.upper, y)
        midpoint = lower + 0.5 * (upper - lower)
        return midpoint, BisectionState(lower=lower, upper=upper, flip=state.flip), aux

    def terminate(self, fn, y, args, options, state: BisectionState, tags):
        del fn, args, options, tags
        short = jnp.abs(state.lower - state.upper) < self.atol + self.rtol * jnp.abs(y)
        return short, optx.RESULTS.successful

    def postprocess(self, fn, y, aux, args, options, state, tags, result):
        del fn, args, options, state, tags, result
        return y, aux, {}
