"""Initial contact states: `(s, u, omega, v_T)` at t = 0, built and validated outside `jit`."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .._errors import InputError
from .._types import ContactState
from ._dynamics import SLIP_TOLERANCE
from ._push import Push
from ._system import PushSystem

__all__ = ["initial_state"]


def initial_state(
    system: PushSystem,
    push: Push,
    contact,
    normal_angle,
    velocity=None,
    omega=0.0,
    *,
    where: str = "initial",
) -> ContactState:
    """Build and validate `(s, u, omega, v_T)` at t = 0, outside `jit`.

    **Arguments**

    - `system`: the `pushjax.PushSystem`.
    - `push`: the `pushjax.Push` (its initial velocity is the finger's at t = 0).
    - `contact`: `u₀` (cm), strictly inside the contact edge's `(u_lo, u_hi)`.
    - `normal_angle`: direction of `n` (finger centre → contact) in the world, rad;
      `s₀ = r · normal_angle`.
    - `velocity`: object centroid velocity `(2,)` in the world (default: the
      finger's, i.e. moving with it) and `omega` (default 0). They must satisfy the
      contact constraint `v·n = v_F·n - u ω`; with rolling-only contact also no slip.
      Units cm/s and rad/s.
    - `where`: the prefix of error messages (default `"initial"`, the scenario section).

    **Returns** the `(4,)` reduced state $(s_0, u_0, \\omega_0, v_{T0})$ (cm, cm, rad/s,
    cm/s), with $v_{T0} = v\\cdot T$. Raises `pushjax.InputError` naming the offending
    key when the contact is off the edge or the velocity violates the constraint.
    """
    u0 = float(contact)
    lo, hi = float(system.u_lo), float(system.u_hi)
    if not np.isfinite(u0) or not lo < u0 < hi:
        raise InputError(
            f"{where}.contact: u = {u0} is not inside contact edge "
            f"{int(system.edge)} (u must be in ({lo:.6g}, {hi:.6g}))"
        )
    phi = float(normal_angle)
    if not np.isfinite(phi):
        raise InputError(f"{where}.normal_angle: must be finite, got {phi}")
    omega = float(omega)
    if not np.isfinite(omega):
        raise InputError(f"{where}.omega: must be finite, got {omega}")
    r = float(system.finger_radius)
    n = np.array([np.cos(phi), np.sin(phi)])
    tangent = np.array([-n[1], n[0]])
    v_F = np.asarray(push.velocity)
    if velocity is None:
        v = v_F + omega * (float(system.d) * tangent - u0 * n)
    else:
        v = np.asarray(velocity, dtype=float)
        if v.shape != (2,) or not np.isfinite(v).all():
            raise InputError(f"{where}.velocity: must be a finite pair [vx, vy], got {velocity!r}")
        gap = v @ n - (v_F @ n - u0 * omega)
        if abs(gap) > SLIP_TOLERANCE * (1.0 + np.abs(v_F).max()):
            raise InputError(
                f"{where}.velocity: violates the contact constraint v·n = v_F·n - u ω "
                f"by {gap:.3g} cm/s (the object would leave or penetrate the finger)"
            )
    v_T = float(v @ tangent)
    if np.isinf(float(system.contact_mu)):
        slip = v_T - float(system.d) * omega - v_F @ tangent
        if abs(slip) > SLIP_TOLERANCE * (1.0 + np.abs(v_F).max()):
            raise InputError(
                f"{where}.velocity: rolling-only contact (friction.contact = inf) needs zero "
                f"slip, but v_T - d ω - v_F·T = {slip:.3g} cm/s"
            )
    return jnp.array([r * phi, u0, omega, v_T])
