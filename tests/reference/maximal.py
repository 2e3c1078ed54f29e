r"""An independent maximal-coordinate simulation of the disk–polygon push.

This is the second formulation that `tests/test_maximal_coordinates.py` checks
pushjax's reduced contact dynamics against. It shares no code with `pushjax`: the
geometry, the support friction, the contact forces and the integrator are all its
own.

**Coordinates.** The object is a free planar rigid body with generalised coordinates
$q = (x, y, \theta)$ in the world frame: its centroid $p_c = (x, y)$ and the rotation
$\theta$ taking the vertices as given (about their centroid) to the world, so a
vertex $V$ sits at $p_c + R(\theta)(V - \bar V)$. Mass is 1 and the moment of inertia
$\rho^2$, so $M = \operatorname{diag}(1, 1, \rho^2)$ and every force is per unit mass
(cm/s²). The finger centre $p_F(t)$ follows the prescribed push in closed form
(piecewise-constant acceleration); the finger never rotates. Units: cm, s, g = 981.

**Contact constraints.** With $\hat n = R(\theta) n_b$ (the edge's inward normal in
the world, pointing from the finger into the object) and $\hat T = J\hat n$:

- *Normal (holonomic):* the finger centre is at distance $r$ from the edge's line,

  $$C(q, t) = -\bigl(p_F(t) - p_c - R(\theta)\,(V_k - \bar V)\bigr)\cdot\hat n - r = 0.$$

  Its Jacobian $\partial C/\partial q$ and all second-derivative terms come from
  `jax.grad` / `jax.hessian` of $C$ with respect to $z = (q, t)$:
  $\ddot C = C_q\,\ddot q + \dot z^\top \nabla_z^2 C\,\dot z$ with $\dot z = (\dot q, 1)$.
- *No slip (velocity level, used for rolling):* the velocity of the object's material
  point at the contact $p_k = p_F + r\hat n$ equals the finger's along $\hat T$,

  $$g(q, \dot q, t) = \bigl(v + \omega J (p_k - p_c) - \dot p_F(t)\bigr)\cdot\hat T = 0.$$

  It is linear in $\dot q$: its row $\partial g/\partial\dot q$ comes from
  `jax.jacfwd`, and $\dot g - (\partial g/\partial\dot q)\,\ddot q$ from `jax.jvp`
  along $(\dot q, 1)$ in $(q, t)$. (It happens to be integrable, but the reference
  does not rely on that.) The same $g$ is the slip velocity used for sliding.

**Index-1 solve.** $M\ddot q = F_{ext} + W\lambda$ with $A\ddot q = b$, where $A$
stacks the constraint rows, $b$ their bias terms with Baumgarte stabilisation
($\ddot C + 2\alpha\dot C + \alpha^2 C = 0$, $\dot g + \alpha g = 0$), and $W$ the
force directions. Frictionless: $A = W^\top = C_q$. Rolling: both rows, $W = A^\top$.
Sliding: only the normal row, and the friction force rides on the normal multiplier,
$W = C_q^\top - \sigma\mu_c\,(\partial g/\partial\dot q)^\top$, $\sigma = \operatorname{sign} g$
(Coulomb friction at the cone edge, opposing the slip). The multipliers are the
contact force on the object: $f_n = \lambda_1$ along $\hat n$ ($|\partial C/\partial p_c| = 1$)
and $f_t$ along $\hat T$, applied at $p_k$.

**Support friction** is dense quadrature of the definition,
$F = -(\mu g/A)\int_B \hat v_q\,dA$, $\tau = -(\mu g/A)\int_B (q - p_c)\times\hat v_q\,dA$
with $v_q = v + \omega J(q - p_c)$, see `SupportFriction`.

**Integration.** `scipy.integrate.solve_ivp` (DOP853), one solve per segment of
constant finger acceleration, with terminal events for the contact reaching an end
of the edge, separation ($f_n = 0$) and, when sliding, the slip reaching zero. No
mode switching: a scenario is simulated in the one mode its `contact_mu` names.
`simulate_maximal_switching` drives the same equations through stick ↔ slip
switches, deciding each mode from the reference's own multipliers.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from scipy.integrate import solve_ivp

# The reference is float64 throughout, whether or not pushjax was imported first.
jax.config.update("jax_enable_x64", True)

__all__ = [
    "Body",
    "MaximalResult",
    "SupportFriction",
    "body_geometry",
    "contact_pose",
    "initial_velocity",
    "simulate_maximal",
    "simulate_maximal_switching",
    "Switch",
    "SwitchingResult",
]


def _cross(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _perp(v):
    """`J v`, the +90° rotation."""
    return np.stack([-v[..., 1], v[..., 0]], axis=-1)


def _rotation(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


# ---------------------------------------------------------------------------------
# Geometry (shoelace formulas, computed here rather than taken from pushjax.Polygon)
# ---------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Body:
    """Polygon and contact-edge geometry in the body frame (centroid at the origin).

    `vertices` are as given (shifted to the centroid), `ccw` the same ordered
    counter-clockwise. `t_b` is the edge's ccw tangent, `n_b = J t_b` its inward
    normal, `d` the centroid's distance to its line, `edge_point` the body-frame
    position of `vertices[edge]`, and `u_lo < u_hi` the range of `u = p·t_b` on it.
    """

    vertices: np.ndarray
    ccw: np.ndarray
    centroid: np.ndarray
    area: float
    rho: float
    t_b: np.ndarray
    n_b: np.ndarray
    d: float
    edge_point: np.ndarray
    u_lo: float
    u_hi: float
    circumradius: float


def body_geometry(vertices, edge: int) -> Body:
    """Area, centroid, radius of gyration and edge frame of a simple polygon."""
    v = np.asarray(vertices, dtype=float)
    w = np.roll(v, -1, axis=0)
    cr = _cross(v, w)
    area_signed = 0.5 * cr.sum()
    centroid = ((v + w) * cr[:, None]).sum(axis=0) / (6.0 * area_signed)
    vb = v - centroid
    wb = np.roll(vb, -1, axis=0)
    crb = _cross(vb, wb)
    # Polar second moment of area about the centroid: sum over edges of
    # (a×b)(|a|² + a·b + |b|²)/12, signed like the area.
    izz = (crb * ((vb**2).sum(1) + (vb * wb).sum(1) + (wb**2).sum(1))).sum() / 12.0
    orientation = np.sign(area_signed)
    a, b = vb[edge], vb[(edge + 1) % len(vb)]
    t_b = orientation * (b - a) / np.linalg.norm(b - a)
    n_b = _perp(t_b)
    u_ends = sorted([float(a @ t_b), float(b @ t_b)])
    return Body(
        vertices=vb,
        ccw=vb if orientation > 0 else vb[::-1].copy(),
        centroid=centroid,
        area=float(abs(area_signed)),
        rho=float(np.sqrt(izz / area_signed)),
        t_b=t_b,
        n_b=n_b,
        d=float(-a @ n_b),
        edge_point=a,
        u_lo=u_ends[0],
        u_hi=u_ends[1],
        circumradius=float(np.linalg.norm(vb, axis=1).max()),
    )


def contact_pose(body: Body, finger_radius, p_F, contact, normal_angle):
    """World pose `(p_c, theta)` with the finger at `p_F` touching the edge at `u = contact`.

    The object is turned so that its inward edge normal points along
    `(cos normal_angle, sin normal_angle)`, and placed so that its edge point
    `-d n_b + u t_b` coincides with the finger's surface point `p_F + r n`.
    """
    theta = normal_angle - np.arctan2(body.n_b[1], body.n_b[0])
    rot = _rotation(theta)
    n = rot @ body.n_b
    p_k = np.asarray(p_F, dtype=float) + finger_radius * n
    p_c = p_k - rot @ (-body.d * body.n_b + contact * body.t_b)
    return p_c, float(theta)


def initial_velocity(body: Body, finger_radius, p_F, v_F, contact, normal_angle, omega, slip):
    """Centroid velocity keeping the contact closed, with tangential slip `slip`.

    The object's material point at the contact moves with the finger along `n̂`
    (no penetration or separation) and `slip` faster along `T̂ = J n̂`:
    `v = v_F - ω J(p_k - p_c) + slip T̂`.
    """
    p_c, theta = contact_pose(body, finger_radius, p_F, contact, normal_angle)
    n = _rotation(theta) @ body.n_b
    p_k = np.asarray(p_F, dtype=float) + finger_radius * n
    return np.asarray(v_F, dtype=float) - omega * _perp(p_k - p_c) + slip * _perp(n)


# ---------------------------------------------------------------------------------
# Support friction by quadrature
# ---------------------------------------------------------------------------------

_NS = 4  # radial Gauss points of the fan from c (the exact integrand is quadratic in s)
_NXI = 64  # angular Gauss points of the fan from c
_NFAR = 24  # Gauss points per direction of the fan from the centroid
_FAR = 3.0  # use the centroid fan when |c - p_c| exceeds this many circumradii


def _gauss01(n):
    x, w = np.polynomial.legendre.leggauss(n)
    return 0.5 * (x + 1.0), 0.5 * w


_S, _WS = _gauss01(_NS)
_XI, _WXI = np.polynomial.legendre.leggauss(_NXI)
_SF, _WF = _gauss01(_NFAR)


def _fan_about_centre(ccw, c):
    """Nodes and signed weights of a rule on the fan of triangles `(c, a, b)`.

    Each triangle is parametrised as `q = c + s (f + τ t)` for `s ∈ [0, 1]` (the
    collapsed/Duffy map, whose Jacobian `s (f×t)` cancels the point singularity of
    `v̂` at `c`), where `t` is the edge direction and `f` the foot of the
    perpendicular from `c` to the edge's line. Along the edge, `τ = |f| sinh ξ` (the
    sinh transformation) grades the nodes towards the foot, so the rule stays
    accurate when `c` is close to an edge's line (`|f| ≪` edge length).
    """
    a = ccw - c
    b = np.roll(ccw, -1, axis=0) - c
    length = np.linalg.norm(b - a, axis=1)
    t = (b - a) / length[:, None]
    tau_a, tau_b = (a * t).sum(1), (b * t).sum(1)
    f = a - tau_a[:, None] * t
    kappa = _cross(f, t)  # signed height of the triangle (c, a, b)
    hgt = np.abs(kappa)
    # An edge whose line passes through c spans a triangle of zero area.
    live = hgt > 1e-13 * length
    hs = np.where(live, hgt, 1.0)
    xi_a, xi_b = np.arcsinh(tau_a / hs), np.arcsinh(tau_b / hs)
    half = 0.5 * (xi_b - xi_a)
    xi = 0.5 * (xi_a + xi_b)[:, None] + half[:, None] * _XI[None, :]  # (E, NXI)
    tau = hs[:, None] * np.sinh(xi)
    dtau = hs[:, None] * np.cosh(xi) * half[:, None] * _WXI[None, :]
    w_edge = f[:, None, :] + tau[..., None] * t[:, None, :]  # (E, NXI, 2)
    pts = c + _S[None, None, :, None] * w_edge[:, :, None, :]  # (E, NXI, NS, 2)
    wts = (np.where(live, kappa, 0.0)[:, None, None] * dtau[..., None]) * (_S * _WS)[None, None]
    return pts.reshape(-1, 2), wts.reshape(-1)


def _fan_about_point(ccw, o):
    """Collapsed Gauss rule on the fan of triangles `(o, a, b)` (integrand smooth)."""
    a = ccw - o
    b = np.roll(ccw, -1, axis=0) - o
    s, t = np.meshgrid(_SF, _SF, indexing="ij")
    w2 = np.outer(_WF, _WF) * s
    edge = (1 - t)[None, ..., None] * a[:, None, None, :] + t[None, ..., None] * b[:, None, None]
    pts = o + s[None, ..., None] * edge
    wts = _cross(a, b)[:, None, None] * w2[None]
    return pts.reshape(-1, 2), wts.reshape(-1)


class SupportFriction:
    r"""Support friction of one polygon by quadrature of its definition, per unit mass.

    `SupportFriction(ccw)(v, omega, mu, gravity)` returns `(F, τ)` for the polygon
    with counter-clockwise body-frame vertices `ccw` (centroid at the origin), centroid
    velocity `v` and angular velocity `omega`, all in that frame. At each node $q$ the
    integrand is evaluated from scratch, $v_q = v + \omega J q$, $\hat v_q = v_q/|v_q|$,
    and summed with the rule's weights $w$:
    $F = -(\mu g/A)\sum w\,\hat v_q$, $\tau = -(\mu g/A)\sum w\,q\times\hat v_q$.

    The fan is centred at the instantaneous centre $c = Jv/\omega$ (where $\hat v_q$ is
    singular) when $c$ is within `_FAR` circumradii, and at the centroid otherwise,
    including $\omega = 0$ (that rule is fixed, so it is built once). At rest
    ($v = 0$, $\omega = 0$) the friction is set-valued; this returns zero.

    `pressure` β puts that fraction of the weight on equal point supports at the $n$
    vertices: the quadrature is scaled by $1 - \beta$ and each vertex $V$ adds
    $-(\beta\mu g/n)\,\hat v_V$ and its moment $V\times(\cdot)$, summed in a plain loop
    (a vertex at rest adds nothing).
    """

    def __init__(self, ccw, pressure=0.0):
        self.ccw = np.asarray(ccw, dtype=float)
        self.pressure = float(pressure)
        self.area = 0.5 * _cross(self.ccw, np.roll(self.ccw, -1, axis=0)).sum()
        self.radius = np.sqrt((self.ccw**2).sum(1)).max()
        self.far_nodes, self.far_weights = _fan_about_point(self.ccw, np.zeros(2))

    def __call__(self, v, omega, mu, gravity=981.0):
        v = np.asarray(v, dtype=float)
        omega = float(omega)
        if omega == 0.0 and not v.any():
            return np.zeros(2), 0.0
        if omega != 0.0 and np.hypot(*v) < _FAR * self.radius * abs(omega):
            pts, wts = _fan_about_centre(self.ccw, _perp(v) / omega)
        else:
            pts, wts = self.far_nodes, self.far_weights
        vq = v + omega * _perp(pts)
        speed = np.sqrt((vq**2).sum(1))
        vhat = vq / np.where(speed > 0, speed, 1.0)[:, None]
        scale = -(1.0 - self.pressure) * mu * gravity / self.area
        force, torque = scale * (wts @ vhat), float(scale * (wts @ _cross(pts, vhat)))
        point = -self.pressure * mu * gravity / len(self.ccw)
        for corner in self.ccw:
            v_corner = v + omega * _perp(corner)
            speed = np.hypot(*v_corner)
            if speed > 0.0:
                force = force + point * v_corner / speed
                torque += point * float(_cross(corner, v_corner)) / speed
        return force, torque


# ---------------------------------------------------------------------------------
# Constraints, differentiated by JAX
# ---------------------------------------------------------------------------------


def _jrot(theta):
    c, s = jnp.cos(theta), jnp.sin(theta)
    return jnp.array([[c, -s], [s, c]])


def _jperp(v):
    return jnp.array([-v[1], v[0]])


def _finger_position(t, seg):
    """`p_F(t)` on a segment of constant acceleration, `seg = (p0, v0, a, t0)` flat."""
    p0, v0, a, t0 = seg[0:2], seg[2:4], seg[4:6], seg[6]
    dt = t - t0
    return p0 + v0 * dt + 0.5 * a * dt**2


def _normal_gap(q, t, seg, geo):
    """`C(q, t)`: signed distance of the finger centre outside the edge line, minus r."""
    edge_point, n_b, r = geo[0:2], geo[2:4], geo[4]
    rot = _jrot(q[2])
    rel = _finger_position(t, seg) - q[:2] - rot @ edge_point
    return -jnp.dot(rel, rot @ n_b) - r


def _slip(q, qd, t, seg, geo):
    """`g(q, q̇, t)`: tangential velocity of the object's contact point over the finger's."""
    n_b, r = geo[2:4], geo[4]
    n = _jrot(q[2]) @ n_b
    p_F, v_F = jax.jvp(lambda s: _finger_position(s, seg), (t,), (jnp.ones_like(t),))
    p_k = p_F + r * n
    v_point = qd[:2] + qd[2] * _jperp(p_k - q[:2])
    return jnp.dot(v_point - v_F, _jperp(n))


@jax.jit
def _constraint_terms(args):
    """Rows and Baumgarte-stabilised right-hand sides of both contact constraints.

    `args = (q, q̇, t, seg, geo, α)` flattened (one array in and one out keeps the
    per-call overhead small); returns `(C_q, b_C, g_q̇, b_g, C, g)` flattened.
    """
    q, qd, t, seg, geo, alpha = args[0:3], args[3:6], args[6], args[7:14], args[14:19], args[19]
    z = jnp.concatenate([q, t[None]])
    zd = jnp.concatenate([qd, jnp.ones(1)])

    def gap(z):
        return _normal_gap(z[:3], z[3], seg, geo)

    c = gap(z)
    grad = jax.grad(gap)(z)
    hess = jax.hessian(gap)(z)
    c_dot = grad @ zd
    rhs_n = -(zd @ hess @ zd) - 2.0 * alpha * c_dot - alpha**2 * c

    g = _slip(q, qd, t, seg, geo)
    row_t = jax.jacfwd(_slip, argnums=1)(q, qd, t, seg, geo)
    # ġ without its q̈ term: the derivative along (q̇, 1) in (q, t) at fixed q̇.
    _, g_dot_rest = jax.jvp(lambda q_, t_: _slip(q_, qd, t_, seg, geo), (q, t), (qd, 1.0))
    rhs_t = -g_dot_rest - alpha * g
    return jnp.concatenate([grad[:3], rhs_n[None], row_t, rhs_t[None], c[None], g[None]])


# ---------------------------------------------------------------------------------
# Simulation
# ---------------------------------------------------------------------------------


@dataclasses.dataclass
class MaximalResult:
    """Reference trajectory at the requested times (arrays of shape `(N,)`).

    `u` is the contact's edge coordinate recomputed from the world poses,
    `(p_F - p_c)·R(θ) t_b`; `f_n`, `f_t` the contact-force multipliers per unit mass
    (along `n̂` and `T̂`); `slip` the no-slip function `g`; `gap` the normal
    constraint `C`. Samples after `end_time` are NaN. `event` names what ended the
    simulation (`None`, `"edge_lo"`, `"edge_hi"`, `"separation"`, `"stick"`).
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    omega: np.ndarray
    u: np.ndarray
    f_n: np.ndarray
    f_t: np.ndarray
    slip: np.ndarray
    gap: np.ndarray
    end_time: float
    event: str | None


class _Model:
    """Right-hand side of the maximal-coordinate equations in one contact mode."""

    def __init__(self, body, radius, support_mu, contact_mu, gravity, mode, alpha, pressure=0.0):
        self.body = body
        self.support_mu = float(support_mu)
        self.contact_mu = float(contact_mu)
        self.gravity = float(gravity)
        self.mode = mode
        self.friction = SupportFriction(body.ccw, pressure)
        self.inv_mass = 1.0 / np.array([1.0, 1.0, body.rho**2])
        self.params = np.concatenate([body.edge_point, body.n_b, [radius], [alpha]])
        self._cache = {}

    def forces(self, t, y, seg):
        """`(q̈, f_n, f_t, slip, gap)` at state `y = (q, q̇)` on segment `seg`."""
        key = (float(t), y.tobytes(), seg.tobytes())
        if key not in self._cache:
            if len(self._cache) > 8:
                self._cache.clear()
            self._cache[key] = self._forces(float(t), y, seg)
        return self._cache[key]

    def _forces(self, t, y, seg):
        q, qd = y[:3], y[3:]
        # Support friction in the body frame, rotated to the world.
        rot = _rotation(q[2])
        force, torque = self.friction(rot.T @ qd[:2], qd[2], self.support_mu, self.gravity)
        f_ext = np.array([*(rot @ force), torque])
        out = np.asarray(_constraint_terms(np.concatenate([y, [t], seg, self.params])))
        row_n, rhs_n, row_t, rhs_t, gap, slip = out[0:3], out[3], out[4:7], out[7], out[8], out[9]
        if self.mode == "rolling":
            rows = dirs = np.stack([row_n, row_t])
            rhs = np.array([rhs_n, rhs_t])
        elif self.mode == "sliding":
            # Coulomb friction at the edge of the cone rides on the normal multiplier.
            rows, rhs = row_n[None], np.array([rhs_n])
            dirs = (row_n - np.sign(slip) * self.contact_mu * row_t)[None]
        else:
            rows, rhs, dirs = row_n[None], np.array([rhs_n]), row_n[None]
        lam = np.linalg.solve((rows * self.inv_mass) @ dirs.T, rhs - (rows * self.inv_mass) @ f_ext)
        qdd = self.inv_mass * (f_ext + dirs.T @ lam)
        if self.mode == "rolling":
            f_t = lam[1]
        elif self.mode == "sliding":
            f_t = -np.sign(slip) * self.contact_mu * lam[0]
        else:
            f_t = 0.0
        return qdd, float(lam[0]), float(f_t), float(slip), float(gap)

    def edge_coordinate(self, t, y, seg):
        """`u = (p_F - p_c)·R(θ) t_b`, the contact's edge coordinate from the world pose."""
        p_F = seg[0:2] + seg[2:4] * (t - seg[6]) + 0.5 * seg[4:6] * (t - seg[6]) ** 2
        return float((p_F - y[:2]) @ (_rotation(y[2]) @ self.body.t_b))


def _segments(position, velocity, accelerations, duration):
    """Constant-acceleration pieces `(t0, t1, p0, v0, a)` covering `[0, duration]`."""
    p, v, t = np.asarray(position, float), np.asarray(velocity, float), 0.0
    pieces = []
    for dur, ax, ay in list(accelerations) + [(np.inf, 0.0, 0.0)]:
        if t >= duration:
            break
        t1 = min(t + dur, duration)
        if t1 > t:
            a = np.array([ax, ay], float)
            pieces.append((t, t1, p.copy(), v.copy(), a))
            dt = t1 - t
            p, v = p + v * dt + 0.5 * a * dt**2, v + a * dt
        t = t1
    return pieces


def simulate_maximal(
    vertices,
    edge,
    finger_radius,
    support_mu,
    contact_mu,
    push_velocity,
    accelerations=(),
    push_position=(0.0, 0.0),
    *,
    contact,
    normal_angle,
    velocity=None,
    omega=0.0,
    slip=0.0,
    t_eval,
    duration,
    gravity=981.0,
    rtol=1e-12,
    atol=1e-12,
    alpha=10.0,
    support_pressure=0.0,
) -> MaximalResult:
    """Simulate the push in maximal coordinates and sample it at `t_eval`.

    The mode is fixed by `contact_mu`: `0` frictionless, `inf` rolling, anything else
    sliding (which needs a nonzero initial slip). The initial pose puts the contact
    at edge coordinate `contact` with the edge normal at `normal_angle`
    (`contact_pose`). The initial velocity is `velocity` (world, must satisfy the
    normal constraint) or, by default, the one with zero normal velocity of the
    contact and tangential slip `slip`: `v = v_F - ω J(p_k - p_c) + slip T̂`.
    `support_pressure` is the β of `SupportFriction` (default 0, uniform).
    """
    body = body_geometry(vertices, edge)
    if contact_mu == 0.0:
        mode = "frictionless"
    elif np.isinf(contact_mu):
        mode = "rolling"
    else:
        mode = "sliding"
    model = _Model(
        body, finger_radius, support_mu, contact_mu, gravity, mode, alpha, support_pressure
    )
    pieces = _segments(push_position, push_velocity, accelerations, duration)

    p_c, theta = contact_pose(body, finger_radius, pieces[0][2], contact, normal_angle)
    if velocity is None:
        velocity = initial_velocity(
            body, finger_radius, push_position, push_velocity, contact, normal_angle, omega, slip
        )
    y = np.concatenate([p_c, [theta], np.asarray(velocity, float), [omega]])

    t_eval = np.asarray(t_eval, dtype=float)
    cols = {k: np.full(t_eval.shape, np.nan) for k in ("x", "y", "theta", "vx", "vy", "omega")}
    cols.update({k: np.full(t_eval.shape, np.nan) for k in ("u", "f_n", "f_t", "slip", "gap")})
    end_time, event = duration, None
    for k, (t0, t1, p0, v0, a) in enumerate(pieces):
        seg = np.concatenate([p0, v0, a, [t0]])

        def rhs(t, y, seg=seg):
            return np.concatenate([y[3:], model.forces(t, y, seg)[0]])

        def edge_lo(t, y, seg=seg):
            return model.edge_coordinate(t, y, seg) - body.u_lo

        def edge_hi(t, y, seg=seg):
            return body.u_hi - model.edge_coordinate(t, y, seg)

        def separation(t, y, seg=seg):
            return model.forces(t, y, seg)[1]

        events = [edge_lo, edge_hi, separation]
        if mode == "sliding":
            sign0 = np.sign(model.forces(t0, y, seg)[3])
            if sign0 == 0:
                raise ValueError("sliding needs a nonzero slip at the start of each segment")

            def stick(t, y, seg=seg, sign0=sign0):
                return sign0 * model.forces(t, y, seg)[3]

            events.append(stick)
        for ev in events:
            ev.terminal = True
            ev.direction = -1.0
        last = k == len(pieces) - 1
        # Samples at a jump belong to the segment that starts there (right-continuous
        # acceleration), except at the very end of the push. The segment's end is
        # always requested too: it is the next segment's initial state. (Asking for
        # these times rather than for `dense_output` builds DOP853's interpolant only
        # on the steps that hold a sample.)
        inside = np.flatnonzero((t_eval >= t0) & ((t_eval <= t1) if last else (t_eval < t1)))
        times = t_eval[inside] if last and t1 in t_eval[inside] else np.append(t_eval[inside], t1)
        sol = solve_ivp(
            rhs,
            (t0, t1),
            y,
            method="DOP853",
            t_eval=times,
            rtol=rtol,
            atol=atol,
            events=events,
        )
        if sol.status < 0:
            raise RuntimeError(f"reference integration failed: {sol.message}")
        for i, ti, yi in zip(inside, sol.t, sol.y.T):
            qdd, f_n, f_t, s_i, gap = model.forces(ti, yi, seg)
            for name, val in zip(("x", "y", "theta", "vx", "vy", "omega"), yi):
                cols[name][i] = val
            cols["u"][i] = model.edge_coordinate(ti, yi, seg)
            cols["f_n"][i], cols["f_t"][i], cols["slip"][i], cols["gap"][i] = f_n, f_t, s_i, gap
        if sol.status == 1:
            hit = [j for j, te in enumerate(sol.t_events) if len(te)]
            end_time = float(sol.t_events[hit[0]][0])
            event = ("edge_lo", "edge_hi", "separation", "stick")[hit[0]]
            break
        y = sol.y[:, -1]
    return MaximalResult(t=t_eval, end_time=end_time, event=event, **cols)


# ---------------------------------------------------------------------------------
# Mode switching: the reference driven piecewise through its own stick/slip decisions
# ---------------------------------------------------------------------------------

ROLLING = "rolling"
SLIDING_POSITIVE = "sliding+"  # slip g > 0, friction -μ_c f_n along T̂
SLIDING_NEGATIVE = "sliding-"


class _FixedSlipModel(_Model):
    """`_Model` in one mode of `ROLLING`, `SLIDING_POSITIVE`, `SLIDING_NEGATIVE`.

    Sliding rides the friction on a *fixed* slip sign σ rather than `sign g`: a piece
    that starts at zero slip (stick → slip, or slip → stick with the rolling force off
    the cone) slides the way the contact force decides, before g has a sign.
    """

    def __init__(self, body, radius, support_mu, contact_mu, gravity, mode, alpha):
        base = ROLLING if mode == ROLLING else "sliding"
        super().__init__(body, radius, support_mu, contact_mu, gravity, base, alpha)
        self.sigma = {ROLLING: 0.0, SLIDING_POSITIVE: 1.0, SLIDING_NEGATIVE: -1.0}[mode]

    def _forces(self, t, y, seg):
        if self.mode == ROLLING:
            return super()._forces(t, y, seg)
        q, qd = y[:3], y[3:]
        rot = _rotation(q[2])
        force, torque = self.friction(rot.T @ qd[:2], qd[2], self.support_mu, self.gravity)
        f_ext = np.array([*(rot @ force), torque])
        out = np.asarray(_constraint_terms(np.concatenate([y, [t], seg, self.params])))
        row_n, rhs_n, row_t, gap, slip = out[0:3], out[3], out[4:7], out[8], out[9]
        direction = row_n - self.sigma * self.contact_mu * row_t
        lam = (rhs_n - (row_n * self.inv_mass) @ f_ext) / ((row_n * self.inv_mass) @ direction)
        qdd = self.inv_mass * (f_ext + direction * lam)
        return qdd, float(lam), float(-self.sigma * self.contact_mu * lam), float(slip), float(gap)


@dataclasses.dataclass
class Switch:
    """A contact-mode switch of the reference at `time`, from `before` to `after`.

    `reason` is `"slip_zero"` (the slip reached 0 while sliding), `"cone"` (the rolling
    force reached the friction cone) or `"jump"` (the rolling force left the cone at a
    jump of the finger acceleration). `rolling_ratio` is `|f_t| / f_n` of the rolling
    multipliers at the switch (with the new acceleration, for a jump): at most `μ_c`
    where the contact rolls on, above it where it slides.
    """

    time: float
    before: str
    after: str
    reason: str
    rolling_ratio: float


@dataclasses.dataclass
class SwitchingResult(MaximalResult):
    """`MaximalResult` plus the mode at each sample and the switches, in time order.

    `state(t)` is the reference state `(x, y, θ, vx, vy, ω)` at any `t` in
    `[0, end_time]`, from the integrator's dense output (for times just either side of
    a switch, it is the mode that holds there).
    """

    mode: np.ndarray
    switches: list
    pieces: list  # (t0, t1, mode, OdeSolution)

    def state(self, t):
        for t0, t1, _, sol in self.pieces:
            if t0 <= t <= t1:
                return sol(t)
        raise ValueError(f"t = {t} is outside the simulated [0, {self.end_time}]")


def _zero_slip_mode(rolling: _FixedSlipModel, t, y, seg):
    """At zero slip: rolling if its multipliers are inside the cone, else slide.

    The slide is the one whose friction, at the cone limit, pushes the way rolling
    needed: `σ = -sign f_t`. Returns `(mode, |f_t| / f_n)`.
    """
    _, f_n, f_t, _, _ = rolling.forces(t, y, seg)
    ratio = abs(f_t) / f_n
    if abs(f_t) <= rolling.contact_mu * f_n:
        return ROLLING, ratio
    return (SLIDING_NEGATIVE if f_t > 0 else SLIDING_POSITIVE), ratio


def simulate_maximal_switching(
    vertices,
    edge,
    finger_radius,
    support_mu,
    contact_mu,
    push_velocity,
    accelerations=(),
    push_position=(0.0, 0.0),
    *,
    contact,
    normal_angle,
    velocity=None,
    omega=0.0,
    slip=0.0,
    t_eval,
    duration,
    gravity=981.0,
    rtol=1e-12,
    atol=1e-12,
    alpha=10.0,
    slip_tol=1e-9,
    max_switches=16,
) -> SwitchingResult:
    """`simulate_maximal` with finite contact friction `contact_mu`, switching modes.

    The reference decides every mode from its own multipliers:

    - at the start, sliding with the sign of the slip g if `|g| > slip_tol`, else the
      zero-slip rule below;
    - rolling ends when `|f_t|` of its multipliers reaches `μ_c f_n` (event
      `±f_t - μ_c f_n = 0`); it continues sliding with `σ = -sign f_t`;
    - sliding with slip sign σ ends when `σ g` reaches 0; at that state the rolling
      multipliers are computed, and the contact rolls if `|f_t| ≤ μ_c f_n`, else slides
      with `σ = -sign f_t` (the other way);
    - at each jump of the finger acceleration, rolling is checked again against the new
      acceleration, and slides (as above) if its force is off the cone.

    Leaving the edge and separation end the simulation as in `simulate_maximal`. Each
    piece of constant mode and acceleration is one DOP853 solve with dense output.
    """
    mu = float(contact_mu)
    if not (np.isfinite(mu) and mu > 0):
        raise ValueError("simulate_maximal_switching needs a finite contact_mu > 0")
    body = body_geometry(vertices, edge)
    models = {
        m: _FixedSlipModel(body, finger_radius, support_mu, mu, gravity, m, alpha)
        for m in (ROLLING, SLIDING_POSITIVE, SLIDING_NEGATIVE)
    }
    segments = _segments(push_position, push_velocity, accelerations, duration)

    p_c, theta = contact_pose(body, finger_radius, segments[0][2], contact, normal_angle)
    if velocity is None:
        velocity = initial_velocity(
            body, finger_radius, push_position, push_velocity, contact, normal_angle, omega, slip
        )
    y = np.concatenate([p_c, [theta], np.asarray(velocity, float), [omega]])
    seg0 = np.concatenate([segments[0][2], segments[0][3], segments[0][4], [0.0]])
    g0 = models[ROLLING].forces(0.0, y, seg0)[3]
    if abs(g0) > slip_tol * (1.0 + np.hypot(*push_velocity)):
        mode = SLIDING_POSITIVE if g0 > 0 else SLIDING_NEGATIVE
    else:
        mode = _zero_slip_mode(models[ROLLING], 0.0, y, seg0)[0]

    t_eval = np.asarray(t_eval, dtype=float)
    names = ("x", "y", "theta", "vx", "vy", "omega", "u", "f_n", "f_t", "slip", "gap")
    cols = {k: np.full(t_eval.shape, np.nan) for k in names}
    modes = np.full(t_eval.shape, "", dtype=object)
    switches, pieces = [], []
    end_time, event = duration, None
    for k, (t0, t1, p0, v0, a) in enumerate(segments):
        seg = np.concatenate([p0, v0, a, [t0]])
        if k > 0 and mode == ROLLING:
            after, ratio = _zero_slip_mode(models[ROLLING], t0, y, seg)
            if after != ROLLING:
                switches.append(Switch(t0, mode, after, "jump", ratio))
                mode = after
        if models[mode].forces(t0, y, seg)[1] < 0:
            end_time, event = t0, "separation"
            break
        t = t0
        while t < t1 and event is None:
            if len(switches) > max_switches:
                raise RuntimeError("reference: too many mode switches")
            model = models[mode]

            def rhs(t, y, seg=seg, model=model):
                return np.concatenate([y[3:], model.forces(t, y, seg)[0]])

            def edge_lo(t, y, seg=seg, model=model):
                return model.edge_coordinate(t, y, seg) - body.u_lo

            def edge_hi(t, y, seg=seg, model=model):
                return body.u_hi - model.edge_coordinate(t, y, seg)

            def separation(t, y, seg=seg, model=model):
                return model.forces(t, y, seg)[1]

            events = [edge_lo, edge_hi, separation]
            for ev in events:
                ev.direction = -1.0
            if mode == ROLLING:

                def cone_pos(t, y, seg=seg, model=model):
                    _, f_n, f_t, _, _ = model.forces(t, y, seg)
                    return f_t - mu * f_n

                def cone_neg(t, y, seg=seg, model=model):
                    _, f_n, f_t, _, _ = model.forces(t, y, seg)
                    return -f_t - mu * f_n

                cone_pos.direction = cone_neg.direction = 1.0
                events += [cone_pos, cone_neg]
            else:

                def slip_zero(t, y, seg=seg, model=model):
                    return model.sigma * model.forces(t, y, seg)[3]

                slip_zero.direction = -1.0
                events.append(slip_zero)
            for ev in events:
                ev.terminal = True
            sol = solve_ivp(
                rhs,
                (t, t1),
                y,
                method="DOP853",
                rtol=rtol,
                atol=atol,
                events=events,
                dense_output=True,
            )
            if sol.status < 0:
                raise RuntimeError(f"reference integration failed: {sol.message}")
            t_end = sol.t[-1]
            hit = [j for j, te in enumerate(sol.t_events) if len(te)]
            if sol.status == 1:
                t_end = float(sol.t_events[hit[0]][0])
                y_end = sol.y_events[hit[0]][0]
            else:
                y_end = sol.y[:, -1]
            pieces.append((t, t_end, mode, sol.sol))
            last = k == len(segments) - 1 and sol.status == 0
            inside = np.flatnonzero(
                (t_eval >= t) & ((t_eval <= t_end) if last or sol.status == 1 else (t_eval < t_end))
            )
            for i in inside:
                yi = sol.sol(t_eval[i])
                qdd, f_n, f_t, s_i, gap = model.forces(t_eval[i], yi, seg)
                for name, val in zip(names[:6], yi):
                    cols[name][i] = val
                cols["u"][i] = model.edge_coordinate(t_eval[i], yi, seg)
                cols["f_n"][i], cols["f_t"][i], cols["slip"][i], cols["gap"][i] = f_n, f_t, s_i, gap
                modes[i] = mode
            t, y = t_end, y_end
            if sol.status == 1:
                which = events[hit[0]].__name__
                if which in ("edge_lo", "edge_hi", "separation"):
                    end_time, event = t_end, which
                elif which == "slip_zero":
                    after, ratio = _zero_slip_mode(models[ROLLING], t, y, seg)
                    switches.append(Switch(t, mode, after, "slip_zero", ratio))
                    mode = after
                else:
                    _, f_n, f_t, _, _ = model.forces(t, y, seg)
                    after = SLIDING_NEGATIVE if which == "cone_pos" else SLIDING_POSITIVE
                    switches.append(Switch(t, mode, after, "cone", abs(f_t) / f_n))
                    mode = after
        if event is not None:
            break
    return SwitchingResult(
        t=t_eval,
        end_time=end_time,
        event=event,
        mode=modes,
        switches=switches,
        pieces=pieces,
        **cols,
    )
