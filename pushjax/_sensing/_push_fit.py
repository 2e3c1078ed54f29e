r"""A smoothing fit of a push to noisy finger positions: piecewise-constant acceleration.

`pushjax.push_from_positions` needs exact positions (a controller's). Measured
positions (e.g. the MIT Push dataset's probe) are noisy, and their pushes look like
rest, a ramp up, a constant speed, a ramp down, rest: a few segments of constant
acceleration with unknown switch times. `fit_push` fits that model by least squares.

**Model.** With breakpoints $0 = e_0 < e_1 < \dots < e_{m-1}$ (time from the first
sample) and segment accelerations $a_k$,

$$p(\tau) = p_0 + v_0\tau + \sum_{k=0}^{m-1} a_k\,B_k(\tau),$$

$B_k$ the position response to a unit acceleration on segment $k$ (`_finger_path`'s
basis). Equivalently $p = p_0 + v_0\tau + \sum_j \Delta_j\,\tfrac12\max(\tau - e_j, 0)^2$
with the jumps $\Delta_j = a_j - a_{j-1}$, so $\partial p/\partial e_j = -\Delta_j
\max(\tau - e_j, 0)$. For fixed breakpoints $p_0, v_0, a_k$ are a linear least-squares
problem (x and y share the breakpoints).

**Breakpoints** (NumPy only): segment counts $m = 1, 2, \dots$ are fitted in turn. The
$m$-segment search starts from the $(m-1)$-segment breakpoints plus the best new one on
a grid of sample midpoints (at most `MAX_GRID` of them), then moves each breakpoint in
turn to its best grid position until none moves (coordinate descent), and finally
polishes all of them by Levenberg–Marquardt on the variable-projection residual (Golub
& Pereyra 1973, with Kaufman's Jacobian), which converges quadratically when the fit is
exact. Every segment keeps at least `MIN_SEGMENT_PERIODS` sample periods.

**Segment count** by the Bayesian information criterion over the $2N$ coordinates,
with $q = 2(m + 2) + (m - 1)$ parameters: $\mathrm{RSS}/\sigma^2 + q \ln 2N$ when the
noise $\sigma$ is given, else $2N \ln(\mathrm{RSS}/2N) + q \ln 2N$ (the RSS floored at
an RMS of `1e-10 (1 + max|p|)` cm, so exact positions pick the fewest segments that fit
them).

**Cruise.** The constant-speed segment is the longest one whose mean speed is at least
half the fitted peak speed and whose speed changes by at most a quarter of it
(`CRUISE_CHANGE`); `PushFit.start_time` and `PushFit.deceleration_time` are read off
the fitted path.
"""

from __future__ import annotations

import math
import numbers
import operator
from dataclasses import dataclass

import numpy as np

from .._model._push import Push
from ._finger_path import _basis
from ._recording import RecordingError

__all__ = ["PushFit", "fit_push"]

#: Fewest samples `fit_push` accepts.
MIN_FIT_SAMPLES = 8

#: Shortest segment, in (median) sample periods.
MIN_SEGMENT_PERIODS = 2.5

#: Largest change of speed over the cruise segment, as a fraction of its mean speed.
CRUISE_CHANGE = 0.25

#: Most candidate breakpoints in the grid search (every k-th sample midpoint).
MAX_GRID = 150

_FLOOR = 1e-10


@dataclass(frozen=True, eq=False)
class PushFit:
    """What `fit_push` returns (NumPy float64; cm, s).

    - `push`: the fitted `pushjax.Push`; its time 0 is the first sample `t0`, its
      segments cover the samples and one median period past the last.
    - `t0`: the input time of the push's t = 0 (the first sample), s.
    - `breakpoints`: `(m - 1,)` times of the acceleration jumps, s, in the input time.
    - `accelerations`: `(m, 2)` segment accelerations, cm/s².
    - `velocities`: `(m, 2)` velocities at the segment starts, cm/s.
    - `rms`: residual RMS per coordinate, cm (`sqrt(RSS / 2N)`).
    - `cruise`: index of the constant-speed segment, or -1 if there is none.
    - `cruise_speed`: its mean speed, cm/s (`nan` without one), and
      `cruise_speed_stderr` its standard error, cm/s (linearised, breakpoints
      included; from `noise`, or from the residuals when `noise` is not given).
    - `criteria`: `(max_segments,)` the information criterion of each segment count
      (`inf` where not tried); the fit is its minimum.
    - `end`: the last sample's time, s (input time).
    """

    push: Push
    t0: float
    breakpoints: np.ndarray
    accelerations: np.ndarray
    velocities: np.ndarray
    rms: float
    cruise: int
    cruise_speed: float
    cruise_speed_stderr: float
    criteria: np.ndarray
    end: float

    @property
    def num_segments(self) -> int:
        return int(self.accelerations.shape[0])

    def _edges(self) -> np.ndarray:
        return np.concatenate([[self.t0], self.breakpoints, [self.end]])

    def start_time(self, fraction: float = 0.5) -> float:
        """First time (input time, s) the fitted speed reaches `fraction` of the cruise speed.

        `nan` without a cruise segment or if the speed never gets there.
        """
        if self.cruise < 0:
            return math.nan
        target = fraction * self.cruise_speed
        edges = self._edges()
        for k in range(self.num_segments):
            v, a = self.velocities[k], self.accelerations[k]
            length = edges[k + 1] - edges[k]
            if v @ v >= target**2:
                return float(edges[k])
            # |v + a tau|^2 = target^2: the smallest root in [0, length].
            qa, qb, qc = a @ a, 2.0 * (v @ a), v @ v - target**2
            if qa == 0.0:
                continue
            disc = qb * qb - 4.0 * qa * qc
            if disc < 0:
                continue
            tau = (-qb + math.sqrt(disc)) / (2.0 * qa)  # qc < 0: the positive root
            if 0.0 <= tau <= length:
                return float(edges[k] + tau)
        return math.nan

    @property
    def deceleration_time(self) -> float:
        """End of the cruise segment (input time, s): where the ramp down starts.

        `nan` without a cruise segment or when it is the last one.
        """
        if self.cruise < 0 or self.cruise == self.num_segments - 1:
            return math.nan
        return float(self.breakpoints[self.cruise])


def _design(tau: np.ndarray, inner: np.ndarray, end: float) -> np.ndarray:
    """`(N, m + 2)` columns 1, tau and the segment bases for breakpoints `inner`."""
    edges = np.concatenate([[0.0], inner, [end]])
    basis = _basis(tau, edges[:-1], np.diff(edges))
    return np.concatenate([np.ones((tau.shape[0], 1)), tau[:, None], basis], axis=1)


def _residual(tau, p, inner, end):
    design = _design(tau, inner, end)
    coef, *_ = np.linalg.lstsq(design, p, rcond=None)
    r = p - design @ coef
    return r, coef, design


def _rss_batch(tau, p, inners, end) -> np.ndarray:
    """RSS for each row of `inners` `(G, m - 1)`, by one stacked QR."""
    g = inners.shape[0]
    edges = np.concatenate([np.zeros((g, 1)), inners, np.full((g, 1), end)], axis=1)
    # `_basis` broadcasts: starts and durations (G, 1, m) give bases (1, G, N, m).
    basis = _basis(tau, edges[:, None, :-1], np.diff(edges, axis=1)[:, None, :])[0]
    ones = np.ones((g, tau.shape[0], 1))
    designs = np.concatenate([ones, np.broadcast_to(tau[None, :, None], ones.shape), basis], axis=2)
    q, _ = np.linalg.qr(designs)
    r = p[None] - q @ (np.swapaxes(q, 1, 2) @ p[None])
    return np.sum(r**2, axis=(1, 2))


def _feasible(inner, lo, hi, gap) -> bool:
    if inner.size == 0:
        return True
    return bool(inner[0] >= lo and inner[-1] <= hi and (np.diff(inner) >= gap).all())


def _coordinate_descent(tau, p, inner, end, grid, lo, hi, gap):
    """Move each breakpoint to its best grid position until none moves."""
    inner = inner.copy()
    for _ in range(20):
        moved = False
        for j in range(inner.size):
            left = inner[j - 1] + gap if j > 0 else lo
            right = inner[j + 1] - gap if j < inner.size - 1 else hi
            cand = grid[(grid >= left) & (grid <= right)]
            if cand.size == 0:
                continue
            trials = np.repeat(inner[None], cand.size, axis=0)
            trials[:, j] = cand
            best = cand[int(np.argmin(_rss_batch(tau, p, trials, end)))]
            if best != inner[j]:
                moved = True
                inner[j] = best
        if not moved:
            break
    return inner


def _polish(tau, p, inner, end, lo, hi, gap):
    """Levenberg–Marquardt on the breakpoints, variable projection (Kaufman's Jacobian)."""
    r, coef, design = _residual(tau, p, inner, end)
    rss = float(np.sum(r**2))
    damping = 1e-3
    for _ in range(200):
        if inner.size == 0 or rss == 0.0:
            break
        q, _ = np.linalg.qr(design)
        jumps = np.diff(coef[2:], axis=0)  # Delta_j at inner[j]
        ramp = np.maximum(tau[:, None] - inner[None, :], 0.0)  # (N, m - 1)
        cols = []
        for j in range(inner.size):
            g = jumps[j][None, :] * ramp[:, j : j + 1]  # d r / d e_j at fixed coef
            cols.append((g - q @ (q.T @ g)).ravel())
        jac = np.stack(cols, axis=1)
        normal = jac.T @ jac
        grad = jac.T @ r.ravel()
        improved = False
        while damping < 1e12:
            lhs = normal + damping * np.diag(np.diag(normal) + 1e-300)
            try:
                step = -np.linalg.solve(lhs, grad)
            except np.linalg.LinAlgError:
                damping *= 10.0
                continue
            trial = inner + step
            if not _feasible(trial, lo, hi, gap):
                damping *= 10.0
                continue
            r_t, coef_t, design_t = _residual(tau, p, trial, end)
            rss_t = float(np.sum(r_t**2))
            if rss_t < rss:
                converged = np.max(np.abs(step)) <= 1e-14 * (1.0 + end)
                inner, r, coef, design, rss = trial, r_t, coef_t, design_t, rss_t
                damping = max(damping / 10.0, 1e-12)
                improved = not converged
                break
            damping *= 10.0
        if not improved:
            break
    return inner, r, coef, design, rss


def _check(t, positions, noise, max_segments, source):
    t = np.asarray(t, dtype=np.float64)
    p = np.asarray(positions, dtype=np.float64)
    where = f"{source}: fit_push"
    if t.ndim != 1 or p.shape != (t.shape[0], 2):
        raise RecordingError(
            f"{where}: t and positions must have shapes (N,) and (N, 2), got {t.shape} and "
            f"{p.shape}"
        )
    for name, values in (("t", t[:, None]), ("positions", p)):
        bad = ~np.isfinite(values)
        if bad.any():
            i = int(np.flatnonzero(bad.any(axis=1))[0])
            raise RecordingError(
                f"{where}: sample {i}: {name} is {values[i].tolist()} (must be finite)"
            )
    if t.shape[0] < MIN_FIT_SAMPLES:
        raise RecordingError(
            f"{where}: only {t.shape[0]} samples; the fit needs >= {MIN_FIT_SAMPLES}"
        )
    dt = np.diff(t)
    if not (dt > 0).all():
        i = int(np.flatnonzero(dt <= 0)[0]) + 1
        raise RecordingError(
            f"{where}: t is not strictly increasing: sample {i} has t = {float(t[i])!r} s after "
            f"t = {float(t[i - 1])!r} s"
        )
    if noise is not None and not (
        isinstance(noise, numbers.Real)
        and not isinstance(noise, bool)
        and math.isfinite(noise)
        and noise > 0
    ):
        raise RecordingError(f"{where}: noise must be a finite number > 0 cm, got {noise!r}")
    try:
        if isinstance(max_segments, bool):
            raise TypeError
        segments = operator.index(max_segments)
    except TypeError:
        segments = 0
    if segments < 1:
        raise RecordingError(f"{where}: max_segments must be an integer >= 1, got {max_segments!r}")
    return t, p, float(noise) if noise is not None else None, segments


def fit_push(
    t,
    positions,
    *,
    noise: float | None = None,
    max_segments: int = 5,
    source: str = "<recording>",
) -> PushFit:
    """Least-squares piecewise-constant-acceleration push through noisy finger positions.

    **Arguments**

    - `t`: `(N,)` sample times, s, strictly increasing (need not be uniform).
    - `positions`: `(N, 2)` finger-centre positions, cm.
    - `noise`: the position noise per coordinate, cm, if known (used by the
      segment-count criterion and the standard errors); else estimated.
    - `max_segments`: the most constant-acceleration segments (default 5: rest, ramp
      up, cruise, ramp down, rest).
    - `source`: the name used in error messages (a file name).

    **Returns** a `PushFit` (the method is in the module docstring). Raises
    `RecordingError`, one line, for fewer than `MIN_FIT_SAMPLES` samples, non-finite
    values, `t` not strictly increasing, or a bad `noise` or `max_segments`.
    """
    t, p, noise, max_segments = _check(t, positions, noise, max_segments, source)
    t0 = float(t[0])
    tau = t - t0
    n = tau.shape[0]
    period = float(np.median(np.diff(tau)))
    end = float(tau[-1] + period)
    gap = MIN_SEGMENT_PERIODS * period
    lo, hi = gap, float(tau[-1]) - gap
    grid = 0.5 * (tau[1:] + tau[:-1])
    grid = grid[:: -(-grid.size // MAX_GRID)]  # the polish makes up for a coarser grid
    n_obs = 2 * n
    floor = n_obs * (_FLOOR * (1.0 + float(np.abs(p).max()))) ** 2

    def criterion(rss, m):
        q = 2 * (m + 2) + (m - 1)
        if noise is not None:
            return rss / noise**2 + q * math.log(n_obs)
        return n_obs * math.log(max(rss, floor) / n_obs) + q * math.log(n_obs)

    criteria = np.full(max_segments, np.inf)
    inner = np.zeros(0)
    fits = {}
    for m in range(1, max_segments + 1):
        if m > 1:
            cand = grid[(grid >= lo) & (grid <= hi)]
            cand = cand[np.all(np.abs(cand[:, None] - inner[None, :]) >= gap, axis=1)]
            if cand.size == 0 or 2 * (m + 2) + (m - 1) >= n_obs:
                break
            trials = np.sort(
                np.concatenate([np.repeat(inner[None], cand.size, 0), cand[:, None]], 1)
            )
            ok = [_feasible(tr, lo, hi, gap) for tr in trials]
            trials = trials[np.array(ok)]
            if trials.shape[0] == 0:
                break
            inner = trials[int(np.argmin(_rss_batch(tau, p, trials, end)))]
            inner = _coordinate_descent(tau, p, inner, end, grid, lo, hi, gap)
        inner, r, coef, design, rss = _polish(tau, p, inner, end, lo, hi, gap)
        criteria[m - 1] = criterion(rss, m)
        fits[m] = (inner, coef, design, rss)
    m = int(np.argmin(criteria)) + 1
    inner, coef, design, rss = fits[m]
    return _result(tau, p, t0, end, inner, coef, design, rss, noise, criteria, source)


def _result(tau, p, t0, end, inner, coef, design, rss, noise, criteria, source) -> PushFit:
    n = tau.shape[0]
    m = inner.size + 1
    edges = np.concatenate([[0.0], inner, [end]])
    durations = np.diff(edges)
    acc = coef[2:]
    lengths = np.diff(np.concatenate([[0.0], inner, [tau[-1]]]))  # inside the samples
    velocities = coef[1] + np.concatenate(
        [np.zeros((1, 2)), np.cumsum(acc[:-1] * lengths[:-1, None], axis=0)]
    )
    mid = velocities + 0.5 * acc * lengths[:, None]
    mean_speed = np.linalg.norm(mid, axis=1)
    ends_speed = np.linalg.norm(velocities + acc * lengths[:, None], axis=1)
    peak = max(float(np.linalg.norm(velocities, axis=1).max()), float(ends_speed.max()))
    change = np.linalg.norm(acc, axis=1) * lengths
    cruise = -1
    if peak > 0:
        ok = (mean_speed >= 0.5 * peak) & (change <= CRUISE_CHANGE * mean_speed)
        if ok.any():
            cruise = int(np.flatnonzero(ok)[np.argmax(lengths[ok])])
    n_obs = 2 * n
    q = 2 * (m + 2) + (m - 1)
    sigma2 = noise**2 if noise is not None else rss / max(n_obs - q, 1)
    if cruise >= 0:
        speed, stderr = _cruise_speed(tau, inner, coef, design, cruise, lengths, sigma2)
    else:
        speed, stderr = math.nan, math.nan
    segments = np.concatenate([durations[:, None], acc], axis=1)
    push = Push(coef[1], segments, position=coef[0], where=f"{source}: fit_push")
    return PushFit(
        push=push,
        t0=t0,
        breakpoints=t0 + inner,
        accelerations=acc,
        velocities=velocities,
        rms=float(math.sqrt(rss / n_obs)),
        cruise=cruise,
        cruise_speed=speed,
        cruise_speed_stderr=stderr,
        criteria=criteria,
        end=float(t0 + tau[-1]),
    )


def _cruise_speed(tau, inner, coef, design, k, lengths, sigma2):
    """Mean speed of segment `k` and its linearised standard error (breakpoints included)."""

    def speed(theta):
        c = theta[: coef.size].reshape(coef.shape)
        e = np.concatenate([[0.0], theta[coef.size :], [tau[-1]]])
        d = np.diff(e)
        v = c[1] + np.sum(c[2 : 2 + k] * d[:k, None], axis=0) + 0.5 * c[2 + k] * d[k]
        return float(np.linalg.norm(v))

    theta = np.concatenate([coef.ravel(), inner])
    # Jacobian of the residuals p - A c: linear columns -A (x) I2, and for each
    # breakpoint +Delta_j max(tau - e_j, 0) (module docstring).
    jac_lin = -np.kron(design, np.eye(2))
    jumps = np.diff(coef[2:], axis=0)
    ramp = np.maximum(tau[:, None] - inner[None, :], 0.0)
    jac_e = [(jumps[j][None, :] * ramp[:, j : j + 1]).ravel() for j in range(inner.size)]
    jac = np.concatenate(
        [jac_lin, np.stack(jac_e, axis=1) if jac_e else np.zeros((2 * tau.size, 0))], axis=1
    )
    cov = sigma2 * np.linalg.pinv(jac.T @ jac)
    grad = np.empty(theta.size)
    for i in range(theta.size):
        h = 1e-6 * (1.0 + abs(theta[i]))
        up, down = theta.copy(), theta.copy()
        up[i] += h
        down[i] -= h
        grad[i] = (speed(up) - speed(down)) / (2.0 * h)
    return speed(theta), float(math.sqrt(max(grad @ cov @ grad, 0.0)))
