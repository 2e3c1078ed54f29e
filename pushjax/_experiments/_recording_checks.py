r"""Checks of a recorded push's estimate that its own fit cannot see: the flags of
`pushjax estimate` (`PushEstimate.status`), each with a sentence saying why.

A maximum-likelihood fit converges to *something* on almost any data; whether the
answer means anything is a separate question. Each check below is a statement about
the estimate and the data that a careful user would make by hand, with a stated
threshold:

- **`not_identified`**: a parameter is not determined by the data. Its standard error
  exceeds the range the quantity can take (`PARAMETER_RANGES`: u₀ the edge's length,
  s₀ the half of the fingertip that can touch, a friction coefficient or a gain its
  own value, the pressure share 1, the bias the force that the push exerts, the
  rotation π), it sits on a bound of its box (u₀ at an end of the edge, to
  `END_TOLERANCE` of its length; μ at 0, the
  pressure share at 0 or 1), or the fit's information matrix is singular
  (`MLEStatus.ILL_CONDITIONED`). The u₀ of a push through the centre of mass, or μ_c
  while the contact never slides, end here.
- **`model_mismatch`**: the residuals do not match the noise model. The fit assumes
  white force noise; its standard errors are right only if the residuals are
  uncorrelated in time. The long-run variance ratio
  $$\tau = 1 + 2\sum_{k=1}^{L}\Bigl(1 - \frac{k}{L+1}\Bigr)\rho_k$$
  (Bartlett's window over lags up to `LAG_WINDOW` s, $\rho_k$ the residuals'
  autocorrelation; Newey and West, Econometrica 1987) is the factor by which the
  variance of a slowly varying estimate exceeds its white-noise value. A narrow-band
  vibration much faster than the push leaves τ near or below 1; a force trend that the
  model misses (a wrong start, an unmodelled pressure or friction) makes the residuals
  correlated over the whole push and τ large. The standard errors are multiplied by
  $\sqrt{\max(1, \tau)}$ (`stderr_inflation`), and τ above `MISMATCH_TAU` (4: standard
  errors at least doubled) is flagged.
- **`short_window`**: the fit used far fewer samples than the push holds: valid force
  readings in the window fewer than `SHORT_FRACTION` (½) of the samples during which
  the finger moves (dropouts, a window cut short by the finger's speed profile).
- **`left_contact`**: the fitted trajectory leaves the contact model before the window
  ends: the contact reaches an end of the edge, or the model's normal force falls to
  `SEPARATION_FRACTION` (2 %) of its median (the finger separates), before the last
  sample.
- **`ambiguous`**: another local minimum of the cost, away from the estimate's u₀ by
  more than two cells of the restart grid, has a cost within `AMBIGUITY_CHI2` (9,
  three standard deviations) of the estimate's, after dividing the difference by
  max(1, τ) (a likelihood ratio of correlated residuals counts for less): the data
  cannot tell the two contacts apart, and both are reported
  (`PushEstimate.alternatives`). The minima are the fit's refined starts
  (`MLEFit.refined_theta`, `refined_cost`: `refined_alternatives`) and the restart
  grid's own local minima (unrefined, so their costs are upper bounds:
  `ambiguous_minima`). It also fires when the noise refit moved u₀ by more than two
  cells from the first fit's (`pushjax.estimate_recording`): a basin that the noise
  model's details choose is not one the data choose.
- `at_bound`, `ill_conditioned` and `failed` are `MLEStatus`'s own flags.

`ok` means that none of these fired.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "AMBIGUITY_CHI2",
    "LAG_WINDOW",
    "MISMATCH_TAU",
    "SEPARATION_FRACTION",
    "SHORT_FRACTION",
    "ambiguous_minima",
    "contact_left",
    "refined_alternatives",
    "long_run_variance_ratio",
    "on_edge_end",
    "unidentified_parameters",
]

#: The longest lag of the long-run variance ratio τ, s.
LAG_WINDOW = 0.2
#: τ above this is `model_mismatch` (the white-noise standard errors are at least
#: halved of their honest size).
MISMATCH_TAU = 4.0
#: Fewer valid readings than this share of the samples while the finger moves is
#: `short_window`.
SHORT_FRACTION = 0.5
#: A model normal force below this share of its median is a separation.
SEPARATION_FRACTION = 0.02
#: A second grid minimum within this χ² of the estimate's cost is `ambiguous`.
AMBIGUITY_CHI2 = 9.0
#: u₀ within this share of the edge's length of one of its ends sits on its bound (the
#: projected steps stop a few µm short of the end, where `MLEStatus.AT_BOUND` does not
#: fire).
END_TOLERANCE = 1e-3

#: What "larger than the quantity's own range" means for each reported parameter
#: (module docs): a function of `(value, edge_length, finger_radius, force_scale)`.
PARAMETER_RANGES = {
    "u0": lambda v, length, r, force: length,
    "s0": lambda v, length, r, force: math.pi * r,
    "mu": lambda v, length, r, force: abs(v),
    "mu_c": lambda v, length, r, force: abs(v),
    "pressure": lambda v, length, r, force: 1.0,
    "bias_x": lambda v, length, r, force: force,
    "bias_y": lambda v, length, r, force: force,
    "rotation": lambda v, length, r, force: math.pi,
    "gain_x": lambda v, length, r, force: abs(v),
    "gain_y": lambda v, length, r, force: abs(v),
}
#: Box bounds where a parameter "sits on its bound" (value within 1e-9 of it).
_BOUNDS = {"mu": (0.0, None), "mu_c": (0.0, None), "pressure": (0.0, 1.0)}


def long_run_variance_ratio(residuals, valid, period: float, lag_window: float = LAG_WINDOW):
    r"""τ of the module docs for residuals `(K, d)` (any units), averaged over the `d`
    components; samples where `valid` is False are left out (their products too).

    **Arguments:** `residuals` `(K, d)`, `valid` `(K,)`, `period` the sample period (s),
    `lag_window` the longest lag (s). **Returns** τ (float; 1 with too few samples).
    """
    r = np.asarray(residuals, float)
    valid = np.asarray(valid, bool)
    if r.ndim == 1:
        r = r[:, None]
    if valid.sum() < 3:
        return 1.0
    lags = max(1, int(round(lag_window / period)))
    lags = min(lags, int(valid.sum()) // 2)
    ratios = []
    for j in range(r.shape[1]):
        x = np.where(valid, r[:, j] - r[valid, j].mean(), 0.0)
        c0 = float(np.sum(x * x) / valid.sum())
        if not c0 > 0:
            continue
        s = 1.0
        for k in range(1, lags + 1):
            both = valid[k:] & valid[:-k]
            if both.sum() == 0:
                continue
            rho = float(np.sum(x[k:] * x[:-k]) / both.sum()) / c0
            s += 2.0 * (1.0 - k / (lags + 1)) * rho
        ratios.append(s)
    return float(np.max(ratios)) if ratios else 1.0


def unidentified_parameters(params, edge_length, finger_radius, force_scale) -> list[str]:
    """The `not_identified` sentences of `params` (`{name: (value, stderr)}`): one per
    parameter whose standard error is not finite or exceeds its range
    (`PARAMETER_RANGES`), or that sits on a bound. Empty when all are identified."""
    out = []
    for name, (value, std) in params.items():
        scale = PARAMETER_RANGES.get(name)
        if scale is None:
            continue
        limit = scale(value, edge_length, finger_radius, force_scale)
        if not math.isfinite(std):
            out.append(f"{name}: no standard error (the data do not determine it)")
        elif std > limit:
            out.append(
                f"{name}: standard error {std:.3g} exceeds its range {limit:.3g}"
                + (" (the edge's length)" if name == "u0" else "")
            )
        lo, hi = _BOUNDS.get(name, (None, None))
        if (lo is not None and value <= lo + 1e-9) or (hi is not None and value >= hi - 1e-9):
            out.append(f"{name} = {value:.3g} sits on its bound")
    return out


def on_edge_end(u0, u_lo, u_hi) -> bool:
    """Whether u₀ sits on an end of the edge `[u_lo, u_hi]`: within `END_TOLERANCE` of
    its length."""
    return bool(min(u0 - u_lo, u_hi - u0) <= END_TOLERANCE * (u_hi - u_lo))


def contact_left(u, u_lo, u_hi, normal_force) -> str | None:
    """The `left_contact` sentence of a fitted trajectory, or None.

    `u` `(K,)` the contact along the edge (cm), `u_lo`, `u_hi` the edge's ends, and
    `normal_force` `(K,)` the model's normal force (any units, positive pushing): the
    trajectory leaves the model when `u` reaches an end (within 1e-6 cm) or the force
    falls below `SEPARATION_FRACTION` of its median, before the last sample.
    """
    u = np.asarray(u, float)
    f = np.asarray(normal_force, float)
    tol = 1e-6
    at_end = np.flatnonzero((u <= u_lo + tol) | (u >= u_hi - tol))
    if at_end.size and at_end[0] < u.size - 1:
        return f"the fitted contact reaches an end of the edge at sample {int(at_end[0])} of {u.size}"
    median = float(np.median(np.abs(f)))
    if median > 0:
        low = np.flatnonzero(f < SEPARATION_FRACTION * median)
        if low.size and low[0] < f.size - 1:
            return (
                f"the fitted normal force vanishes (the finger separates) at sample "
                f"{int(low[0])} of {f.size}"
            )
    return None


def refined_alternatives(u_ends, costs, best_u, best_cost, cell, tau=1.0):
    """Other contacts the data cannot rule out among a fit's refined starts: `(u₀,
    Δχ²)` of the ends `u_ends` `(R,)` (cm) with finite `costs` `(R,)` more than two grid
    cells (`cell`, cm) from `best_u` and from each other, whose cost difference to
    `best_cost`, divided by max(1, `tau`), is below `AMBIGUITY_CHI2` (the lowest of
    each group of ends within two cells)."""
    found = []
    order = np.argsort(np.asarray(costs, float))
    for i in order:
        u, cost = float(u_ends[i]), float(costs[i])
        if not np.isfinite(cost) or abs(u - best_u) <= 2 * cell + 1e-12:
            continue
        if any(abs(u - v) <= 2 * cell + 1e-12 for v, _ in found):
            continue
        delta = cost - best_cost
        if delta / max(1.0, tau) < AMBIGUITY_CHI2:
            found.append((u, float(delta)))
    return found


def ambiguous_minima(
    start_cost, u_grid, best_u, best_cost, cell, tau=1.0
) -> list[tuple[float, float]]:
    """Other contacts the data cannot rule out: `(u₀, Δχ²)` of the restart grid's local
    minima more than two grid cells from `best_u` whose cost difference to `best_cost`,
    divided by max(1, `tau`), is below `AMBIGUITY_CHI2`.

    **Arguments:** `start_cost` `(S, n)` the grid's costs (a row per shift of s₀),
    `u_grid` `(n,)` its u₀, `best_u` and `best_cost` the estimate's, `cell` the
    grid's spacing (cm), `tau` the residuals' long-run variance ratio.
    """
    costs = np.asarray(start_cost, float)
    u_grid = np.asarray(u_grid, float)
    if costs.ndim == 1:
        costs = costs[None]
    best = np.min(costs, axis=0)  # the best s₀ shift at each u₀
    found = []
    for i in range(best.size):
        left = best[i - 1] if i > 0 else np.inf
        right = best[i + 1] if i + 1 < best.size else np.inf
        if not (np.isfinite(best[i]) and best[i] <= left and best[i] <= right):
            continue
        if abs(u_grid[i] - best_u) <= 2 * cell + 1e-12:
            continue
        delta = float(best[i] - best_cost)
        if delta / max(1.0, tau) < AMBIGUITY_CHI2:
            found.append((float(u_grid[i]), delta))
    return found
