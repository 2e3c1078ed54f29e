r"""Reduced dynamics of the disk–polygon push, per contact mode (docs: Model, "Contact modes").

Every function here is pure and single-sample: `(system, state, finger inputs)`.

**Frame.** The finger contact sits at polar angle $\varphi = s/r$;
$n = (\cos\varphi, \sin\varphi)$ points from the finger centre into the object and
$T = Jn$. The object orientation is $\theta = \varphi - \angle n_b$, so
$\dot\theta = \omega$, and its centroid is $p_c = p_F + (r + d)\,n + u\,T$. Note that
$T = -R(\theta)\,t_b$: the contact-frame tangent is *opposite* to the edge's ccw
tangent, so $u$ grows as the finger rolls clockwise along the object.

**Velocity constraint** (paper eq. (1) projected): $v\cdot n = v_{Fn} - u\omega$ and
$\dot u = v_T - v_{FT} - (r + d)\,\omega$.

**Forces.** The contact force on the object, per unit mass, is $f_n n + f_t T$; its
torque about the centroid is $u f_n - d f_t$. Support friction $(F_T, F_n, \tau)$ is
`pushjax.support_friction` rotated into the contact frame.

**Modes** (`Mode`): frictionless ($f_t = 0$); rolling (no slip, $v_T = v_{FT} + d\omega$,
valid while $f_n \ge 0$ and $|f_t| \le \mu_c f_n$); sliding with slip sign $\sigma$
($f_t = -\sigma\mu_c f_n$). The simulator integrates the common 4-state
$x = (s, u, \omega, v_T)$ in every mode; in rolling $v_T$ is carried along with
$\dot v_T = a_{FT} - \omega v_{Fn} + d\dot\omega$, which keeps the no-slip identity.
"""

from __future__ import annotations

import enum
from typing import NamedTuple

import jax.numpy as jnp

from .._types import Array, ContactState
from ._friction import _dot2, support_friction
from ._system import PushSystem

__all__ = [
    "SLIP_TOLERANCE",
    "ContactForce",
    "Mode",
    "contact_frame",
    "contact_friction",
    "finger_in_contact_frame",
    "frictionless_vector_field",
    "mode_vector_field",
    "rolling_vector_field",
    "select_mode",
    "slip_velocity",
    "sliding_vector_field",
    "world_pose",
]


#: Relative tolerance on a contact velocity (cm/s): a slip `v_T - d ω - v_FT` (or a
#: normal velocity mismatch, in `initial_state`) below `SLIP_TOLERANCE · (1 + |v_F|)`
#: counts as zero. Round-off in building the state from a world-frame velocity leaves
#: ~1e-15 relative; 1e-9 sits well above it, and far below any slip that matters
#: (1e-9 cm/s moves the contact by 1e-9 cm in a second).
SLIP_TOLERANCE = 1e-9


class Mode(enum.IntEnum):
    r"""Contact mode between finger and object, stored as an integer in jitted code.

    - `FRICTIONLESS` (0): $f_t = 0$ ($\mu_c = 0$).
    - `ROLLING` (1): no slip, $v_T = v_{FT} + d\omega$, while $|f_t| \le \mu_c f_n$.
    - `SLIDING_POSITIVE` (2): slip velocity $v_T - d\omega - v_{FT} > 0$, $\sigma = +1$,
      $f_t = -\mu_c f_n$.
    - `SLIDING_NEGATIVE` (3): slip velocity $< 0$, $\sigma = -1$, $f_t = +\mu_c f_n$.

    `Trajectory.mode` holds these values; `pushjax.select_mode` chooses one.
    """

    FRICTIONLESS = 0
    ROLLING = 1
    SLIDING_POSITIVE = 2  # slip velocity v_T - d ω - v_FT > 0, σ = +1
    SLIDING_NEGATIVE = 3  # σ = -1


class ContactForce(NamedTuple):
    r"""Contact force of the finger on the object, per unit mass: `f_n n + f_t T`.

    - `normal`: $f_n$, along $n$ (into the object), cm/s²; $\ge 0$ while in contact.
    - `tangential`: $f_t$, along $T = Jn$, cm/s².

    Returned by the vector fields; `pushjax.Trajectory` reports the same components
    in dyn (times the object's mass).
    """

    normal: Array
    tangential: Array


class FingerInputs(NamedTuple):
    """Finger velocity and acceleration in the contact frame `(T, n)`."""

    v_FT: Array
    v_Fn: Array
    a_FT: Array
    a_Fn: Array


def contact_frame(system: PushSystem, s) -> tuple[Array, Array, Array]:
    r"""The contact frame at finger arc length `s` (docs: Model, "The contact on the finger").

    **Arguments**

    - `system`: the `pushjax.PushSystem` (its finger radius $r$ is used).
    - `s`: arc length of the contact on the finger, cm.

    **Returns** `(phi, n, T)`: the polar angle $\varphi = s/r$ (rad), the unit normal
    $n = (\cos\varphi, \sin\varphi)$ from the finger centre into the object, and the
    tangent $T = Jn = (-\sin\varphi, \cos\varphi)$, world frame, shapes `()`, `(2,)`,
    `(2,)`.
    """
    phi = s / system.finger_radius
    n = jnp.stack([jnp.cos(phi), jnp.sin(phi)])
    tangent = jnp.stack([-n[1], n[0]])
    return phi, n, tangent


def finger_in_contact_frame(system: PushSystem, s, v_F, a_F) -> FingerInputs:
    r"""The finger's velocity and acceleration in the contact frame $(T, n)$ at `s`.

    **Arguments**

    - `system`: the `pushjax.PushSystem`.
    - `s`: contact arc length on the finger, cm.
    - `v_F`, `a_F`: `(2,)` finger velocity (cm/s) and acceleration (cm/s²), world frame.

    **Returns** a `FingerInputs` named tuple `(v_FT, v_Fn, a_FT, a_Fn)`:
    $v_F\cdot T$, $v_F\cdot n$ (cm/s), $a_F\cdot T$, $a_F\cdot n$ (cm/s²). (The paper's
    normal components are $v_{FN} = -v_{Fn}$, $a_{FN} = -a_{Fn}$.)
    """
    _, n, tangent = contact_frame(system, s)
    return FingerInputs(_dot2(v_F, tangent), _dot2(v_F, n), _dot2(a_F, tangent), _dot2(a_F, n))


def contact_friction(system: PushSystem, u, omega, v_T, v_n) -> tuple[Array, Array, Array]:
    r"""Support friction `(F_T, F_n, tau)` in the contact frame, per unit mass.

    **Arguments**

    - `system`: the `pushjax.PushSystem` (polygon, contact edge, μ, g, support
      pressure β).
    - `u`: contact position on the edge, cm. Unused (friction does not depend on the
      contact position); kept for a uniform signature.
    - `omega`: angular velocity ω, rad/s.
    - `v_T`, `v_n`: the centroid velocity's components along $T$ and $n$, cm/s.

    **Returns** `(F_T, F_n, tau)`: the friction force along $T$ and $n$ (cm/s²) and its
    torque about the centroid (cm²/s²), from `pushjax.support_friction`.

    The body-frame centroid velocity is $v_b = -v_T\,t_b + v_n\,n_b$ (since
    $T = -R(\theta)t_b$, $n = R(\theta)n_b$), and $F_T = -F_b\cdot t_b$,
    $F_n = F_b\cdot n_b$ (docs: Model, "Support friction").
    """
    del u
    t_b, n_b = system.edge_tangent, system.edge_normal
    v_body = -v_T * t_b + v_n * n_b
    force, torque = support_friction(
        system.polygon, v_body, omega, system.support_mu, system.gravity, system.support_pressure
    )
    return -_dot2(force, t_b), _dot2(force, n_b), torque


def _common(system: PushSystem, state: ContactState, v_F, a_F, friction=None):
    s, u, omega, v_T = state
    fin = finger_in_contact_frame(system, s, v_F, a_F)
    v_n = fin.v_Fn - u * omega
    friction = contact_friction if friction is None else friction
    F_T, F_n, tau = friction(system, u, omega, v_T, v_n)
    return s, u, omega, v_T, fin, F_T, F_n, tau


def frozen_friction(system: PushSystem, state: ContactState, v_F, a_F):
    """Support friction evaluated once at `state` and the finger's `v_F`, `a_F`: a
    `friction` callable (see `sliding_vector_field`) that returns those values, for the
    fields and forces of several modes at one state (the friction does not depend on
    the mode). Each evaluation of `contact_friction` is most of a field's program, so
    sharing one keeps compiled programs smaller; the values are the same bits."""
    values = _common(system, state, v_F, a_F)[5:]  # (F_T, F_n, tau)

    def friction(*_):
        return values

    return friction


def sliding_vector_field(
    system: PushSystem, state: ContactState, v_F, a_F, sigma_mu, *, friction=None
) -> tuple[Array, ContactForce]:
    r"""Sliding contact with $f_t = -\sigma\mu_c f_n$; `sigma_mu` $= \sigma\mu_c$.

    $K = a_{Fn} - 2\omega(v_T - v_{FT}) + (r + d)\omega^2$,
    $\dot\omega = \dfrac{(u + \sigma\mu_c d)(K - F_n) + \tau}{\rho^2 + u(u + \sigma\mu_c d)}$,
    $f_n = K - u\dot\omega - F_n$,
    $\dot v_T = -\sigma\mu_c f_n + F_T - \omega(v_{Fn} - u\omega)$,
    $\dot u = v_T - v_{FT} - (r + d)\omega$, $\dot s = r\omega$ (docs: Model, "Sliding").

    **Arguments**

    - `system`: the `pushjax.PushSystem`.
    - `state`: `(4,)` reduced state $(s, u, \omega, v_T)$ (cm, cm, rad/s, cm/s).
    - `v_F`, `a_F`: `(2,)` finger velocity (cm/s) and acceleration (cm/s²), world frame.
    - `sigma_mu`: $\sigma\mu_c$, the slip sign times the contact friction coefficient
      (0 gives frictionless contact).
    - `friction` (every vector field here takes it): a callable with the signature of
      `pushjax.contact_friction`, `(system, u, omega, v_T, v_n) -> (F_T, F_n, tau)`,
      used in its place; default `None` is `contact_friction`. The observers pass a
      local Taylor model of it (`pushjax.friction_jet`) to differentiate cheaply.

    **Returns** `(d state / dt, ContactForce)`: the `(4,)` time derivative of `state`
    and the contact force $(f_n, f_t)$ per unit mass (cm/s²).
    """
    return _sliding(system, _common(system, state, v_F, a_F, friction), sigma_mu)


def _sliding(system: PushSystem, common, sigma_mu) -> tuple[Array, ContactForce]:
    """`sliding_vector_field` from `_common`'s values (shared with `_rolling`)."""
    s, u, omega, v_T, fin, F_T, F_n, tau = common
    r, d, rho = system.finger_radius, system.d, system.rho
    K = fin.a_Fn - 2.0 * omega * (v_T - fin.v_FT) + (r + d) * omega**2
    lever = u + sigma_mu * d
    omega_dot = (lever * (K - F_n) + tau) / (rho**2 + u * lever)
    f_n = K - u * omega_dot - F_n
    f_t = -sigma_mu * f_n
    v_T_dot = f_t + F_T - omega * (fin.v_Fn - u * omega)
    u_dot = v_T - fin.v_FT - (r + d) * omega
    return jnp.stack([r * omega, u_dot, omega_dot, v_T_dot]), ContactForce(f_n, f_t)


def frictionless_vector_field(
    system: PushSystem, state: ContactState, v_F, a_F, *, friction=None
) -> tuple[Array, ContactForce]:
    r"""Frictionless contact: sliding with $\mu_c = 0$ (docs: Model, "Frictionless contact").

    With $K = a_{Fn} - 2\omega(v_T - v_{FT}) + (r + d)\omega^2$:
    $\dot\omega = (u(K - F_n) + \tau)/(u^2 + \rho^2)$,
    $\dot v_T = \omega(u\omega - v_{Fn}) + F_T$, $\dot u = v_T - v_{FT} - (r + d)\omega$,
    $\dot s = r\omega$, and $f_n = K - u\dot\omega - F_n$, $f_t = 0$.

    **Arguments**

    - `system`: the `pushjax.PushSystem`.
    - `state`: `(4,)` reduced state $(s, u, \omega, v_T)$ (cm, cm, rad/s, cm/s).
    - `v_F`, `a_F`: `(2,)` finger velocity (cm/s) and acceleration (cm/s²), world frame.
    - `friction`: see `sliding_vector_field`.

    **Returns** `(d state / dt, ContactForce)`: the `(4,)` time derivative and the
    contact force per unit mass (cm/s²).
    """
    return sliding_vector_field(system, state, v_F, a_F, 0.0, friction=friction)


def _rolling(system: PushSystem, common):
    """Rolling's `(ṡ, u̇, ω̇, v̇_T, ContactForce)` from `_common`'s values (shared with
    `_sliding` in `mode_vector_field`)."""
    s, u, omega, v_T, fin, F_T, F_n, tau = common
    r, d, rho = system.finger_radius, system.d, system.rho
    omega_dot = (u * fin.a_Fn - d * fin.a_FT + r * u * omega**2 + d * F_T - u * F_n + tau) / (
        u**2 + d**2 + rho**2
    )
    f_n = fin.a_Fn - u * omega_dot + (r - d) * omega**2 - F_n
    f_t = fin.a_FT + d * omega_dot - u * omega**2 - F_T
    v_T_dot = fin.a_FT - omega * fin.v_Fn + d * omega_dot
    return r * omega, -r * omega, omega_dot, v_T_dot, ContactForce(f_n, f_t)


def rolling_vector_field(
    system: PushSystem, state, v_F, a_F, *, friction=None
) -> tuple[Array, ContactForce]:
    r"""Rolling contact (no slip) on the 3-state $(s, u, \omega)$ (docs: Model, "Rolling").

    $\dot u = -r\omega$, $v = v_F + \omega(d\,T - u\,n)$ (so $v_T = v_{FT} + d\omega$),
    $\dot\omega = \dfrac{u a_{Fn} - d a_{FT} + r u\omega^2 + d F_T - u F_n + \tau}
    {u^2 + d^2 + \rho^2}$,
    $f_n = a_{Fn} - u\dot\omega + (r - d)\omega^2 - F_n$,
    $f_t = a_{FT} + d\dot\omega - u\omega^2 - F_T$.

    **Arguments**

    - `system`: the `pushjax.PushSystem`.
    - `state`: `(3,)` rolling state $(s, u, \omega)$ (cm, cm, rad/s).
    - `v_F`, `a_F`: `(2,)` finger velocity (cm/s) and acceleration (cm/s²), world frame.
    - `friction`: see `sliding_vector_field`.

    **Returns** `(d state / dt, ContactForce)`: the `(3,)` time derivative and the
    contact force per unit mass (cm/s²). The force is consistent with rolling while
    $f_n \ge 0$ and $|f_t| \le \mu_c f_n$; this function does not check that.
    """
    s, u, omega = state
    v_T = _dot2(v_F, contact_frame(system, s)[2]) + system.d * omega
    s_dot, u_dot, omega_dot, _, force = _rolling(
        system, _common(system, jnp.stack([s, u, omega, v_T]), v_F, a_F, friction)
    )
    return jnp.stack([s_dot, u_dot, omega_dot]), force


def mode_vector_field(
    system: PushSystem, mode, state: ContactState, v_F, a_F, *, friction=None
) -> tuple[Array, ContactForce]:
    r"""The 4-state vector field and contact force of `mode` (a traced `Mode` integer).

    In rolling, $v_T$ is carried along with $\dot v_T = a_{FT} - \omega v_{Fn} + d\dot\omega$,
    which keeps the no-slip identity, so every mode works on the same state (docs: Model,
    "The simulated state in every mode").

    **Arguments**

    - `system`: the `pushjax.PushSystem` (its `contact_mu` sets $\mu_c$ for sliding).
    - `mode`: a `pushjax.Mode` value (may be traced).
    - `state`: `(4,)` reduced state $(s, u, \omega, v_T)$ (cm, cm, rad/s, cm/s).
    - `v_F`, `a_F`: `(2,)` finger velocity (cm/s) and acceleration (cm/s²), world frame.
    - `friction`: see `sliding_vector_field`.

    **Returns** `(d state / dt, ContactForce)`: the `(4,)` time derivative and the
    contact force per unit mass (cm/s²).
    """
    mu_c = system.contact_mu
    # mu_c may be inf (rolling only); the sliding branch is then unused, but an inf
    # coefficient would make its (discarded) values and gradients NaN.
    mu_finite = jnp.where(jnp.isfinite(mu_c), mu_c, 0.0)
    sigma_mu = jnp.where(
        mode == Mode.SLIDING_POSITIVE,
        mu_finite,
        jnp.where(mode == Mode.SLIDING_NEGATIVE, -mu_finite, 0.0),
    )
    # Both fields from one evaluation of the support friction (the same state and
    # finger inputs): the friction is most of a field's program, and every field
    # evaluation in a solve (stages, event conditions, mode selection) calls this.
    common = _common(system, state, v_F, a_F, friction)
    slide, f_slide = _sliding(system, common, sigma_mu)
    *roll, f_roll = _rolling(system, common)
    rolling = mode == Mode.ROLLING
    field = jnp.where(rolling, jnp.stack(roll), slide)
    force = ContactForce(
        jnp.where(rolling, f_roll.normal, f_slide.normal),
        jnp.where(rolling, f_roll.tangential, f_slide.tangential),
    )
    return field, force


def slip_velocity(system: PushSystem, state: ContactState, v_F) -> Array:
    r"""Slip velocity of the object's contact point over the finger's, along $T$.

    $v_{\text{slip}} = v_T - d\,\omega - v_{FT} = \dot u + \dot s$ (docs: Model,
    "Velocities and the contact constraint"); zero while rolling, its sign is the
    sliding direction σ.

    **Arguments**

    - `system`: the `pushjax.PushSystem`.
    - `state`: `(4,)` reduced state $(s, u, \omega, v_T)$ (cm, cm, rad/s, cm/s).
    - `v_F`: `(2,)` finger velocity, cm/s, world frame.

    **Returns** the slip velocity, cm/s (a scalar).
    """
    s, _, omega, v_T = state
    return v_T - system.d * omega - _dot2(v_F, contact_frame(system, s)[2])


def sliding_denominator(system: PushSystem, mode, u) -> Array:
    """`ρ² + u (u + σ μ_c d)`: the sliding mode is ill-posed (Painlevé) where it is ≤ 0."""
    mu_c = jnp.where(jnp.isfinite(system.contact_mu), system.contact_mu, 0.0)
    sigma = jnp.where(
        mode == Mode.SLIDING_POSITIVE, 1.0, jnp.where(mode == Mode.SLIDING_NEGATIVE, -1.0, 0.0)
    )
    return system.rho**2 + u * (u + sigma * mu_c * system.d)


def select_mode(
    system: PushSystem, state: ContactState, v_F, a_F, slip_tol=SLIP_TOLERANCE, *, friction=None
) -> Array:
    """Choose the contact mode at a state (the paper's Section 5; docs: Model, "Choosing
    the mode, and events").

    **Arguments**

    - `system`: the `pushjax.PushSystem` (its `contact_mu` is $\\mu_c$).
    - `state`: `(4,)` reduced state $(s, u, \\omega, v_T)$ (cm, cm, rad/s, cm/s).
    - `v_F`, `a_F`: `(2,)` finger velocity (cm/s) and acceleration (cm/s²), world frame.
    - `slip_tol`: relative slip below which the contact counts as not slipping.
    - `friction`: see `sliding_vector_field`.

    **Returns** the `pushjax.Mode` as an `int32` scalar, chosen by:

    - `contact_mu == 0`: frictionless.
    - Nonzero slip (`|slip| > slip_tol · (|v_F| + 1)`): sliding with that slip's sign.
    - Zero slip: hypothesise rolling and keep it if `|f_t| ≤ μ_c f_n`; otherwise slide
      with `σ = -sign(f_t)`. Friction then pushes the way rolling needed, at its cone
      limit, and the slip accelerates in the direction σ that it opposes.

    Separation (`f_n < 0`) is not a mode: callers check `f_n` of the chosen mode.
    """
    mu_c = system.contact_mu
    slip = slip_velocity(system, state, v_F)
    _, f_roll = mode_vector_field(system, Mode.ROLLING, state, v_F, a_F, friction=friction)
    cone_ok = jnp.abs(f_roll.tangential) <= mu_c * f_roll.normal
    slide_by_force = jnp.where(f_roll.tangential > 0, Mode.SLIDING_NEGATIVE, Mode.SLIDING_POSITIVE)
    stuck = jnp.where(cone_ok | jnp.isinf(mu_c), Mode.ROLLING, slide_by_force)
    slipping = jnp.abs(slip) > slip_tol * (jnp.linalg.norm(v_F) + 1.0)
    by_slip = jnp.where(slip > 0, Mode.SLIDING_POSITIVE, Mode.SLIDING_NEGATIVE)
    mode = jnp.where(slipping, by_slip, stuck)
    return jnp.where(mu_c == 0, Mode.FRICTIONLESS, mode).astype(jnp.int32)


def world_pose(system: PushSystem, state: ContactState, p_F) -> Array:
    r"""Object pose `(x, y, theta)` in the world (docs: Model, "Pose").

    `(x, y)` is the centroid, $p_c = p_F + (r + d)\,n + u\,T$, and
    $\theta = \varphi - \angle n_b$ is the rotation taking the vertices as given (about
    their centroid) to the world: a vertex $V$ is at $p_c + R(\theta)(V - \bar V)$.

    **Arguments**

    - `system`: the `pushjax.PushSystem`.
    - `state`: the reduced state; only its first two entries $(s, u)$ (cm) are used,
      so the rolling 3-state works too.
    - `p_F`: `(2,)` finger centre, cm, world frame.

    **Returns** `(3,)` pose: centroid `x`, `y` (cm) and orientation `theta` (rad).
    """
    s, u = state[0], state[1]
    phi, n, tangent = contact_frame(system, s)
    p_c = p_F + (system.finger_radius + system.d) * n + u * tangent
    n_b = system.edge_normal
    theta = phi - jnp.arctan2(n_b[1], n_b[0])
    return jnp.stack([p_c[0], p_c[1], theta])
