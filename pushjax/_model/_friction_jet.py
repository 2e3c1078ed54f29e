r"""Second-order Taylor model ("jet") of support friction in the contact frame.

The GHO observer needs $\partial\Phi/\partial x$, where $\Phi$ stacks Lie derivatives
of the vector field up to order $n - 1$. Support friction enters the field through
$z = (v_T, v_n, \omega)$ only, so $\partial\Phi/\partial x$ needs derivatives of
friction up to order $n - 2$ (two for frictionless contact, one for rolling). Nested
forward differentiation of `pushjax.support_friction` itself is exact but costly:
order-4 nesting through its closed form (an `asinh` per edge end) and its far-field
expansion (a 91-term polynomial) makes both the program (XLA compile time) and its run
time large. Here, instead, friction is
expanded once per evaluation point $z_0$,

$$\hat\Gamma(z) = \Gamma(z_0) + D\Gamma(z_0)\,\delta + \tfrac12 D^2\Gamma(z_0)[\delta, \delta],
  \qquad \delta = z - z_0,$$

and the Lie derivatives are taken through $\hat\Gamma$, a cheap polynomial. Every
derivative of order $\le 2$ at $z_0$ is unchanged, so $\Phi$ and $\partial\Phi/\partial x$
at the point are *exact* (not approximations); only third and higher derivatives
(never needed) differ.

**How the coefficients are computed** (body frame, $y = (v_x, v_y, \omega)$, then
rotated into the contact frame by the linear maps of `pushjax.contact_friction`):

- near field (instantaneous centre within `FAR_FIELD_RATIO` circumradii): the first
  and second derivatives of the exact closed forms $G(c)$, $H(c)$ in the centre $c$,
  themselves in closed form as boundary integrals (`_g_and_h_jet`), then the chain
  rule through $c = Jv/\omega$, written out (`_closed_jet`);
- far field: `support_friction`'s own moment expansion, whose derivatives in
  $P = i\omega R/V$ are bilinear forms of the power vectors (see `_far_jet`), then the
  chain rule through $P(v, \omega)$ and $\hat V(v)$, written out on second-order jets;
- at rest: zero, as `support_friction` (zero value and derivatives);
- the point supports of a support pressure $\beta > 0$ (`PushSystem.support_pressure`):
  per-node formulas differentiated by hand (`_node_jet`), with the vertices as nodes
  and unit weights (the vertex term is the gradient of $\sum_i |v_i|$); a vertex with
  $v_i = 0$ contributes zero, as in `support_friction`. The jet is exact wherever
  every $v_i \ne 0$ (there the vertex term is smooth).

No nested automatic differentiation is left: on XLA's CPU backend, where a trial runs
as a sequence of small kernels, that made the jet a third of the observer's cost.
Nested `jax.jacfwd` through `support_friction` is the reference in the tests.

The branch is a `lax.cond`: one branch runs for a single sample, which is how the
trials run on CPU (`lax.map`); under `vmap` with a batched predicate XLA evaluates
both and selects. The two branches agree to ~1e-13 at the switch (`pushjax._friction`
docs).
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jax import lax

from .._types import Array
from ._friction import _COEFFICIENTS, FAR_FIELD_RATIO, _powers
from ._geometry import MOMENT_ORDER, Polygon
from ._system import PushSystem

__all__ = ["FrictionJet", "friction_jet", "support_friction_jet"]


def _quadratic(value, jac, hess, centre):
    """The map `x -> value + jac δ + ½ hess[δ, δ]`, `δ = x - centre`."""

    def model(x):
        d = x - centre
        # Products and sums, not `@`/einsum: small matrix products are separate kernels
        # on XLA's CPU backend, and this model is differentiated inside every Lie
        # derivative of the observer.
        second = jnp.sum(hess * (d[:, None] * d[None, :])[None], axis=(1, 2))
        return value + jnp.sum(jac * d[None, :], axis=1) + 0.5 * second

    return model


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


def _g_and_h_jet(polygon: Polygon, c: Array):
    r"""Value, Jacobian and Hessian in $c$ of $(G_x, G_y, H)$, in closed form.

    $G(c) = \int_B (q-c)/|q-c|\,dA$ and $H(c) = \int_B |q-c|\,dA$ (values from
    `pushjax._friction._g_and_h`). Their derivatives are boundary integrals: for
    $F(c) = \int_B f(q - c)\,dA$, $\partial_j F = -\oint f\,\nu_j\,ds$ (divergence
    theorem; $\nu$ the outward normal), so with $n = (q-c)/|q-c|$, $r = |q - c|$,

    $$\nabla H = -G,\qquad \partial_j G_i = -\oint n_i\,\nu_j\,ds,\qquad
      \partial_k\partial_j G_i = \oint \frac{\delta_{ik} - n_i n_k}{r}\,\nu_j\,ds.$$

    On an edge with direction $t$, outward normal $e$, $q - c = \tau t + h e$
    ($h$ the centre's signed distance from the edge's line, $\tau$ from $\tau_a$ to
    $\tau_b$) the integrals are elementary: $\int n\,d\tau = \Delta r\,t + h I_0 e$
    and $\int (I - nn^\top)/r\,d\tau = \Delta(\tau/r)\,tt^\top
    + (I_0 - \Delta(\tau/r))\,ee^\top + h\Delta(1/r)\,(te^\top + et^\top)$, with
    $I_0 = \Delta\operatorname{asinh}(\tau/|h|) = \Delta\log(\tau + r)$ (evaluated on
    the side of the edge's larger end, so that it stays finite on the edge's line,
    $h = 0$). Exact where the centre is off the
    polygon's boundary; on it the second derivatives are infinite and come out large
    but finite (the floor `_TINY`). The terms of every edge, the
    values' too, are summed in one reduction.

    **Returns** `(value (3,), jacobian (3, 2), hessian (3, 2, 2))`.
    """
    vertices = polygon.ccw_vertices
    a = vertices - c
    b = jnp.roll(vertices, -1, axis=0) - c
    # The direction from the shifted ends, not the polygon's own: h and τ are then
    # consistent with the rounded a and b, which far centres (|c| ~ 10 R) need, as
    # H + c·G cancels there (with exact directions the Hessian lost 60x).
    chord = b - a
    inv_len = lax.rsqrt(chord[:, 0] * chord[:, 0] + chord[:, 1] * chord[:, 1])
    tx, ty = chord[:, 0] * inv_len, chord[:, 1] * inv_len
    ex, ey = ty, -tx  # outward normal of a ccw edge
    h = a[:, 0] * ty - a[:, 1] * tx
    tau_a, tau_b = a[:, 0] * tx + a[:, 1] * ty, b[:, 0] * tx + b[:, 1] * ty
    r_a, inv_a = _radius(a[:, 0] * a[:, 0] + a[:, 1] * a[:, 1])
    r_b, inv_b = _radius(b[:, 0] * b[:, 0] + b[:, 1] * b[:, 1])
    # I₀ on the side of the larger end (asinh is odd). Both sides are exact formulas,
    # selected whole by one predicate: XLA may recompute the predicate in several fused
    # kernels, rounded differently when τ_a + τ_b ≈ 0, and a sign chosen apart from its
    # logs would then be wrong, not just inexact.
    i0 = jnp.where(
        tau_a + tau_b >= 0,
        _edge_log(tau_b, r_b, h) - _edge_log(tau_a, r_a, h),
        _edge_log(-tau_a, r_a, h) - _edge_log(-tau_b, r_b, h),
    )
    d_r, d_tau_r = r_b - r_a, tau_b * inv_b - tau_a * inv_a
    # The values (`pushjax._friction._g_and_h`, with I₀ for its asinh differences):
    # G = Σ (h² I₀ e + h Δr t)/2 and H = Σ (h Δ(τ r) + h³ I₀)/6.
    hhi = h * h * i0
    # ∫ n dτ = Δr t + h I₀ e, and the projector ∫ (I - n nᵀ)/r dτ (symmetric).
    nx, ny = d_r * tx + h * i0 * ex, d_r * ty + h * i0 * ey
    p_ee, p_te = i0 - d_tau_r, h * (inv_b - inv_a)
    p00 = d_tau_r * tx * tx + p_ee * ex * ex + 2.0 * p_te * tx * ex
    p01 = d_tau_r * tx * ty + p_ee * ex * ey + p_te * (tx * ey + ex * ty)
    p11 = d_tau_r * ty * ty + p_ee * ey * ey + 2.0 * p_te * ty * ey
    # Every per-edge term in one array, summed over the edges at once (one reduction).
    terms = jnp.stack(
        [
            0.5 * (hhi * ex + h * d_r * tx),
            0.5 * (hhi * ey + h * d_r * ty),
            (h * (tau_b * r_b - tau_a * r_a) + h * hhi) / 6.0,
            -nx * ex,
            -nx * ey,
            -ny * ex,
            -ny * ey,
            p00 * ex,
            p00 * ey,
            p01 * ex,
            p01 * ey,
            p11 * ex,
            p11 * ey,
        ]
    )
    (gx, gy, h_value, g00, g01, g10, g11, q00x, q00y, q01x, q01y, q11x, q11y) = jnp.sum(
        terms, axis=1
    )
    value = jnp.stack([gx, gy, h_value])
    jac = jnp.stack([jnp.stack([g00, g01]), jnp.stack([g10, g11]), -jnp.stack([gx, gy])])
    # d²G_i/dc_j dc_k = Σ P_ik e_j.
    hess = jnp.stack(
        [
            jnp.stack([jnp.stack([q00x, q01x]), jnp.stack([q00y, q01y])]),
            jnp.stack([jnp.stack([q01x, q11x]), jnp.stack([q01y, q11y])]),
            -jac[:2],
        ]
    )
    return value, jac, hess


def _closed_jet(polygon: Polygon, velocity: Array, omega: Array):
    r"""Value, Jacobian, Hessian of `(∫v̂ dA, ∫q×v̂ dA)` from the closed form (ω ≠ 0).

    With $c = Jv/\omega$: $\int\hat v = \operatorname{sign}\omega\,J G(c)$ and
    $\int q\times\hat v = \operatorname{sign}\omega\,(H(c) + c\cdot G(c))$. The
    derivatives of $u = (G, H)$ in $c$ are closed forms (`_g_and_h_jet`); the chain
    rule through $c(y)$, $y = (v, \omega)$, is written out:
    $D u = u_c\,Dc$ and $D^2u = Dc^\top u_{cc}\,Dc + \sum_a u_{c_a} D^2 c_a$, with
    $c = (-v_y, v_x)/\omega$, and for $\phi = H + c\cdot G$ the product rule.
    """
    q = 1.0 / omega
    vx, vy = velocity[0], velocity[1]
    c0 = jnp.stack([-vy, vx]) / omega  # as support_friction: H + c·G cancels
    u, uc, ucc = _g_and_h_jet(polygon, c0)
    zero = jnp.zeros_like(q)
    q2, q3 = q * q, q * q * q
    # Dc[a, i] = ∂c_a/∂y_i and D²c[a, i, k], y = (v_x, v_y, ω).
    dc = jnp.stack([jnp.stack([zero, -q, vy * q2]), jnp.stack([q, zero, -vx * q2])])
    d2c = jnp.stack(
        [
            jnp.stack(
                [
                    jnp.stack([zero, zero, zero]),
                    jnp.stack([zero, zero, q2]),
                    jnp.stack([zero, q2, -2.0 * vy * q3]),
                ]
            ),
            jnp.stack(
                [
                    jnp.stack([zero, zero, -q2]),
                    jnp.stack([zero, zero, zero]),
                    jnp.stack([-q2, zero, 2.0 * vx * q3]),
                ]
            ),
        ]
    )
    du = jnp.sum(uc[:, :, None] * dc[None], axis=1)  # (3, 3)
    d2u = jnp.sum(
        ucc[:, :, :, None, None] * dc[None, :, None, :, None] * dc[None, None, :, None, :],
        axis=(1, 2),
    ) + jnp.sum(uc[:, :, None, None] * d2c[None], axis=1)  # (3, 3, 3)
    g, dg, d2g = u[:2], du[:2], d2u[:2]
    # φ = H + c·G.
    phi = u[2] + jnp.sum(c0 * g)
    dphi = du[2] + jnp.sum(dc * g[:, None] + c0[:, None] * dg, axis=0)
    cross = jnp.sum(dc[:, :, None] * dg[:, None, :], axis=0)
    d2phi = d2u[2] + jnp.sum(d2c * g[:, None, None] + c0[:, None, None] * d2g, axis=0)
    d2phi = d2phi + cross + cross.T
    sign = jnp.sign(omega)
    value = sign * jnp.stack([-g[1], g[0], phi])
    jac = sign * jnp.stack([-dg[1], dg[0], dphi])
    hess = sign * jnp.stack([-d2g[1], d2g[0], d2phi])
    return value, jac, hess


class _Jet2(NamedTuple):
    """A scalar's value `v`, gradient `g` `(3,)` and Hessian `h` `(3, 3)` in `y`."""

    v: Array
    g: Array
    h: Array


def _outer(a: Array, b: Array) -> Array:
    return a[:, None] * b[None, :]


def _jmul(a: _Jet2, b: _Jet2) -> _Jet2:
    """The product rule: `D²(ab) = a D²b + b D²a + Da Dbᵀ + Db Daᵀ`."""
    cross = _outer(a.g, b.g)
    return _Jet2(a.v * b.v, a.v * b.g + b.v * a.g, a.v * b.h + b.v * a.h + cross + cross.T)


def _jadd(a: _Jet2, b: _Jet2) -> _Jet2:
    return _Jet2(a.v + b.v, a.g + b.g, a.h + b.h)


def _jsub(a: _Jet2, b: _Jet2) -> _Jet2:
    return _Jet2(a.v - b.v, a.g - b.g, a.h - b.h)


def _jscale(c, a: _Jet2) -> _Jet2:
    return _Jet2(c * a.v, c * a.g, c * a.h)


def _jcompose(f, f1, f2, grad: Array, hess: Array) -> _Jet2:
    """The jet of `f(x(y))` from `f, f', f''` at `x` and `x`'s gradient and Hessian."""
    return _Jet2(f, f1 * grad, f2 * _outer(grad, grad) + f1 * hess)


def _jquadratic(c: Array, a: _Jet2, b: _Jet2) -> _Jet2:
    """The jet of `S(a, b)` at the point, from `c = (S, S_a, S_b, S_aa, S_ab, S_bb)`."""
    ab = _outer(a.g, b.g)
    return _Jet2(
        c[0],
        c[1] * a.g + c[2] * b.g,
        c[1] * a.h
        + c[2] * b.h
        + c[3] * _outer(a.g, a.g)
        + c[4] * (ab + ab.T)
        + c[5] * _outer(b.g, b.g),
    )


def _far_jet(polygon: Polygon, velocity: Array, omega: Array):
    r"""Value, Jacobian, Hessian of the far-field moment expansion (`support_friction`'s
    own far field, `pushjax._friction._integrals_far_field`).

    The expansion is $\int\hat v\,dA = A\,\hat V S_1(P)$ and
    $\int q\times\hat v\,dA = A R\,\operatorname{Im}(\hat V S_2(P))$ (complex notation,
    $V = v_x + i v_y$, $P = i\omega R/V$), with $S_j = p^\top M_j\,\bar p$,
    $p = (P^k)_{k \le N}$. The derivatives of $S_j$ in $(P, \bar P)$ to second order
    are the bilinear forms $q_a^\top M_j\,\bar q_b$, $a + b \le 2$, of
    $q_0 = p$, $q_1 = (kP^{k-1})$, $q_2 = (k(k-1)P^{k-2})$: one small matrix product.
    In real coordinates $P = a + ib$ ($\partial_a = \partial_P + \partial_{\bar P}$,
    $\partial_b = i(\partial_P - \partial_{\bar P})$) they give $S_j$'s first and
    second derivatives in $(a, b)$ at $P_0$. The chain rule through
    $a + ib = (\omega R/|V|^2)(v_y + i v_x)$ and $\hat V = V/|V|$ is written out on
    second-order jets in $y = (v, \omega)$ (`_Jet2`): exact to second order at the
    point. Smooth wherever $v \ne 0$, $\omega = 0$ included.
    """
    n = MOMENT_ORDER + 1
    radius = polygon.circumradius
    vx, vy = velocity[0], velocity[1]
    speed2 = vx * vx + vy * vy
    inv2 = 1.0 / speed2
    # P = a + ib = (ωR/|V|²)(v_y + i v_x), as jets in y = (v_x, v_y, ω).
    e = jnp.eye(3)
    vx_j, vy_j, w_j = (_Jet2(x, e[i], jnp.zeros((3, 3))) for i, x in enumerate((vx, vy, omega)))
    d_speed2 = jnp.stack([2.0 * vx, 2.0 * vy, jnp.zeros_like(vx)])
    h_speed2 = jnp.diag(jnp.array([2.0, 2.0, 0.0]))
    k_j = _jmul(
        w_j, _jcompose(radius * inv2, -radius * inv2**2, 2.0 * radius * inv2**3, d_speed2, h_speed2)
    )
    k_j = k_j._replace(v=omega * radius / speed2)  # the value as support_friction's
    a_j, b_j = _jmul(k_j, vy_j), _jmul(k_j, vx_j)
    a0, b0 = a_j.v, b_j.v
    powers = _powers(a0 + 1j * b0, n)
    k = jnp.arange(n, dtype=float)
    zero = jnp.zeros(1, powers.dtype)
    first = k * jnp.concatenate([zero, powers[:-1]])
    second = k * (k - 1.0) * jnp.concatenate([zero, zero, powers[:-2]])
    q = jnp.stack([powers, first, second])  # (3, n)
    moments = polygon.complex_moments[0] + 1j * polygon.complex_moments[1]
    coeffs = jnp.asarray(_COEFFICIENTS)
    forms = [
        q @ (coeffs * moments[:, cols]) @ jnp.conj(q).T for cols in (slice(0, n), slice(1, n + 1))
    ]

    def model(form):
        # S, ∂S/∂(a, b), ∂²S/∂(a, b)² from the (P, P̄) derivatives form[a, b].
        s_p, s_q = form[1, 0], form[0, 1]
        s_pp, s_pq, s_qq = form[2, 0], form[1, 1], form[0, 2]
        grad = (s_p + s_q, 1j * (s_p - s_q))
        hess = (s_pp + 2.0 * s_pq + s_qq, 1j * (s_pp - s_qq), -(s_pp - 2.0 * s_pq + s_qq))
        values = jnp.stack([form[0, 0], *grad, *hess])
        return jnp.real(values), jnp.imag(values)

    lin_re, lin_im = model(forms[0])
    ang_re, ang_im = model(forms[1])
    area = polygon.area
    inv = lax.rsqrt(speed2)
    inv_j = _jcompose(inv, -0.5 * inv * inv2, 0.75 * inv * inv2 * inv2, d_speed2, h_speed2)
    hx, hy = _jmul(vx_j, inv_j), _jmul(vy_j, inv_j)  # V̂
    lr, li = _jquadratic(lin_re, a_j, b_j), _jquadratic(lin_im, a_j, b_j)
    ar, ai = _jquadratic(ang_re, a_j, b_j), _jquadratic(ang_im, a_j, b_j)
    out = [
        _jscale(area, _jsub(_jmul(hx, lr), _jmul(hy, li))),
        _jscale(area, _jadd(_jmul(hx, li), _jmul(hy, lr))),
        _jscale(area * radius, _jadd(_jmul(hx, ai), _jmul(hy, ar))),
    ]
    return (
        jnp.stack([o.v for o in out]),
        jnp.stack([o.g for o in out]),
        jnp.stack([o.h for o in out]),
    )


def _node_jet(nodes: Array, weights: Array, velocity: Array, omega: Array):
    r"""Value, Jacobian, Hessian of $\sum_i w_i\,(\hat v_i, q_i\times\hat v_i)$, per node.

    Friction is a gradient: $(\int\hat v, \int q\times\hat v) = \nabla_y\Psi$ with
    $\Psi(y) = \int |v_q|\,dA$, $v_q = A_q y$, $A_q = [I \mid Jq]$. Per node, with
    $N = v_q/|v_q|$, $N^\perp = JN$, $g = A_q^\top N$ and $p = A_q^\top N^\perp$, the
    derivatives of $|v_q|$ are $g$, $p p^\top/|v_q|$ (the 2-D projector
    $I - NN^\top = N^\perp N^{\perp\top}$) and
    $-(p_j p_k g_l + p_j p_l g_k + p_k p_l g_j)/|v_q|^2$. A node with $v_q = 0$
    contributes zero (only the vertex nodes can be at rest; `support_friction` does
    the same).
    """
    qx, qy = nodes[:, 0], nodes[:, 1]
    yx = velocity[0] - omega * qy
    yy = velocity[1] + omega * qx
    speed2 = yx * yx + yy * yy
    moving = speed2 > 0.0
    # Double-where: rsqrt(0) = inf would make 0 * inf = NaN at a node at rest.
    inv = jnp.where(moving, lax.rsqrt(jnp.where(moving, speed2, 1.0)), 0.0)
    nx, ny = yx * inv, yy * inv
    g = jnp.stack([nx, ny, qx * ny - qy * nx], axis=-1)  # (m, 3)
    p = jnp.stack([-ny, nx, qx * nx + qy * ny], axis=-1)
    # Sums over the nodes as products and sums (fused reductions on XLA's CPU backend;
    # einsum would be several small matrix products).
    w1, w2 = (weights * inv)[:, None, None], (weights * inv * inv)[:, None, None, None]
    value = jnp.sum(weights[:, None] * g, axis=0)
    jac = jnp.sum(w1 * p[:, :, None] * p[:, None, :], axis=0)
    m = jnp.sum(w2 * p[:, :, None, None] * p[:, None, :, None] * g[:, None, None, :], axis=0)
    hess = -(m + jnp.transpose(m, (0, 2, 1)) + jnp.transpose(m, (2, 0, 1)))  # m sym. in (j, k)
    return value, jac, hess


def support_friction_jet(polygon: Polygon, velocity, omega, mu, gravity=981.0, pressure=0.0):
    r"""`pushjax.support_friction` and its first two derivatives, body frame.

    **Arguments** (as `support_friction`, body frame of the polygon):

    - `polygon`: the `pushjax.Polygon`.
    - `velocity`: `(2,)` centroid velocity, cm/s.
    - `omega`: angular velocity, rad/s (counter-clockwise positive).
    - `mu`: support friction coefficient μ.
    - `gravity`: g, cm/s² (default 981).
    - `pressure`: support pressure β in [0, 1] (default 0, uniform), as
      `support_friction`.

    **Returns** `(value, jacobian, hessian)` of `y = (v_x, v_y, ω) -> (F_x, F_y, τ)`,
    shapes `(3,)`, `(3, 3)`, `(3, 3, 3)`
    (`hessian[o, j, k]` $= \partial^2 F_o/\partial y_j\partial y_k$), per unit mass:
    force in cm/s², torque in cm²/s², derivatives per unit of $y$ (cm/s or rad/s).
    Same branches and guards as `support_friction` (exact, not approximate, at the
    point), and zero at rest.
    """
    velocity = jnp.asarray(velocity, dtype=float)
    omega = jnp.asarray(omega, dtype=float)
    speed2 = jnp.sum(velocity**2)
    at_rest = (speed2 == 0.0) & (omega == 0.0)
    far = (speed2 > (FAR_FIELD_RATIO * polygon.circumradius * omega) ** 2) & ~at_rest
    # Double-where, as in support_friction: the closed form divides by ω (NaN at ω = 0)
    # and the expansion by |v|; under vmap both branches run, so each sees inputs where
    # it is finite. The guards sit inside the branches: one sample runs only its own.
    value, jac, hess = lax.cond(
        far,
        lambda: _far_jet(
            polygon, jnp.where(far, velocity, jnp.array([1.0, 0.0])), jnp.where(far, omega, 0.0)
        ),
        lambda: _closed_jet(
            polygon, jnp.where(far | at_rest, 0.0, velocity), jnp.where(far | at_rest, 1.0, omega)
        ),
    )
    scale = jnp.where(at_rest, 0.0, -mu * gravity / polygon.area)
    # The point supports at the vertices (zero at rest: every v_i = 0 there). Mixed as
    # in support_friction, so that β = 0 gives the uniform jet bit for bit (and
    # derivatives in β stay true there: the vertex jet is always computed).
    pressure = jnp.asarray(pressure, dtype=float)
    vertices = polygon.ccw_vertices
    point = _node_jet(vertices, jnp.ones(vertices.shape[0]), velocity, omega)
    point_scale = -pressure * mu * gravity / polygon.num_edges
    uniform = 1.0 - pressure
    return tuple(
        uniform * (scale * u) + point_scale * p
        for u, p in zip((value, jac, hess), point, strict=True)
    )


class FrictionJet(NamedTuple):
    r"""Second-order Taylor model of `pushjax.contact_friction` at `centre`.

    `centre` is $z_0 = (v_T, v_n, \omega)$; `value`, `jacobian` and `hessian` are
    $(F_T, F_n, \tau)$ and its first and second derivatives with respect to $z$ there.
    Call it with `contact_friction`'s signature, `jet(system, u, omega, v_T, v_n)`, to
    pass it as the `friction=` argument of the vector fields
    (`pushjax.sliding_vector_field` and the others); it returns $(F_T, F_n, \tau)$ of
    the quadratic model (cm/s², cm²/s²).

    - `centre`: `(3,)` $z_0 = (v_T, v_n, \omega)$ (cm/s, cm/s, rad/s).
    - `value`: `(3,)` $(F_T, F_n, \tau)$ at $z_0$.
    - `jacobian`: `(3, 3)`, $\partial(F_T, F_n, \tau)/\partial z$ at $z_0$.
    - `hessian`: `(3, 3, 3)`, the second derivatives, `hessian[o, j, k]`.
    """

    centre: Array
    value: Array
    jacobian: Array
    hessian: Array

    def __call__(self, system, u, omega, v_T, v_n):
        del system, u
        model = _quadratic(self.value, self.jacobian, self.hessian, self.centre)
        out = model(jnp.stack([v_T, v_n, omega]))
        return out[0], out[1], out[2]


def friction_jet(system: PushSystem, v_T, v_n, omega) -> FrictionJet:
    r"""The `FrictionJet` of `pushjax.contact_friction` at $(v_T, v_n, \omega)$.

    **Arguments**

    - `system`: the `pushjax.PushSystem` (polygon, contact edge, μ, g).
    - `v_T`, `v_n`: the centroid velocity along $T$ and $n$, cm/s.
    - `omega`: angular velocity, rad/s.

    **Returns** a `FrictionJet`: value, Jacobian and Hessian of $(F_T, F_n, \tau)$ in
    $z = (v_T, v_n, \omega)$, exact at the point.

    Contact-frame maps (see `contact_friction`): body velocity
    $v_b = -v_T\,t_b + v_n\,n_b$, and $F_T = -F_b\cdot t_b$, $F_n = F_b\cdot n_b$.
    """
    t_b, n_b = system.edge_tangent, system.edge_normal
    # y = L z with z = (v_T, v_n, ω); output = P (F_x, F_y, τ).
    lin_in = jnp.array(
        [[-t_b[0], n_b[0], 0.0], [-t_b[1], n_b[1], 0.0], [0.0, 0.0, 1.0]], dtype=float
    )
    lin_out = jnp.array(
        [[-t_b[0], -t_b[1], 0.0], [n_b[0], n_b[1], 0.0], [0.0, 0.0, 1.0]], dtype=float
    )
    z = jnp.stack([jnp.asarray(v_T, float), jnp.asarray(v_n, float), jnp.asarray(omega, float)])
    y = jnp.sum(lin_in * z[None, :], axis=1)
    value, jac, hess = support_friction_jet(
        system.polygon, y[:2], y[2], system.support_mu, system.gravity, system.support_pressure
    )
    # The congruences P value, P J L and P H[L ·, L ·] as products and sums (one fused
    # reduction each on XLA's CPU backend, where `@`/einsum are several small kernels).
    p4 = lin_out[:, :, None, None]
    return FrictionJet(
        centre=z,
        value=jnp.sum(lin_out * value[None, :], axis=1),
        jacobian=jnp.sum(p4 * jac[None, :, :, None] * lin_in[None, None], axis=(1, 2)),
        hessian=jnp.sum(
            p4[..., None, None]
            * hess[None, :, :, None, :, None]
            * lin_in[None, None, :, :, None, None]
            * lin_in[None, None, None, None],
            axis=(1, 2, 4),
        ),
    )
