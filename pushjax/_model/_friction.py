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


def _cross(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _g_and_h(ccw_vertices: Array, c: Array) -> tuple[Array, Array]:
    """Exact `G(c) = ∫(q-c)/|q-c| dA` and `H(c) = ∫|q-c| dA` over a polygon.

    Fan of signed triangles `(c, a, b)` for each ccw edge a→b. With `t` the edge
    direction, `h = (a-c)×(b-c)/|b-a|`, `τ = (·-c)·t`, `R = |·-c|`, `ê = (t_y, -t_x)`:

        H += [h τ R + h³ asinh(τ/|h|)]_a^b / 6
        G += [h² asinh(τ/|h|) ê + h R t]_a^b / 2

    (polar integration about `c`, `τ = |h| tan θ`). An edge whose line passes through
    `c` (h = 0) contributes nothing, but its terms' derivatives in `c` do not vanish.
    """
    a = ccw_vertices - c
    b = jnp.roll(ccw_vertices, -1, axis=0) - c
    chord = b - a
    length = jnp.linalg.norm(chord, axis=-1)
    t = chord / length[:, None]
    h = _cross(a, b) / length
    e_hat = jnp.stack([t[:, 1], -t[:, 0]], axis=-1)
    degenerate = jnp.abs(h) <= 1e-14 * length
    # asinh(τ/|h|) is inf/NaN for h = 0. Every term carrying it has a factor h² or h³,
    # so value and h-derivative of those terms vanish there: zero the asinh only. The
    # h τ R and h R t terms stay, as their h-derivatives (τ R, R t) do not vanish.
    abs_h = jnp.where(degenerate, 1.0, jnp.abs(h))

    def bracket(p):
        tau = jnp.sum(p * t, axis=-1)
        # |p| has a NaN gradient at p = 0 (c on a vertex); the term vanishes there.
        r2 = jnp.sum(p * p, axis=-1)
        r_safe = jnp.sqrt(jnp.where(r2 > 0, r2, 1.0))
        r = jnp.where(r2 > 0, r_safe, 0.0)
        ash = jnp.where(degenerate, 0.0, jnp.arcsinh(tau / abs_h))
        h_term = (h * tau * r + h**3 * ash) / 6.0
        g_term = (h**2 * ash)[:, None] * e_hat + (h * r)[:, None] * t
        return h_term, g_term / 2.0

    hb, gb = bracket(b)
    ha, ga = bracket(a)
    return jnp.sum(gb - ga, axis=0), jnp.sum(hb - ha)


def _integrals_closed(polygon: Polygon, velocity: Array, omega: Array):
    """`(∫v̂ dA, ∫q×v̂ dA)` from the exact `G`, `H`; needs `omega != 0`."""
    c = _rot90(velocity) / omega
    g, h = _g_and_h(polygon.ccw_vertices, c)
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
    v_near = jnp.where(far | at_rest, 0.0, velocity)
    w_near = jnp.where(far | at_rest, 1.0, omega)
    # The expansion divides by |v| and converges for |ω| R < |v|: give it a translation.
    v_far = jnp.where(far, velocity, jnp.array([1.0, 0.0]))
    w_far = jnp.where(far, omega, 0.0)
    lin_c, ang_c = _integrals_closed(polygon, v_near, w_near)
    lin_q, ang_q = _integrals_far_field(polygon, v_far, w_far)
    lin = jnp.where(far, lin_q, lin_c)
    ang = jnp.where(far, ang_q, ang_c)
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
