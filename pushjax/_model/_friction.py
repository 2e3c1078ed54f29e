r"""Support friction of a planar polygon sliding on a table (the paper's Γ; docs: Model,
"Support friction").

With uniform pressure and Coulomb friction of coefficient $\mu$, the force and torque
about the centroid, per unit mass (cm/s² and cm²/s²), are

$$F = -\frac{\mu g}{A}\int_B \hat v_q\,dA,\qquad
  \tau = -\frac{\mu g}{A}\int_B q \times \hat v_q\,dA,$$

where $q$ is relative to the centroid and $v_q = v + \omega J q$ (body frame).

Three forms are used, each where it is accurate to float64 round-off:

1. **Closed form** (instantaneous centre near the polygon). For $\omega \ne 0$ the
   velocity field is a rotation about $c = J v/\omega$, $v_q = \omega J (q - c)$, so
   $\int \hat v\,dA = \operatorname{sign}(\omega)\,J\,G(c)$ and
   $\int q\times\hat v\,dA = \operatorname{sign}(\omega)\,(H(c) + c\cdot G(c))$ with
   $G(c) = \int (q-c)/|q-c|\,dA$ and $H(c) = \int |q-c|\,dA$ evaluated exactly on a fan
   of signed triangles $(c, V_i, V_{i+1})$ (the Model page gives the edge terms).
2. **Far field** ($|c| > K R$, $R$ the circumradius, $K$ = `FAR_FIELD_RATIO`). There
   $H + c\cdot G$ cancels catastrophically (relative error $\sim 10^{-16}(|c|/R)^2$),
   but $\hat v_q$ has a convergent expansion in the polygon's complex moments. With
   $z = q_x + i q_y$, $V = v_x + i v_y$ and $\zeta = i\omega z/V$ ($|\zeta| \le 1/K$
   on the polygon), $v_q = V(1 + \zeta)$ and
   $\hat v_q = \hat V\,(1+\zeta)^{1/2}(1+\bar\zeta)^{-1/2}
   = \hat V\sum_{k,l}\binom{1/2}{k}\binom{-1/2}{l}\zeta^k\bar\zeta^l$, so with
   $P = i\omega R/V$ and the stored moments
   $m_{kl} = \frac1A\int (z/R)^k(\bar z/R)^l\,dA$ (`Polygon.complex_moments`),

   $$\int\hat v_q\,dA = A\hat V\sum_{k+l\le N} a_k b_l P^k\bar P^l m_{kl},\qquad
     \int q\times\hat v_q\,dA = \operatorname{Im}\Big(A R\hat V
     \sum_{k+l\le N} a_k b_l P^k\bar P^l m_{k,l+1}\Big)$$

   ($q\times w = \operatorname{Im}(\bar z w)$, $a_k = \binom{1/2}{k}$,
   $b_l = \binom{-1/2}{l}$). The terms of total degree $n$ are bounded by $(n+1)|P|^n$
   ($|a_k| \le 1/2$ for $k \ge 1$, $|b_l| \le 1$, $|m_{kl}| \le 1$), so $N$ =
   `MOMENT_ORDER` = 12 leaves at most ~2e-12 at the switch ($|P| = 1/K = 0.1$);
   measured on random polygons it is ~1e-15, as the moments decay too
   (`tests/test_friction.py`), and the closed form there is accurate to ~1e-14: the switch is
   invisible to `jax.grad`/`jax.jacfwd`. The expansion is a polynomial in $P$, $\bar P$
   and $\hat V$, smooth wherever $v \ne 0$, and costs ~500 complex multiplications
   where the fan Gauss rule it replaces (exact to degree 14, 64 nodes per edge)
   took a reciprocal square root per node.
3. **Translation limit** ($\omega = 0$): $P = 0$ leaves the $k = l = 0$ term,
   $\int\hat v\,dA = A\,v/|v|$, and zero torque ($m_{01} = 0$ about the centroid),
   with derivatives that are smooth across $\omega = 0$ (no special case needed).

**At rest** ($v = 0$ and $\omega = 0$) Coulomb friction is set-valued. pushjax
returns zero force and zero torque there, with zero derivatives: the object is not
sliding, so kinetic friction does no work. (Static friction is whatever the contact
needs; the reduced dynamics never rest on the table while pushed.)

**Support pressure** (`pressure` $= \beta \in [0, 1]$). Real objects rest more on
their rim or corners than uniform pressure assumes. The pressure is taken as the
mixture $(1 - \beta)\cdot\text{uniform} + \beta\cdot$(equal point supports at the
$n$ vertices), so, per unit mass,

$$F = (1 - \beta)\,F_{\text{uniform}} - \beta\,\frac{\mu g}{n}\sum_i \hat v_i,\qquad
  \tau = (1 - \beta)\,\tau_{\text{uniform}} - \beta\,\frac{\mu g}{n}\sum_i q_i\times\hat v_i,$$

with $q_i$ the vertex relative to the centroid and $v_i = v + \omega J q_i$. The total
normal load stays $g$ per unit mass for every $\beta$. In pure translation every
$\hat v_i = \hat v$, so $F = -\mu g\,\hat v$ still, and the vertex torque is
$-\beta(\mu g/n)(\sum_i q_i)\times\hat v$, zero when the vertex mean is the centroid.
A vertex at rest ($v_i = 0$: rotation exactly about that vertex) has a set-valued
direction; it contributes **zero**, the midpoint of its one-sided limits
$\pm A_i^\top\hat d$ along any line through the point, and zero derivatives (so
`jax.jacfwd` there is the derivative of all the other terms, which are smooth; the
one-sided derivatives of that vertex's term do not exist, it jumps). $\beta = 0$
gives bit for bit the uniform law.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._types import Array, ScalarLike
from ._geometry import MOMENT_ORDER, Polygon

__all__ = ["support_friction", "FAR_FIELD_RATIO"]

#: Switch to the far-field expansion when the instantaneous centre is farther than
#: this many circumradii from the centroid.
FAR_FIELD_RATIO = 10.0


def _expansion_coefficients(order: int) -> np.ndarray:
    """`a_k b_l = C(1/2, k) C(-1/2, l)` for `k + l <= order`, zero beyond: `(order+1,)*2`."""
    a = np.ones(order + 1)
    b = np.ones(order + 1)
    for k in range(1, order + 1):
        a[k] = a[k - 1] * (0.5 - (k - 1)) / k
        b[k] = b[k - 1] * (-0.5 - (k - 1)) / k
    k = np.arange(order + 1)
    return np.where(k[:, None] + k[None, :] <= order, np.outer(a, b), 0.0)


_COEFFICIENTS = _expansion_coefficients(MOMENT_ORDER)


def _rot90(v):
    return jnp.stack([-v[..., 1], v[..., 0]], axis=-1)


def _dot2(a, b):
    """`a · b` of 2-vectors, written out: `jnp.dot` is a kernel of its own on XLA's CPU
    backend, where a trial runs as a sequence of small kernels."""
    return a[0] * b[0] + a[1] * b[1]


#: Floor of `τ + |p|` in `_edge_log` (cm): reached only when the centre lies on an edge
#: or a vertex, where the second derivatives of G are infinite (a log singularity);
#: the floor keeps them finite there (about 690 times an edge's normal dyad).
_TINY = 1e-300


def _radius(r2: Array) -> tuple[Array, Array]:
    """`(|p|, 1/|p|)` from `|p|²`, both 0 at `p = 0` (double-where: finite derivatives)."""
    pos = r2 > 0
    r = jnp.where(pos, jnp.sqrt(jnp.where(pos, r2, 1.0)), 0.0)
    return r, jnp.where(pos, 1.0 / jnp.where(pos, r, 1.0), 0.0)


def _edge_log(tau: Array, r: Array, h: Array) -> Array:
    """`log(τ + r)`, `r = √(τ² + h²)`, without cancellation: `h²/(r - τ)` for `τ < 0`;
    floored at `_TINY` (the centre on the edge's segment), with zero derivative there."""
    neg = tau < 0
    plus = jnp.where(neg, h * h / jnp.where(neg, r - tau, 1.0), tau + r)
    ok = plus > _TINY
    return jnp.where(ok, jnp.log(jnp.where(ok, plus, 1.0)), np.log(_TINY))


class _EdgeTerms(NamedTuple):
    """Per-edge geometry of a polygon seen from a point `c`, each `(n,)`: the ccw
    edge's direction `(tx, ty)`, the signed distance `h` of `c` from its line, the
    ends' coordinates `τ` along it and distances `r` (with `1/r`, 0 at `r = 0`) from
    `c`, and `i0` $= \\Delta\\operatorname{asinh}(\\tau/|h|) = \\Delta\\log(\\tau + r)$."""

    tx: Array
    ty: Array
    h: Array
    tau_a: Array
    tau_b: Array
    r_a: Array
    r_b: Array
    inv_a: Array
    inv_b: Array
    i0: Array


def _edge_terms(polygon: Polygon, c: Array) -> _EdgeTerms:
    """The `_EdgeTerms` of every edge of `polygon` from the point `c` (body frame).

    `i0` is the log form, evaluated on the side of the edge's larger end (`asinh` is
    odd), so that it is accurate, and finite on the edge's line (h = 0, where the
    asinh form is 0/0); `_edge_log` floors it on the edge itself.
    """
    vertices = polygon.ccw_vertices
    a = vertices - c
    b = jnp.roll(vertices, -1, axis=0) - c
    # The direction from the shifted ends, not the polygon's own: h and τ are then
    # consistent with the rounded a and b, which far centres (|c| ~ 10 R) need, as
    # H + c·G cancels there (with exact directions the jet's Hessian lost 60x).
    chord = b - a
    inv_len = jax.lax.rsqrt(chord[:, 0] * chord[:, 0] + chord[:, 1] * chord[:, 1])
    tx, ty = chord[:, 0] * inv_len, chord[:, 1] * inv_len
    h = a[:, 0] * ty - a[:, 1] * tx
    tau_a, tau_b = a[:, 0] * tx + a[:, 1] * ty, b[:, 0] * tx + b[:, 1] * ty
    r_a, inv_a = _radius(a[:, 0] * a[:, 0] + a[:, 1] * a[:, 1])
    r_b, inv_b = _radius(b[:, 0] * b[:, 0] + b[:, 1] * b[:, 1])
    # Both sides are exact formulas, selected whole by one predicate: XLA may recompute
    # the predicate in several fused kernels, rounded differently when τ_a + τ_b ≈ 0,
    # and a sign chosen apart from its logs would then be wrong, not just inexact.
    i0 = jnp.where(
        tau_a + tau_b >= 0,
        _edge_log(tau_b, r_b, h) - _edge_log(tau_a, r_a, h),
        _edge_log(-tau_a, r_a, h) - _edge_log(-tau_b, r_b, h),
    )
    return _EdgeTerms(tx, ty, h, tau_a, tau_b, r_a, r_b, inv_a, inv_b, i0)


def _g_and_h_terms(e: _EdgeTerms) -> list[Array]:
    """Per-edge terms of `(G_x, G_y, H)` (`_g_and_h`), each `(n,)`."""
    hhi = e.h * e.h * e.i0
    hdr = e.h * (e.r_b - e.r_a)
    return [
        0.5 * (hhi * e.ty + hdr * e.tx),
        0.5 * (-hhi * e.tx + hdr * e.ty),
        (e.h * (e.tau_b * e.r_b - e.tau_a * e.r_a) + e.h * hhi) / 6.0,
    ]


def _g_and_h(polygon: Polygon, c: Array) -> tuple[Array, Array]:
    """Exact `G(c) = ∫(q-c)/|q-c| dA` and `H(c) = ∫|q-c| dA` over a polygon.

    Fan of signed triangles `(c, a, b)` for each ccw edge a→b. With `t` the edge
    direction, `h` the signed distance of `c` from its line, `τ = (·-c)·t`,
    `R = |·-c|`, `ê = (t_y, -t_x)` (`_edge_terms`):

        H += [h τ R + h³ asinh(τ/|h|)]_a^b / 6
        G += [h² asinh(τ/|h|) ê + h R t]_a^b / 2

    (polar integration about `c`, `τ = |h| tan θ`), with the asinh differences in
    their log form `i0`, finite for h = 0 (where an edge contributes nothing, while
    its terms' derivatives in `c` do not vanish). The terms of all edges are summed in
    one reduction (one kernel on XLA's CPU backend).
    """
    g_x, g_y, h_value = jnp.sum(jnp.stack(_g_and_h_terms(_edge_terms(polygon, c))), axis=1)
    return jnp.stack([g_x, g_y]), h_value


def _integrals_closed(polygon: Polygon, velocity: Array, omega: Array):
    """`(∫v̂ dA, ∫q×v̂ dA)` from the exact `G`, `H`; needs `omega != 0`."""
    c = _rot90(velocity) / omega
    g, h = _g_and_h(polygon, c)
    sgn = jnp.sign(omega)
    return sgn * _rot90(g), sgn * (h + _dot2(c, g))


def _far_field_matrix(polygon: Polygon) -> Array:
    """`(52, 26)` real form of the two `(13, 13)` complex matrices `a_k b_l m_kl` and
    `a_k b_l m_{k,l+1}`: rows `[Re w, Im w]` of each `w = M p̄`, from `[Re p, Im p]`."""
    m = polygon.complex_moments
    n = MOMENT_ORDER + 1
    blocks = []
    for cols in (slice(0, n), slice(1, n + 1)):
        mr, mi = _COEFFICIENTS * m[0][:, cols], _COEFFICIENTS * m[1][:, cols]
        # M p̄ = (Mr + i Mi)(pr - i pi) = (Mr pr + Mi pi) + i (Mi pr - Mr pi).
        blocks.append(jnp.block([[mr, mi], [mi, -mr]]))
    return jnp.concatenate(blocks, axis=0)


def _powers(p1: Array, n: int) -> Array:
    """`(P^k)_{k<n}` of a complex scalar by doubling (`[1, P]`, then `[1..P^3]`,
    `[1..P^7]`, ...: a few vector products, which XLA compiles in about half the time
    of n chained scalar ones)."""
    powers, square = jnp.stack([jnp.ones_like(p1), p1]), p1
    while powers.shape[0] < n:
        square = square * square  # P^(2^j)
        powers = jnp.concatenate([powers, powers * square])
    return powers[:n]


def _integrals_far_field(polygon: Polygon, velocity: Array, omega: Array):
    """`(∫v̂ dA, ∫q×v̂ dA)` by the moment expansion (module docstring); needs `v != 0`
    and `|ω| R < |v|` (converges like `(|ω| R/|v|)^N`).

    The powers `p = (P^k)` by doubling (`_powers`), then both quadratic forms
    `pᵀ M p̄` from one real matrix-vector product (a matrix-matrix product under
    `vmap`).
    """
    n = MOMENT_ORDER + 1
    vx, vy = velocity[0], velocity[1]
    speed2 = vx * vx + vy * vy
    inv = jax.lax.rsqrt(speed2)
    # P = iωR/V = iωR V̄/|V|² = (ωR/|V|²)(vy + i vx).
    k = omega * polygon.circumradius / speed2
    powers = _powers(k * vy + 1j * (k * vx), n)
    pr, pi = jnp.real(powers), jnp.imag(powers)
    w = _far_field_matrix(polygon) @ jnp.concatenate([pr, pi])
    # S = p · w, for w of each matrix.
    s_lin = (pr @ w[:n] - pi @ w[n : 2 * n], pr @ w[n : 2 * n] + pi @ w[:n])
    s_ang = (pr @ w[2 * n : 3 * n] - pi @ w[3 * n :], pr @ w[3 * n :] + pi @ w[2 * n : 3 * n])
    hx, hy = vx * inv, vy * inv  # V̂
    area = polygon.area
    lin = area * jnp.stack([hx * s_lin[0] - hy * s_lin[1], hx * s_lin[1] + hy * s_lin[0]])
    ang = area * polygon.circumradius * (hx * s_ang[1] + hy * s_ang[0])
    return lin, ang


def _uniform_support_friction(polygon: Polygon, velocity: Array, omega: Array, mu, gravity):
    """The uniform-pressure law (β = 0): closed form near, expansion far, zero at rest."""
    velocity = jnp.asarray(velocity, dtype=float)
    omega = jnp.asarray(omega, dtype=float)
    radius = polygon.circumradius
    speed2 = jnp.sum(velocity**2)
    at_rest = (speed2 == 0.0) & (omega == 0.0)
    far = (speed2 > (FAR_FIELD_RATIO * radius * omega) ** 2) & ~at_rest
    # Double-where: each branch sees inputs where its formula is finite, so the
    # unselected branch cannot put NaN into the gradient of the selected one.
    # Closed form divides by omega (NaN at omega = 0): give it a centre at the centroid.
    # The expansion divides by |v| and converges for |ω| R < |v|: give it a translation.
    # A `lax.cond`: one sample runs one branch (the trials on CPU, one after another),
    # and its guards inside it; under `vmap` with a batched `far` both run and are
    # selected, as with `where`, each with its guards.
    lin, ang = jax.lax.cond(
        far,
        lambda: _integrals_far_field(
            polygon, jnp.where(far, velocity, jnp.array([1.0, 0.0])), jnp.where(far, omega, 0.0)
        ),
        lambda: _integrals_closed(
            polygon, jnp.where(far | at_rest, 0.0, velocity), jnp.where(far | at_rest, 1.0, omega)
        ),
    )
    scale = -mu * gravity / polygon.area
    force = jnp.where(at_rest, 0.0, scale * lin)
    torque = jnp.where(at_rest, 0.0, scale * ang)
    return force, torque


def _vertex_sums(polygon: Polygon, velocity: Array, omega: Array):
    """`(Σ v̂_i, Σ q_i×v̂_i)` over the vertices; a vertex with `v_i = 0` contributes 0.

    Zero at rest too (every `v_i = 0`), with zero derivatives, as the uniform law.
    """
    q = polygon.ccw_vertices
    qx, qy = q[:, 0], q[:, 1]
    ax = velocity[0] - omega * qy
    ay = velocity[1] + omega * qx
    speed2 = ax * ax + ay * ay
    moving = speed2 > 0.0
    # Double-where: rsqrt(0) = inf, and 0 * inf would put NaN into the value and the
    # derivatives of a vertex at rest (rotation about it, or the whole object at rest).
    inv = jnp.where(moving, jax.lax.rsqrt(jnp.where(moving, speed2, 1.0)), 0.0)
    hx, hy = ax * inv, ay * inv
    return jnp.stack([jnp.sum(hx), jnp.sum(hy)]), jnp.sum(qx * hy - qy * hx)


def support_friction(
    polygon: Polygon,
    velocity: Array,
    omega: ScalarLike,
    mu: ScalarLike,
    gravity: ScalarLike = 981.0,
    pressure: ScalarLike = 0.0,
) -> tuple[Array, Array]:
    r"""Support friction force and torque on a sliding polygon, per unit mass.

    **Arguments** (all in the polygon's body frame, see `pushjax.Polygon`):

    - `polygon`: the object.
    - `velocity`: `(2,)` centroid velocity, cm/s.
    - `omega`: angular velocity, rad/s (counter-clockwise positive).
    - `mu`: support friction coefficient μ.
    - `gravity`: g, cm/s² (981 by default, the paper's units).
    - `pressure`: support pressure β in [0, 1] (default 0, uniform pressure; not
      checked here, `pushjax.PushSystem` validates it): the fraction of the load
      carried by equal point supports at the vertices.

    **Returns** `(force, torque)`: `force` `(2,)` in cm/s² and `torque` about the
    centroid in cm²/s², both per unit mass:
    $F = -(\mu g/A)\int_B \hat v_q\,dA$, $\tau = -(\mu g/A)\int_B q\times\hat v_q\,dA$
    (the paper's Γ; docs: Model, "Support friction") for β = 0, and in general
    $F = (1-\beta)F_{\text{uniform}} - \beta(\mu g/n)\sum_i\hat v_i$,
    $\tau = (1-\beta)\tau_{\text{uniform}} - \beta(\mu g/n)\sum_i q_i\times\hat v_i$,
    $v_i = v + \omega J q_i$ at the $n$ vertices (docs: Model, "Support pressure"). A
    vertex with $v_i = 0$ (rotation about it) contributes zero, see the module docstring.

    Exact closed form when the instantaneous centre $c = Jv/\omega$ is within
    `FAR_FIELD_RATIO` circumradii of the centroid, an expansion in the polygon's
    complex moments beyond (to ~1e-14), which includes the translation limit
    $\omega = 0$. Zero at rest ($v = 0$, $\omega = 0$), see the module docstring.
    Pure and single-sample: `jax.vmap` it over velocities.
    """
    velocity = jnp.asarray(velocity, dtype=float)
    omega = jnp.asarray(omega, dtype=float)
    pressure = jnp.asarray(pressure, dtype=float)
    force, torque = _uniform_support_friction(polygon, velocity, omega, mu, gravity)
    # The mixture, written so that β = 0 returns the uniform law bit for bit (1.0 * x
    # and x + 0 are exact) while jax.jacfwd in β stays the true derivative there.
    lin_v, ang_v = _vertex_sums(polygon, velocity, omega)
    point_scale = -pressure * mu * gravity / polygon.num_edges
    uniform = 1.0 - pressure
    return uniform * force + point_scale * lin_v, uniform * torque + point_scale * ang_v
