r"""A NumPy/SciPy implementation of one GHO trial: the reference of `benchmarks/table1.py`.

It shares no code with pushjax. The geometry is recomputed with NumPy, support
friction is evaluated from the same closed forms (docs: Model) and fan Gauss rule, and
the derivatives the observer needs come from:

- the instantaneous-centre integrals $G(c)$, $H(c)$ are differentiated to second order
  in $c$ by a small forward-mode jet class in NumPy (`_Jet2`);
- $\Phi = (s, L_f s, \dots)$ and $\partial\Phi/\partial x$ are derived symbolically for the
  reduced dynamics with support friction as a second-order Taylor polynomial in
  $z = (v_T, v_n, \omega)$ whose coefficients are numbers supplied at run time.

The plant and the observer are integrated together by `scipy.integrate.solve_ivp`
(RK45, Dormand–Prince 5(4), the same order as Tsit5) with terminal events for the
contact leaving the edge, separation, and the plain observer reaching
$\sigma_{\min}(\hat B) = 10^{-3}$. Convergence is judged on the same 1 ms grid.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import sympy as sp
from scipy.integrate import solve_ivp

__all__ = ["ReferenceModel", "reference_trial"]

GRAVITY = 981.0


# -- geometry --------------------------------------------------------------------------------


def _cross(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


class _Geometry:
    def __init__(self, vertices, edge):
        v = np.asarray(vertices, float)
        nxt = np.roll(v, -1, axis=0)
        cr = _cross(v, nxt)
        area2 = cr.sum()
        centroid = ((v + nxt) * cr[:, None]).sum(axis=0) / (3.0 * area2)
        vb = v - centroid
        nb = np.roll(vb, -1, axis=0)
        crb = _cross(vb, nb)
        izz = np.sum(crb * (vb[:, 0] ** 2 + vb[:, 0] * nb[:, 0] + nb[:, 0] ** 2)) / 12.0
        izz += np.sum(crb * (vb[:, 1] ** 2 + vb[:, 1] * nb[:, 1] + nb[:, 1] ** 2)) / 12.0
        self.area = abs(area2) / 2.0
        self.rho = math.sqrt(izz / (area2 / 2.0))
        self.ccw = vb if area2 > 0 else vb[::-1]
        orient = 1.0 if area2 > 0 else -1.0
        chord = nb[edge] - vb[edge]
        self.t_b = orient * chord / np.linalg.norm(chord)
        self.n_b = np.array([-self.t_b[1], self.t_b[0]])
        self.d = -float(vb[edge] @ self.n_b)
        ua, ub = vb[edge] @ self.t_b, nb[edge] @ self.t_b
        self.u_lo, self.u_hi = min(ua, ub), max(ua, ub)
        self.radius = float(np.max(np.linalg.norm(vb, axis=1)))
        # Collapsed Gauss rule of order 8 on the centroid fan (exact to degree 14).
        xg, wg = np.polynomial.legendre.leggauss(8)
        xg, wg = 0.5 * (xg + 1), 0.5 * wg
        x, y = np.meshgrid(xg, xg, indexing="ij")
        w = (np.outer(wg, wg) * x).ravel()
        x, y = x.ravel(), y.ravel()
        a, b = self.ccw, np.roll(self.ccw, -1, axis=0)
        pts = x[None, :, None] * (
            (1 - y)[None, :, None] * a[:, None] + y[None, :, None] * b[:, None]
        )
        self.nodes = pts.reshape(-1, 2)
        self.weights = (w[None, :] * _cross(a, b)[:, None]).reshape(-1)


class _Jet2:
    """Second-order forward-mode AD in NumPy: value, gradient and Hessian in c (2-D)."""

    def __init__(self, v, g, h):
        self.v, self.g, self.h = v, g, h

    @staticmethod
    def const(v):
        v = np.asarray(v, float)
        return _Jet2(v, np.zeros(v.shape + (2,)), np.zeros(v.shape + (2, 2)))

    def __add__(self, o):
        o = o if isinstance(o, _Jet2) else _Jet2.const(o)
        return _Jet2(self.v + o.v, self.g + o.g, self.h + o.h)

    __radd__ = __add__

    def __neg__(self):
        return _Jet2(-self.v, -self.g, -self.h)

    def __sub__(self, o):
        return self + (-o if isinstance(o, _Jet2) else -np.asarray(o))

    def __rsub__(self, o):
        return (-self) + o

    def __mul__(self, o):
        if not isinstance(o, _Jet2):
            o = np.asarray(o, float)
            return _Jet2(self.v * o, self.g * o[..., None], self.h * o[..., None, None])
        outer = self.g[..., :, None] * o.g[..., None, :]
        return _Jet2(
            self.v * o.v,
            self.g * o.v[..., None] + o.g * self.v[..., None],
            self.h * o.v[..., None, None]
            + o.h * self.v[..., None, None]
            + outer
            + np.swapaxes(outer, -1, -2),
        )

    __rmul__ = __mul__

    def apply(self, f, df, ddf):
        outer = self.g[..., :, None] * self.g[..., None, :]
        return _Jet2(
            f,
            df[..., None] * self.g,
            ddf[..., None, None] * outer + df[..., None, None] * self.h,
        )

    def __truediv__(self, o):
        if not isinstance(o, _Jet2):
            return self * (1.0 / np.asarray(o, float))
        return self * o.apply(1.0 / o.v, -1.0 / o.v**2, 2.0 / o.v**3)


def _sqrt(x: _Jet2) -> _Jet2:
    r = np.sqrt(x.v)
    return x.apply(r, 0.5 / r, -0.25 / r**3)


def _asinh(x: _Jet2) -> _Jet2:
    q = 1.0 + x.v**2
    return x.apply(np.arcsinh(x.v), 1.0 / np.sqrt(q), -x.v / q**1.5)


def _abs(x: _Jet2) -> _Jet2:
    return x.apply(np.abs(x.v), np.sign(x.v), np.zeros_like(x.v))


def _gh_terms(c0, a, b):
    """Jets of (G_x, G_y, H) over the fan triangles (c, a_k, b_k) (docs: Model, friction)."""
    cx = _Jet2(np.full(len(a), c0[0]), np.tile([1.0, 0.0], (len(a), 1)), np.zeros((len(a), 2, 2)))
    cy = _Jet2(np.full(len(a), c0[1]), np.tile([0.0, 1.0], (len(a), 1)), np.zeros((len(a), 2, 2)))
    length = np.linalg.norm(b - a, axis=1)
    t = (b - a) / length[:, None]
    e_hat = np.stack([t[:, 1], -t[:, 0]], axis=1)
    ax, ay, bx, by = (
        cx * -1.0 + a[:, 0],
        cy * -1.0 + a[:, 1],
        cx * -1.0 + b[:, 0],
        cy * -1.0 + b[:, 1],
    )
    h = (ax * by - ay * bx) / length
    habs = _abs(h)
    out = []
    for sign, (px, py) in ((1.0, (bx, by)), (-1.0, (ax, ay))):
        tau = px * t[:, 0] + py * t[:, 1]
        r = _sqrt(px * px + py * py)
        ash = _asinh(tau / habs)
        h_term = (h * tau * r + h * h * h * ash) / 6.0
        gx = (h * h * ash * e_hat[:, 0] + h * r * t[:, 0]) / 2.0
        gy = (h * h * ash * e_hat[:, 1] + h * r * t[:, 1]) / 2.0
        out.append([gx * sign, gy * sign, h_term * sign])
    terms = [out[0][k] + out[1][k] for k in range(3)]
    return [_Jet2(x.v.sum(0), x.g.sum(0), x.h.sum(0)) for x in terms]


# -- support friction and its jet (body frame y = (v_x, v_y, ω)) --------------------------------


def _friction_body(geo: _Geometry, v, w, mu):
    """Support friction (F_x, F_y, τ) per unit mass, as the Model page (closed form, quadrature)."""
    speed2 = float(v @ v)
    if speed2 == 0.0 and w == 0.0:
        return np.zeros(3)
    scale = -mu * GRAVITY / geo.area
    if speed2 > (10.0 * geo.radius * w) ** 2:
        q = geo.nodes
        vq = np.stack([v[0] - w * q[:, 1], v[1] + w * q[:, 0]], axis=-1)
        n = vq / np.linalg.norm(vq, axis=1, keepdims=True)
        return scale * np.array(
            [geo.weights @ n[:, 0], geo.weights @ n[:, 1], geo.weights @ _cross(q, n)]
        )
    value, _, _ = _gh_jet(geo, np.array([-v[1], v[0]]) / w, order=0)
    g, h = value[:2], value[2]
    c = np.array([-v[1], v[0]]) / w
    return scale * np.sign(w) * np.array([-g[1], g[0], h + c @ g])


def _gh_jet(geo: _Geometry, c, order=2):
    """`(G, H)` at `c` `(3,)`, with gradient `(3, 2)` and Hessian `(3, 2, 2)` in `c`."""
    a = geo.ccw
    b = np.roll(a, -1, axis=0)
    h = _cross(a - c, b - c) / np.linalg.norm(b - a, axis=1)
    keep = np.abs(h) > 1e-14 * np.linalg.norm(b - a, axis=1)  # h = 0 contributes nothing
    jets = _gh_terms(c, a[keep], b[keep])
    value = np.array([j.v for j in jets])
    if order == 0:
        return value, None, None
    return value, np.stack([j.g for j in jets]), np.stack([j.h for j in jets])


def _friction_jet_body(geo: _Geometry, v, w, mu):
    speed2 = float(v @ v)
    if speed2 == 0.0 and w == 0.0:
        return np.zeros(3), np.zeros((3, 3)), np.zeros((3, 3, 3))
    scale = -mu * GRAVITY / geo.area
    if speed2 > (10.0 * geo.radius * w) ** 2:
        q, wt = geo.nodes, geo.weights
        vq = np.stack([v[0] - w * q[:, 1], v[1] + w * q[:, 0]], axis=-1)
        inv = 1.0 / np.linalg.norm(vq, axis=1)
        nx, ny = vq[:, 0] * inv, vq[:, 1] * inv
        g = np.stack([nx, ny, q[:, 0] * ny - q[:, 1] * nx], axis=-1)
        p = np.stack([-ny, nx, q[:, 0] * nx + q[:, 1] * ny], axis=-1)
        value = wt @ g
        jac = np.einsum("i,ij,ik->jk", wt * inv, p, p)
        m = np.einsum("i,ij,ik,il->jkl", wt * inv**2, p, p, g)
        hess = -(m + m.transpose(0, 2, 1) + m.transpose(2, 0, 1))
        return scale * value, scale * jac, scale * hess
    # Near field: P(c) = (J G, H + c.G) and c(y) = J v / ω, by the chain rule.
    c = np.array([-v[1], v[0]]) / w
    gh, dgh, ddgh = _gh_jet(geo, c)
    g, dg, ddg = gh[:2], dgh[:2], ddgh[:2]
    p0 = np.array([-g[1], g[0], gh[2] + c @ g])
    dp = np.vstack([[-dg[1], dg[0]], dgh[2] + g + c @ dg])
    ddp = np.zeros((3, 2, 2))
    ddp[0], ddp[1] = -ddg[1], ddg[0]
    ddp[2] = ddgh[2] + dg + dg.T + np.einsum("i,ijk->jk", c, ddg)
    dc = np.array([[0.0, -1.0 / w, -c[0] / w], [1.0 / w, 0.0, -c[1] / w]])
    ddc = np.zeros((2, 3, 3))
    for i in range(2):
        ddc[i, :2, 2] = ddc[i, 2, :2] = -dc[i, :2] / w
        ddc[i, 2, 2] = 2.0 * c[i] / w**2
    sgn = np.sign(w)
    value = p0
    jac = dp @ dc
    hess = np.einsum("oab,aj,bk->ojk", ddp, dc, dc) + np.einsum("oa,ajk->ojk", dp, ddc)
    return scale * sgn * value, scale * sgn * jac, scale * sgn * hess


# -- the observer map by SymPy -------------------------------------------------------------


@functools.cache
def _observer_functions(contact: str):
    s, u, w, vt = sp.symbols("s u w v_T", real=True)
    r, d, rho, vfx, vfy, afx, afy = sp.symbols("r d rho vfx vfy afx afy", real=True)
    f0 = sp.symbols("F0:3", real=True)
    g1 = sp.Matrix(3, 3, sp.symbols("G0:9", real=True))
    h2 = [sp.Matrix(3, 3, sp.symbols(f"H{o}_0:9", real=True)) for o in range(3)]
    z0 = sp.symbols("z0:3", real=True)
    phi = s / r
    n = sp.Matrix([sp.cos(phi), sp.sin(phi)])
    tt = sp.Matrix([-sp.sin(phi), sp.cos(phi)])
    v_f = sp.Matrix([vfx, vfy])
    v_ft, v_fn = v_f.dot(tt), v_f.dot(n)

    def field(a_fx, a_fy):
        a_f = sp.Matrix([a_fx, a_fy])
        a_ft, a_fn = a_f.dot(tt), a_f.dot(n)
        v_T = vt if contact == "frictionless" else v_ft + d * w
        z = sp.Matrix([v_T, v_fn - u * w, w])
        dz = z - sp.Matrix(z0)
        fr = [f0[o] + (g1[o, :] * dz)[0] + (dz.T * h2[o] * dz)[0] / 2 for o in range(3)]
        F_T, F_n, tau = fr
        if contact == "frictionless":
            k = a_fn - 2 * w * (vt - v_ft) + (r + d) * w**2
            w_dot = (u * (k - F_n) + tau) / (u**2 + rho**2)
            return [r * w, vt - v_ft - (r + d) * w, w_dot, w * (u * w - v_fn) + F_T]
        num = u * a_fn - d * a_ft + r * u * w**2 + d * F_T - u * F_n + tau
        return [r * w, -r * w, num / (u**2 + d**2 + rho**2)]

    x = [s, u, w, vt] if contact == "frictionless" else [s, u, w]
    drift = field(0, 0)
    terms = [s]
    for _ in range(len(x) - 1):
        terms.append(sum(sp.diff(terms[-1], xi) * fi for xi, fi in zip(x, drift, strict=True)))
    jac = sp.Matrix(terms).jacobian(x)
    own = sp.Matrix(field(afx, afy))
    # Evaluated at the jet's centre: z = z0 there.
    v_T = vt if contact == "frictionless" else v_ft + d * w
    centre = {z0[0]: v_T, z0[1]: v_fn - u * w, z0[2]: w}
    jac = jac.subs(centre)
    own = own.subs(centre)
    flat = [x, [r, d, rho, vfx, vfy, afx, afy], f0, list(g1), sum((list(m) for m in h2), [])]
    return (
        sp.lambdify(flat, jac, "numpy", cse=True),
        sp.lambdify(flat, list(own), "numpy", cse=True),
    )


# -- the trial ------------------------------------------------------------------------------


class ReferenceModel:
    """The Table 1 setting in NumPy: polygon, edge, finger radius, support friction."""

    def __init__(self, vertices, edge=0, finger_radius=1.0, support_mu=0.3, contact="rolling"):
        self.geo = _Geometry(vertices, edge)
        self.r = float(finger_radius)
        self.mu = float(support_mu)
        self.contact = contact
        self.n = 4 if contact == "frictionless" else 3
        self.jac_fn, self.field_fn = _observer_functions(contact)
        g = self.geo
        self.lin_in = np.array([[-g.t_b[0], g.n_b[0], 0], [-g.t_b[1], g.n_b[1], 0], [0, 0, 1.0]])
        self.lin_out = np.array([[-g.t_b[0], -g.t_b[1], 0], [g.n_b[0], g.n_b[1], 0], [0, 0, 1.0]])

    def frame(self, s):
        phi = s / self.r
        n = np.array([math.cos(phi), math.sin(phi)])
        return n, np.array([-n[1], n[0]])

    def z(self, x, v_F):
        n, t = self.frame(x[0])
        v_T = x[3] if self.n == 4 else v_F @ t + self.geo.d * x[2]
        return np.array([v_T, v_F @ n - x[1] * x[2], x[2]])

    def friction(self, z):
        y = self.lin_in @ z
        return self.lin_out @ _friction_body(self.geo, y[:2], y[2], self.mu)

    def jet(self, z):
        y = self.lin_in @ z
        value, jac, hess = _friction_jet_body(self.geo, y[:2], y[2], self.mu)
        lo, li = self.lin_out, self.lin_in
        return lo @ value, lo @ jac @ li, np.einsum("po,ojk,ja,kb->pab", lo, hess, li, li)

    def params(self, v_F, a_F):
        return [self.r, self.geo.d, self.geo.rho, v_F[0], v_F[1], a_F[0], a_F[1]]

    def plant(self, x, v_F, a_F):
        """Plant field and contact normal force (exact friction)."""
        g = self.geo
        n, t = self.frame(x[0])
        F_T, F_n, tau = self.friction(self.z(x, v_F))
        r, d, rho = self.r, g.d, g.rho
        u, w = x[1], x[2]
        v_ft, v_fn, a_ft, a_fn = v_F @ t, v_F @ n, a_F @ t, a_F @ n
        if self.n == 4:
            k = a_fn - 2 * w * (x[3] - v_ft) + (r + d) * w**2
            w_dot = (u * (k - F_n) + tau) / (u**2 + rho**2)
            f_n = k - u * w_dot - F_n
            dx = [r * w, x[3] - v_ft - (r + d) * w, w_dot, w * (u * w - v_fn) + F_T]
            return np.array(dx), f_n
        num = u * a_fn - d * a_ft + r * u * w**2 + d * F_T - u * F_n + tau
        w_dot = num / (u**2 + d**2 + rho**2)
        f_n = a_fn - u * w_dot + (r - d) * w**2 - F_n
        return np.array([r * w, -r * w, w_dot]), f_n

    def observer(self, x_hat, s_meas, v_F, a_F, lam):
        """Observer field and σ_min of the scaled block (plain inverse, Tikhonov 1e-8)."""
        value, jac, hess = self.jet(self.z(x_hat, v_F))
        args = [list(x_hat), self.params(v_F, a_F), list(value), list(jac.ravel())]
        args.append(list(hess.reshape(3, 9).ravel()))
        jmat = np.asarray(self.jac_fn(*args), float)
        own = np.asarray(self.field_fn(*args), float)
        n = self.n
        b = np.array([math.comb(n, k) * lam**k for k in range(1, n + 1)]) * (x_hat[0] - s_meas)
        free = [1, 3] if n == 4 else [1]
        d_s, d_w = b[0], b[1] / self.r
        block = jmat[2:][:, free]
        rhs = b[2:] - jmat[2:, 0] * d_s - jmat[2:, 2] * d_w
        rows = lam ** -np.arange(2.0, n)
        cols = np.array([1.0, lam])[: len(free)]
        bh = rows[:, None] * block * cols[None, :]
        sigma = np.linalg.svd(bh, compute_uv=False)[-1]
        m = bh.T @ bh + 1e-16 * np.eye(len(free))
        d_free = cols * np.linalg.solve(m, bh.T @ (rows * rhs))
        delta = np.zeros(n)
        delta[0], delta[2] = d_s, d_w
        delta[free] = d_free
        return own - delta, sigma


def _finger(t, a_F, v0=(0.0, 5.0), t_acc=0.5):
    """Velocity and acceleration of Table 1's push at t."""
    a = np.array([0.0, a_F]) if t < t_acc else np.zeros(2)
    v = np.array(v0) + np.array([0.0, a_F]) * min(t, t_acc)
    return v, a


def reference_trial(model: ReferenceModel, u0, u_hat0, lam, a_F, *, rtol=1e-8, atol=1e-8):
    """One Table 1 trial in NumPy/SciPy; returns a dict with the outcome and trajectories."""
    n = model.n
    s0 = model.r * math.pi / 2
    v0 = _finger(0.0, a_F)[0]
    t0 = model.frame(s0)[1]
    x0 = np.array([s0, u0, 0.0, v0 @ t0])[:n]
    xh0 = np.array([s0, u_hat0, 0.0, v0 @ t0])[:n]
    geo = model.geo
    sigma_last = [1.0]

    def rhs(t, y):
        v_F, a_F_t = _finger(t, a_F)
        dx, _ = model.plant(y[:n], v_F, a_F_t)
        dxh, sigma = model.observer(y[n:], y[0], v_F, a_F_t, lam)
        sigma_last[0] = sigma
        return np.concatenate([dx, dxh])

    def edge_lo(t, y):
        return y[1] - geo.u_lo

    def edge_hi(t, y):
        return geo.u_hi - y[1]

    def contact(t, y):
        v_F, a_F_t = _finger(t, a_F)
        return model.plant(y[:n], v_F, a_F_t)[1]

    def singular(t, y):
        v_F, a_F_t = _finger(t, a_F)
        return model.observer(y[n:], y[0], v_F, a_F_t, lam)[1] - 1e-3

    for ev in (edge_lo, edge_hi, contact, singular):
        ev.terminal = True
        ev.direction = -1
    grid = np.linspace(0.0, 1.5, 1501)
    ys, ts = [], []
    y = np.concatenate([x0, xh0])
    outcome = "completed"
    evaluations = 0
    for lo, hi in [(0.0, 0.5), (0.5, 1.5)]:  # step onto the acceleration jump
        sel = grid[(grid >= lo) & (grid <= hi)]
        sol = solve_ivp(
            rhs,
            (lo, hi),
            y,
            method="RK45",
            t_eval=sel,
            rtol=rtol,
            atol=atol,
            events=(edge_lo, edge_hi, contact, singular),
        )
        evaluations += sol.nfev
        ts.append(sol.t)
        ys.append(sol.y.T)
        if sol.status == 1:
            fired = [i for i, e in enumerate(sol.t_events) if len(e)]
            outcome = ("left_edge", "left_edge", "separated", "singular")[fired[0]]
            break
        if sol.status < 0:
            outcome = "failed"
            break
        y = sol.y[:, -1]
    t = np.concatenate(ts)
    y = np.concatenate(ys)
    t, keep = np.unique(t, return_index=True)
    y = y[keep]
    err = np.abs(y[:, n + 1] - y[:, 1])
    converged = outcome == "completed" and t[-1] >= 1.5 - 1e-12 and err[-1] < 0.05
    bad = np.flatnonzero(err >= 0.05)
    t_conv = (t[bad[-1] + 1] if len(bad) else 0.0) if converged else math.inf
    return {
        "outcome": "converged"
        if converged
        else ("diverged" if outcome == "completed" else outcome),
        "convergence_time": t_conv,
        "t": t,
        "u": y[:, 1],
        "u_hat": y[:, n + 1],
        "evaluations": evaluations,
    }
