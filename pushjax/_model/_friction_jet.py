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

- near field (instantaneous centre within `FAR_FIELD_RATIO` circumradii): forward
  differentiation of the exact closed forms $G(c)$, $H(c)$ in the centre $c$, then the
  chain rule through $c = Jv/\omega$ (see `_closed_jet`);
- far field: `support_friction`'s own moment expansion, whose derivatives in
  $P = i\omega R/V$ are bilinear forms of the power vectors (see `_far_jet`), then the
  chain rule through $P(v, \omega)$ and $\hat V(v)$;
- at rest: zero, as `support_friction` (zero value and derivatives);
- the point supports of a support pressure $\beta > 0$ (`PushSystem.support_pressure`):
  per-node formulas differentiated by hand (`_node_jet`), with the vertices as nodes
  and unit weights (the vertex term is the gradient of $\sum_i |v_i|$); a vertex with
  $v_i = 0$ contributes zero, as in `support_friction`. The jet is exact wherever
  every $v_i \ne 0$ (there the vertex term is smooth).

The branch is a `lax.cond`: one branch runs for a single sample; under `vmap` with a
batched predicate XLA evaluates both and selects, as `support_friction` does.
The two branches agree to ~1e-13 at the switch (`pushjax._friction` docs).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from .._types import Array
from ._friction import _COEFFICIENTS, FAR_FIELD_RATIO, _g_and_h, _powers
from ._geometry import MOMENT_ORDER, Polygon
from ._system import PushSystem

__all__ = ["FrictionJet", "friction_jet", "support_friction_jet"]


def _value_jacobian_hessian(fn, x):
    """`fn(x)`, `∂fn/∂x` and `∂²fn/∂x²` in one nested forward pass."""

    def with_value(x):
        value = fn(x)  # traced once, returned as output and as aux
        return value, value

    def with_jacobian(x):
        jac, value = jax.jacfwd(with_value, has_aux=True)(x)
        return jac, (jac, value)

    hess, (jac, value) = jax.jacfwd(with_jacobian, has_aux=True)(x)
    return value, jac, hess


def _quadratic(value, jac, hess, centre):
    """The map `x -> value + jac δ + ½ hess[δ, δ]`, `δ = x - centre`."""

    def model(x):
        d = x - centre
        return value + jac @ d + 0.5 * jnp.einsum("ojk,j,k->o", hess, d, d)

    return model


def _closed_jet(polygon: Polygon, velocity: Array, omega: Array):
    r"""Value, Jacobian, Hessian of `(∫v̂ dA, ∫q×v̂ dA)` from the closed form (ω ≠ 0).

    With $c = Jv/\omega$: $\int\hat v = \operatorname{sign}\omega\,J G(c)$ and
    $\int q\times\hat v = \operatorname{sign}\omega\,(H(c) + c\cdot G(c))$. The exact
    $(G, H)$ are differentiated in the two coordinates of $c$ only (a smaller program
    than differentiating in $(v, \omega)$ through the division), and the chain rule
    through $c(v, \omega)$ is taken on their quadratic model, which is exact to
    second order.
    """

    def gh(c):
        g, h = _g_and_h(polygon.ccw_vertices, c)
        return jnp.concatenate([g, h[None]])

    c0 = jnp.stack([-velocity[1], velocity[0]]) / omega
    model = _quadratic(*_value_jacobian_hessian(gh, c0), c0)
    sign = jnp.sign(omega)

    def integrals(y):
        c = jnp.stack([-y[1], y[0]]) / y[2]
        m = model(c)
        g, h = m[:2], m[2]
        return sign * jnp.stack([-g[1], g[0], h + jnp.dot(c, g)])

    return _value_jacobian_hessian(integrals, jnp.concatenate([velocity, omega[None]]))


def _far_jet(polygon: Polygon, velocity: Array, omega: Array):
    r"""Value, Jacobian, Hessian of the far-field moment expansion (`support_friction`'s
        own far field, `pushjax._friction._integrals_far_field`).

        The expansion is $\int\hat v\,dA = A\,\hat V S_1(P)$ and
        $\int q	imes\hat v\,dA = A R\,\operatorname{Im}(\hat V S_2(P))$ (complex notation,
        $V = v_x + i v_y$, $P = i\omega R/V$), with $S_j = p^	op M_j\,ar p$,
        $p = (P^k)_{k \le N}$. The derivatives of $S_j$ in $(P, ar P)$ to second order
        are the bilinear forms $q_a^	op M_j\,ar q_b$, $a + b \le 2$, of
        $q_0 = p$, $q_1 = (kP^{k-1})$, $q_2 = (k(k-1)P^{k-2})$: one small matrix product.
        In real coordinates $P = a + ib$ ($\partial_a = \partial_P + \partial_{ar P}$,
        $\partial_b = i(\partial_P - \partial_{ar P})$) they give $S_j$'s exact quadratic
        model at $P_0$, and the chain rule through $P(v, \omega)$ and $\hat V(v)$ is taken
        on that model by nested forward differentiation (as `_closed_jet` does through
        $c$): exact to second order at the point. Smooth wherever $v
    e 0$, $\omega = 0$
        included.
    """
    n = MOMENT_ORDER + 1
    radius = polygon.circumradius
    y0 = jnp.concatenate([velocity, omega[None]])

    def p_of(y):
        k = y[2] * radius / (y[0] * y[0] + y[1] * y[1])
        return k * y[1], k * y[0]  # P = a + ib = (ωR/|V|²)(v_y + i v_x)

    a0, b0 = p_of(y0)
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

    def quadratic(c, da, db):
        return (
            c[0]
            + c[1] * da
            + c[2] * db
            + 0.5 * (c[3] * da * da + 2.0 * c[4] * da * db + c[5] * db * db)
        )

    def integrals(y):
        a, b = p_of(y)
        da, db = a - a0, b - b0
        inv = jax.lax.rsqrt(y[0] * y[0] + y[1] * y[1])
        hx, hy = y[0] * inv, y[1] * inv  # V̂
        lr, li = quadratic(lin_re, da, db), quadratic(lin_im, da, db)
        ar, ai = quadratic(ang_re, da, db), quadratic(ang_im, da, db)
        return jnp.stack(
            [
                area * (hx * lr - hy * li),
                area * (hx * li + hy * lr),
                area * radius * (hx * ai + hy * ar),
            ]
        )

    return _value_jacobian_hessian(integrals, y0)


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
    value = weights @ g
    jac = jnp.einsum("i,ij,ik->jk", weights * inv, p, p)
    m = jnp.einsum("i,ij,ik,il->jkl", weights * inv * inv, p, p, g)  # symmetric in (j, k)
    hess = -(m + jnp.transpose(m, (0, 2, 1)) + jnp.transpose(m, (2, 0, 1)))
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
    # and the quadrature normalises v_q (NaN where it vanishes); under vmap both
    # branches run, so each sees inputs where it is finite.
    v_near = jnp.where(far | at_rest, 0.0, velocity)
    w_near = jnp.where(far | at_rest, 1.0, omega)
    v_far = jnp.where(far, velocity, jnp.array([1.0, 0.0]))
    w_far = jnp.where(far, omega, 0.0)
    value, jac, hess = lax.cond(
        far,
        lambda: _far_jet(polygon, v_far, w_far),
        lambda: _closed_jet(polygon, v_near, w_near),
    )
    scale = jnp.where(at_rest, 0.0, -mu * gravity / polygon.area)
    # The point supports at the vertices (zero at rest: every v_i = 0 there). Mixed as
    # in support_friction, so that β = 0 gives the uniform jet bit for bit.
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
    y = lin_in @ z
    value, jac, hess = support_friction_jet(
        system.polygon, y[:2], y[2], system.support_mu, system.gravity, system.support_pressure
    )
    return FrictionJet(
        centre=z,
        value=lin_out @ value,
        jacobian=lin_out @ jac @ lin_in,
        hessian=jnp.einsum("po,ojk,ja,kb->pab", lin_out, hess, lin_in, lin_in),
    )
