"""A NumPy/SciPy implementation of pushjax's reduced push model, for benchmarks.

The same equations as `pushjax/_dynamics.py` (the 4-state `(s, u, omega, v_T)` in the
frictionless and rolling modes), support friction by a NumPy port of
`pushjax/_friction.py` (exact closed form near the polygon, the same expansion in the
polygon's complex moments beyond `FAR_FIELD_RATIO` circumradii), integrated with
`scipy.integrate.solve_ivp`. Like `pushjax.simulate`, each push is integrated segment
by segment between the jumps of the finger acceleration, and the terminal events are
the contact reaching an end of the edge and separation (`f_n` crossing 0 downwards),
located by `solve_ivp`'s event root finder. At each segment start a negative `f_n`
under the new acceleration is a separation at that instant.

It is written the way one would write it in NumPy: scalars in Python floats, the
friction integrals vectorised over edges or expansion terms, and only the friction
branch that applies evaluated. Only the modes the benchmark needs are ported:
frictionless (`contact_mu = 0`) and rolling-only (`contact_mu = inf`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

import pushjax
from pushjax._model._friction import _COEFFICIENTS, FAR_FIELD_RATIO

__all__ = ["NumpyPushModel", "ReferenceResult", "dense_u"]

# Outcome codes, as pushjax.Outcome.
COMPLETED = int(pushjax.Outcome.COMPLETED)
LEFT_EDGE = int(pushjax.Outcome.LEFT_EDGE)
SEPARATED = int(pushjax.Outcome.SEPARATED)
SOLVER_FAILED = int(pushjax.Outcome.SOLVER_FAILED)


@dataclass
class ReferenceResult:
    """One simulated push: samples of `u` at `t` (until `end_time`), outcome, work."""

    t: np.ndarray
    u: np.ndarray
    end_time: float
    outcome: int
    final_state: np.ndarray
    nfev: int
    segments: list = field(default_factory=list)


class NumpyPushModel:
    """The reduced model of one `pushjax.PushSystem` and `pushjax.Push`, in NumPy."""

    def __init__(self, system: pushjax.PushSystem, push: pushjax.Push):
        mu_c = float(system.contact_mu)
        if mu_c == 0.0:
            self.rolling = False
        elif math.isinf(mu_c):
            self.rolling = True
        else:
            raise ValueError("only frictionless (0) and rolling-only (inf) contact are ported")
        poly = system.polygon
        self.ccw = np.asarray(poly.ccw_vertices)
        self.ccw_next = np.roll(self.ccw, -1, axis=0)
        chord = self.ccw_next - self.ccw
        self.edge_len = np.linalg.norm(chord, axis=1)
        self.edge_t = chord / self.edge_len[:, None]
        self.edge_tx, self.edge_ty = self.edge_t[:, 0].copy(), self.edge_t[:, 1].copy()
        self.vx, self.vy = self.ccw[:, 0].copy(), self.ccw[:, 1].copy()
        self.next_vertex = np.roll(np.arange(len(self.ccw)), -1)
        self.tau_a0 = np.sum(self.ccw * self.edge_t, axis=1)
        self.tau_b0 = np.sum(self.ccw_next * self.edge_t, axis=1)
        cross = self.ccw[:, 0] * self.ccw_next[:, 1] - self.ccw[:, 1] * self.ccw_next[:, 0]
        self.h0 = cross / self.edge_len
        m = np.asarray(poly.complex_moments[0]) + 1j * np.asarray(poly.complex_moments[1])
        n_terms = _COEFFICIENTS.shape[0]
        self.far_lin = _COEFFICIENTS * m[:, :n_terms]  # a_k b_l m_kl
        self.far_ang = _COEFFICIENTS * m[:, 1:]  # a_k b_l m_k,l+1
        self.far_k = np.arange(n_terms)
        self.area = float(poly.area)
        self.circumradius = float(poly.circumradius)
        self.scale = -float(system.support_mu) * float(system.gravity) / self.area
        self.r = float(system.finger_radius)
        self.d = float(system.d)
        self.rho2 = float(system.rho) ** 2
        self.u_lo, self.u_hi = float(system.u_lo), float(system.u_hi)
        self.t_b = np.asarray(system.edge_tangent)
        self.n_b = np.asarray(system.edge_normal)
        self.v0 = np.asarray(push.velocity, dtype=float)
        durations = np.asarray(push.durations, dtype=float)
        self.jumps = np.cumsum(durations)
        self.seg_acc = np.asarray(push.accelerations, dtype=float)

    # ----- support friction (port of pushjax/_friction.py) -----
    def _closed(self, vx, vy, omega):
        """Exact `(∫v̂ dA, ∫q×v̂ dA)` from `G(c)`, `H(c)` (pushjax's `_g_and_h`).

        Per edge a→b with `a, b` relative to `c = J v/ω`: `h = a×b/|b-a|`, `τ = p·t`,
        `R = |p|`; the terms are `[h τ R + h³ asinh(τ/|h|)]/6` for H and
        `[h² asinh(τ/|h|) ê + h R t]/2` for G. Everything that does not depend on `c`
        is precomputed, so one call is a few dozen length-n NumPy operations.
        """
        cx, cy = -vy / omega, vx / omega  # c = J v / omega
        tx, ty = self.edge_tx, self.edge_ty
        rx, ry = self.vx - cx, self.vy - cy
        r_vertex = np.sqrt(rx * rx + ry * ry)  # R at each vertex
        r_a, r_b = r_vertex, r_vertex[self.next_vertex]
        c_tau = cx * tx + cy * ty
        tau_a, tau_b = self.tau_a0 - c_tau, self.tau_b0 - c_tau
        h = self.h0 - cx * ty + cy * tx  # (a - c)×(b - c)/|b - a|
        abs_h = np.abs(h)
        # asinh(τ/|h|) is inf/NaN for h = 0, where the edge contributes nothing.
        ok = abs_h > 1e-14 * self.edge_len
        if not ok.all():
            h = np.where(ok, h, 0.0)
            abs_h = np.where(ok, abs_h, 1.0)
        d_ash = np.arcsinh(tau_b / abs_h) - np.arcsinh(tau_a / abs_h)
        hh = np.sum(h * (tau_b * r_b - tau_a * r_a) + h**3 * d_ash) / 6.0
        de = h * h * d_ash
        dt = h * (r_b - r_a)
        gx = 0.5 * (de @ ty + dt @ tx)  # ê = (t_y, -t_x)
        gy = 0.5 * (dt @ ty - de @ tx)
        sgn = 1.0 if omega > 0 else -1.0
        return sgn * -gy, sgn * gx, sgn * (hh + cx * gx + cy * gy)

    def _far_field(self, vx, vy, omega):
        """The moment expansion (pushjax's `_integrals_far_field`): with `P = iωR/V`,
        `∫v̂ = A V̂ pᵀ M p̄` and `∫q×v̂ = Im(A R V̂ pᵀ M' p̄)`, `p = (P^k)`."""
        speed2 = vx * vx + vy * vy
        v_hat = complex(vx, vy) / math.sqrt(speed2)
        p = 1j * omega * self.circumradius * complex(vx, -vy) / speed2
        powers = p**self.far_k
        conj = np.conj(powers)
        lin = self.area * v_hat * (powers @ self.far_lin @ conj)
        ang = (self.area * self.circumradius * v_hat * (powers @ self.far_ang @ conj)).imag
        return lin.real, lin.imag, ang

    def support_friction(self, vx, vy, omega):
        """Force `(Fx, Fy)` and torque per unit mass, body frame (as pushjax's)."""
        speed2 = vx * vx + vy * vy
        if speed2 == 0.0 and omega == 0.0:
            return 0.0, 0.0, 0.0
        if speed2 > (FAR_FIELD_RATIO * self.circumradius * omega) ** 2:
            lx, ly, ang = self._far_field(vx, vy, omega)
        else:
            lx, ly, ang = self._closed(vx, vy, omega)
        return self.scale * lx, self.scale * ly, self.scale * ang

    # ----- dynamics (port of pushjax/_dynamics.py) -----
    def _field(self, t, y, t_seg, a_seg):
        """`(d state/dt, f_n)` in the system's mode, with v_F(t) = v(t_seg) + a (t - t_seg)."""
        s, u, omega, v_T = y
        vFx = self.v_seg[0] + a_seg[0] * (t - t_seg)
        vFy = self.v_seg[1] + a_seg[1] * (t - t_seg)
        phi = s / self.r
        nx, ny = math.cos(phi), math.sin(phi)
        Tx, Ty = -ny, nx
        v_FT, v_Fn = vFx * Tx + vFy * Ty, vFx * nx + vFy * ny
        a_FT, a_Fn = a_seg[0] * Tx + a_seg[1] * Ty, a_seg[0] * nx + a_seg[1] * ny
        v_n = v_Fn - u * omega
        tb, nb = self.t_b, self.n_b
        Fx, Fy, tau = self.support_friction(
            -v_T * tb[0] + v_n * nb[0], -v_T * tb[1] + v_n * nb[1], omega
        )
        F_T = -(Fx * tb[0] + Fy * tb[1])
        F_n = Fx * nb[0] + Fy * nb[1]
        r, d = self.r, self.d
        if self.rolling:
            omega_dot = (u * a_Fn - d * a_FT + r * u * omega**2 + d * F_T - u * F_n + tau) / (
                u * u + d * d + self.rho2
            )
            f_n = a_Fn - u * omega_dot + (r - d) * omega**2 - F_n
            v_T_dot = a_FT - omega * v_Fn + d * omega_dot
            u_dot = -r * omega
        else:
            K = a_Fn - 2.0 * omega * (v_T - v_FT) + (r + d) * omega**2
            omega_dot = (u * (K - F_n) + tau) / (self.rho2 + u * u)
            f_n = K - u * omega_dot - F_n
            v_T_dot = F_T - omega * (v_Fn - u * omega)
            u_dot = v_T - v_FT - (r + d) * omega
        return np.array([r * omega, u_dot, omega_dot, v_T_dot]), f_n

    def simulate(
        self,
        state0,
        duration: float,
        ts: np.ndarray,
        *,
        rtol: float,
        atol: float,
        method: str = "RK45",
        dense: bool = False,
    ) -> ReferenceResult:
        """Integrate one push from `state0` for `duration` seconds.

        Returns `u` at the sample times `ts` up to `end_time`; with `dense`, also the
        solution's `(t0, OdeSolution)` segments in `ReferenceResult.segments`.
        """
        y = np.asarray(state0, dtype=float).copy()
        bounds = [0.0] + [float(j) for j in self.jumps if 0.0 < j < duration] + [duration]
        t_out, u_out, segments = [], [], []
        nfev = 0
        outcome, t = COMPLETED, 0.0
        for k in range(len(bounds) - 1):
            t0, t1 = bounds[k], bounds[k + 1]
            a_seg = self._segment_acceleration(t0)
            self.v_seg = self._finger_velocity(t0)
            if self._field(t0, y, t0, a_seg)[1] < 0:
                outcome, t = SEPARATED, t0
                break
            events = [
                _terminal(lambda t, y: y[1] - self.u_lo, -1),
                _terminal(lambda t, y: y[1] - self.u_hi, +1),
                _terminal(lambda t, y, t0=t0, a=a_seg: self._field(t, y, t0, a)[1], -1),
            ]
            first = ts >= t0 if k == 0 else ts > t0
            samples = ts[first & (ts <= t1)]
            sol = solve_ivp(
                lambda t, y, t0=t0, a=a_seg: self._field(t, y, t0, a)[0],
                (t0, t1),
                y,
                method=method,
                t_eval=np.union1d(samples, [t1]),  # t1 too, for the next segment's start
                events=events,
                rtol=rtol,
                atol=atol,
                dense_output=dense,
            )
            nfev += sol.nfev
            keep = np.isin(sol.t, samples)
            t_out.append(sol.t[keep])
            u_out.append(sol.y[1, keep])
            if dense:
                segments.append((t0, sol.sol))
            if sol.status == -1:
                outcome, t = SOLVER_FAILED, t0
                break
            hit = [i for i, te in enumerate(sol.t_events) if len(te)]
            if hit:
                i = min(hit, key=lambda i: sol.t_events[i][0])
                t, y = float(sol.t_events[i][0]), sol.y_events[i][0]
                outcome = SEPARATED if i == 2 else LEFT_EDGE
                break
            t, y = t1, sol.y[:, -1]
        return ReferenceResult(
            t=np.concatenate(t_out) if t_out else np.zeros(0),
            u=np.concatenate(u_out) if u_out else np.zeros(0),
            end_time=t,
            outcome=outcome,
            final_state=np.asarray(y),
            nfev=nfev,
            segments=segments,
        )

    def _segment_acceleration(self, t):
        """The acceleration held from `t` on (right-continuous, as `pushjax.finger_motion`)."""
        starts = np.concatenate([[0.0], self.jumps[:-1]])
        for i in range(len(self.jumps)):
            if starts[i] <= t < self.jumps[i]:
                return self.seg_acc[i]
        return np.zeros(2)

    def _finger_velocity(self, t):
        starts = np.concatenate([[0.0], self.jumps[:-1]])
        tau = np.clip(t - starts, 0.0, self.jumps - starts)
        return self.v0 + (self.seg_acc * tau[:, None]).sum(axis=0)


def dense_u(result: ReferenceResult, t: np.ndarray) -> np.ndarray:
    """`u(t)` from a dense `ReferenceResult` (t within `[0, end_time]`)."""
    out = np.empty_like(t, dtype=float)
    starts = [t0 for t0, _ in result.segments]
    which = np.searchsorted(starts, t, side="right") - 1
    for k, (_, sol) in enumerate(result.segments):
        mask = which == k
        if mask.any():
            out[mask] = sol(t[mask])[1]
    return out


def _terminal(fn, direction):
    fn.terminal = True
    fn.direction = direction
    return fn
