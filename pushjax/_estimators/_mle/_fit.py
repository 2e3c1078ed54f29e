r"""The all-samples fit (`mle_fit`): the restart grid, the projected Levenberg–Marquardt
steps, the Laplace covariance and evidence and the delta-method pose; and the Fisher
information of the same data (`mle_information`, the Cramér–Rao bound). Package docs."""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp

from ..._model._dynamics import world_pose
from ..._model._push import finger_motion
from ..._types import Array
from .._least_squares import projected_levenberg_marquardt, traced_once
from ._model import _project, _residual
from ._parameters import (
    SINGULAR_RATIO,
    MLEData,
    MLEStatus,
    _as_data,
    _rest_state,
    _unpack,
    initial_theta,
)

if TYPE_CHECKING:
    from ._estimator import MLEEstimator

__all__ = ["MLEFit", "mle_fit", "mle_information"]


class _Fit(NamedTuple):
    theta: Array
    cost: Array  # Σ r² (chi-square), inf if failed
    jacobian: Array  # (M, P) of the whitened residuals
    states: Array  # (K, 4)
    sensitivity: Array  # (K, 4, P)
    ok: Array
    damping: Array


#: The steps of a fit end early once the best point is stationary: a Gauss–Newton step
#: from it promises to lower χ² by at most this share of it (`projected_levenberg_
#: marquardt(converged_rtol=...)`). At χ² ~ 10³ that is ~1e-7: the point is within
#: ~3e-4 standard errors of the minimum the steps approach.
CONVERGED_RTOL = 1e-10


def _steps(est, data, mask, t1, theta0, damping, iterations) -> _Fit:
    """Up to `iterations` projected Levenberg–Marquardt steps from `theta0`, fewer once
    converged (`CONVERGED_RTOL`)."""

    def residual(theta):
        return _residual(est, theta, data, mask, t1)

    theta, r, J, (states, S), ok, lam, _ = projected_levenberg_marquardt(
        residual,
        _project(est, theta0),
        damping,
        iterations,
        lambda q: _project(est, q),
        aux_jacobian=True,
        converged_rtol=CONVERGED_RTOL,
    )
    cost = jnp.where(ok & jnp.all(jnp.isfinite(r)), jnp.sum(r**2), jnp.inf)
    return _Fit(theta, cost, J, states, S, ok & jnp.isfinite(cost), lam)


def _s0_shifts(est: MLEEstimator) -> Array:
    """Shifts of the restart grid's `s₀` (cm): 0, and with force readings of Coulomb
    contact also ± r·atan μ_c, since the force on the finger points along the normal
    only up to the friction angle (`pushjax.contact_angle`)."""
    if est.measurement == "force" and est.contact == "coulomb":
        angle = jnp.arctan(est.system.contact_mu)
        return est.system.finger_radius * angle * jnp.array([0.0, -1.0, 1.0])
    return jnp.zeros(1)


def _starts(est: MLEEstimator, data: MLEData, theta: Array) -> Array:
    """Restart points `(S·starts + 1, P)`: `u₀` evenly spaced on the edge for each of
    the S shifts of `s₀` (`_s0_shifts`), then `theta`.

    The grid's `s₀` is the first valid reading less the offset (the contact is seen;
    with an `s0_prior` more precise than one reading, the prior's mean), shifted, and
    its other unknowns `theta`'s; a `"full"` grid point starts at rest.
    """
    sys = est.system
    u_grid = sys.u_lo + (sys.u_hi - sys.u_lo) * (jnp.arange(est.starts) + 0.5) / est.starts
    first = jnp.argmax(data.valid)
    s_first = jnp.where(jnp.any(data.valid), data.s[first], theta[0])
    s_first = jnp.where(jnp.isfinite(s_first), s_first, theta[0])
    if "offset" in est.fit:
        s_first = s_first - sys.finger_radius * jnp.deg2rad(_unpack(est, theta)["offset"])
    if est.s0_prior is not None:
        # The prior's mean where it is more precise than one reading.
        reading_std = sys.finger_radius * jnp.deg2rad(est.noise)
        s_first = jnp.where(est.s0_prior[1] < reading_std, est.s0_prior[0], s_first)

    def start(shift, u):
        s0 = s_first + shift
        if est.s0_bounds is not None:
            s0 = jnp.clip(s0, est.s0_bounds[0], est.s0_bounds[1])
        t = theta.at[0].set(s0).at[1].set(u)
        if est.initial == "full":
            t = t.at[: est.order].set(_rest_state(est, s0, u))
        return t

    shifts = _s0_shifts(est)
    grid = jax.vmap(lambda sh: jax.vmap(lambda u: start(sh, u))(u_grid))(shifts)
    return jnp.concatenate([grid.reshape(-1, theta.shape[0]), theta[None]])


#: A restart refines this many of the grid's local minima (and the previous solution).
REFINED_MINIMA = 2


def _profiled_cost(est, data, mask, t1, q) -> Array:
    """χ² at θ = `q` of the samples where `mask`, with a constant shift of the angle
    readings profiled out (inf if the solve fails): a restart grid's cost.

    The grid's s₀ is the first reading, off by the noise: that shifts the whole
    trajectory, and costs as much as a wrong u₀.
    """
    r, (_, ok) = _residual(est, q, data, mask, t1)
    if est.measurement != "force":
        K = data.times.shape[0]
        use = mask & data.valid
        mean = jnp.sum(r[:K]) / jnp.maximum(jnp.sum(use), 1)
        r = r.at[:K].set(jnp.where(use, r[:K] - mean, 0.0))
    return jnp.where(ok & jnp.all(jnp.isfinite(r)), jnp.sum(r**2), jnp.inf)


def _restart(est, data, mask, t1, theta, iterations) -> tuple[_Fit, Array]:
    """A restart: the cost on the grid of `_starts` (vmapped, no derivatives), then
    `iterations` steps from the grid's `REFINED_MINIMA` lowest local minima in
    u₀ and from `theta`, one after the other. The most likely fit wins.

    Returns `(fit, grid_cost, ends, costs)`: the winner, the grid's costs, and each
    refined start's end point `(R, P)` and cost `(R,)` (`_refine`). The grid separates
    the basins on either side of the fold; refining only its minima keeps a restart to
    a few fits.
    """
    points, grid_cost = _restart_points(est, data, mask, t1, theta)
    count = points.shape[0]
    fit, ends, costs = _refine(est, data, mask, t1, points, count, est.damping, iterations)
    return fit, grid_cost, ends, costs


def _restart_points(est, data, mask, t1, theta) -> tuple[Array, Array]:
    """The grid of a restart (`_restart`): its starting points `(REFINED_MINIMA + 1, P)`
    (the grid's lowest local minima in u₀, then `theta`) and the grid's costs."""
    starts = _starts(est, data, theta)
    grid = starts[:-1]
    grid_cost = jax.vmap(lambda q: _profiled_cost(est, data, mask, t1, q))(grid)
    # Local minima in u₀, along each row of one s₀ shift.
    rows = grid_cost.reshape(-1, est.starts)
    edge = jnp.full((rows.shape[0], 1), jnp.inf)
    left = jnp.concatenate([edge, rows[:, :-1]], axis=1)
    right = jnp.concatenate([rows[:, 1:], edge], axis=1)
    minima = jnp.where((rows <= left) & (rows <= right), rows, jnp.inf).reshape(-1)
    chosen = jnp.argsort(minima)[:REFINED_MINIMA]
    # Where fewer minima exist, the next lowest grid points stand in (never an inf pick).
    chosen = jnp.where(
        jnp.isfinite(minima[chosen]), chosen, jnp.argsort(grid_cost)[:REFINED_MINIMA]
    )
    return jnp.concatenate([grid[chosen], theta[None]]), grid_cost


def _refine(est, data, mask, t1, points, count, damping, iterations) -> _Fit:
    """`_steps` from each of the first `count` rows of `points` in turn (`count` may be
    traced: the on-line updates refine one point, their restarts all of them); the
    lowest cost wins, the first of equal ones (as `argmin`). Returns `(fit, ends,
    costs)`: the winning `_Fit`, and every start's end point `(R, P)` and cost `(R,)`
    (R = `points.shape[0]`; rows past `count` hold their start and an inf cost).

    One loop over the starts, so that a program holds one copy of the residual's
    forward-mode derivatives (the largest part of a fit's program) however many
    starts it refines: the on-line estimator's restarts and its warm updates share it.
    """
    steps, placeholder = traced_once(
        lambda p: _steps(est, data, mask, t1, p, damping, iterations), points[0]
    )

    def body(k, carry):
        best, ends, costs = carry
        fit = steps(points[k])
        take = (k == 0) | (fit.cost < best.cost)
        best = jax.tree.map(lambda a, b: jnp.where(take, a, b), fit, best)
        return best, ends.at[k].set(fit.theta), costs.at[k].set(fit.cost)

    costs = jnp.full(points.shape[0], jnp.inf)
    return jax.lax.fori_loop(0, count, body, (placeholder, points, costs))


def _covariance(jacobian: Array) -> tuple[Array, Array]:
    """Σ = (JᵀJ)⁻¹ by eigendecomposition of the unit-diagonal scaling of JᵀJ, and whether
    JᵀJ is singular.

    A singular JᵀJ gives Σ = inf everywhere (no bound on what is not seen).
    """
    return _inverse_information(jacobian.T @ jacobian)


def _inverse_information(H: Array) -> tuple[Array, Array]:
    """`_covariance` from the information H = JᵀJ `(P, P)` itself."""
    # Scaled to unit diagonal first, so that the test does not depend on the units of
    # the unknowns (dyn against cm); a zero column (an unknown not seen) is singular.
    d = jnp.diag(H)
    seen = jnp.all(d > 0) & jnp.all(jnp.isfinite(H))
    scale = 1.0 / jnp.sqrt(jnp.where(seen, d, 1.0))
    w, V = jnp.linalg.eigh(H * scale[:, None] * scale[None, :])
    singular = (
        ~seen | ~(w[0] > SINGULAR_RATIO * jnp.maximum(w[-1], 0.0)) | ~jnp.all(jnp.isfinite(w))
    )
    w_safe = jnp.where(singular, 1.0, w)
    cov = scale[:, None] * ((V / w_safe) @ V.T) * scale[None, :]
    return jnp.where(singular, jnp.inf, cov), singular


def _state_std(sensitivity: Array, cov: Array) -> Array:
    """Delta-method standard errors `(..., 4)` of states with sensitivities `(..., 4, P)`."""
    var = jnp.einsum(
        "...ip,pq,...iq->...i", sensitivity, jnp.where(jnp.isfinite(cov), cov, 0.0), sensitivity
    )
    finite = jnp.all(jnp.isfinite(cov))
    return jnp.where(finite, jnp.sqrt(jnp.maximum(var, 0.0)), jnp.inf)


def _fit_status(est: MLEEstimator, fit: _Fit, singular) -> Array:
    return _status(est, fit.theta, fit.ok, singular)


def _status(est: MLEEstimator, theta: Array, ok, singular) -> Array:
    """`MLEStatus` flags of an estimate θ (package docs, "Status")."""
    sys = est.system
    u0 = theta[1]
    at_bound = (u0 <= sys.u_lo) | (u0 >= sys.u_hi)
    if est.s0_bounds is not None:
        at_bound = at_bound | (theta[0] <= est.s0_bounds[0]) | (theta[0] >= est.s0_bounds[1])
    flags = jnp.where(at_bound, int(MLEStatus.AT_BOUND), 0)
    flags = flags | jnp.where(singular, int(MLEStatus.ILL_CONDITIONED), 0)
    return jnp.where(ok, flags, int(MLEStatus.FAILED)).astype(jnp.int32)


class MLEFit(NamedTuple):
    """The result of `mle_fit` (all samples), with its Laplace uncertainty.

    - `theta`, `theta_std`: the estimate of θ (`MLEEstimator.parameter_names`) and its
      standard errors; `covariance`: Σ `(P, P)` (inf if singular).
    - `states`, `states_std`: `(K, 4)` the fitted trajectory `(s, u, ω, v_T)` at the
      sample times and its standard errors.
    - `pose`, `pose_std`: `(K, 3)` the object's world pose `(x, y, θ)` (cm, rad,
      `pushjax.world_pose`) along the fit, and its standard errors.
    - `cost`: $\\lVert r\\rVert^2$ at the estimate (χ² of the whitened residuals);
      `num_residuals`: the count of residuals that entered it.
    - `log_evidence`: the Laplace approximation of $\\log p(\\text{data})$ with a
      uniform prior of $u_0$ on the edge (flat for the other unknowns; constants
      common to every edge of one object dropped; see `pushjax.mle_edge_bank`).
    - `start_cost`: the cost at each point of the restart's grid of u₀ (`starts`; for
      force readings of Coulomb contact, three rows of s₀, `_s0_shifts`, one after the other);
      `refined_theta` `(R, P)`, `refined_cost` `(R,)`: where each refined start
      ended and its cost (the grid's `REFINED_MINIMA` lowest local minima, then
      `estimate0`'s start): other basins the data may not rule out;
      `status`: `MLEStatus`.
    """

    theta: Array
    theta_std: Array
    covariance: Array
    states: Array
    states_std: Array
    pose: Array
    pose_std: Array
    cost: Array
    num_residuals: Array
    log_evidence: Array
    start_cost: Array
    refined_theta: Array
    refined_cost: Array
    status: Array


def _pose(est: MLEEstimator, times, states, sensitivity, cov):
    p_F = jax.vmap(lambda t: finger_motion(est.push, t)[0])(times)

    def pose(x, p):
        return world_pose(est.system, x, p)

    poses = jax.vmap(pose)(states, p_F)
    dpose = jax.vmap(jax.jacfwd(pose))(states, p_F)  # (K, 3, 4)
    pose_sens = jnp.einsum("kij,kjp->kip", dpose, sensitivity)
    return poses, _state_std(pose_sens, cov)


def _log_evidence(est: MLEEstimator, fit: _Fit, cov: Array, singular) -> Array:
    """The Laplace log-evidence of a fit (see `mle_edge_bank`); -inf if it failed."""
    return _laplace_log_evidence(est, fit.cost, fit.ok, cov, singular)


def _laplace_log_evidence(est: MLEEstimator, cost, ok, cov: Array, singular) -> Array:
    """`_log_evidence` of a χ² `cost` and covariance `cov` `(P, P)`."""
    length = est.system.u_hi - est.system.u_lo
    P = cov.shape[0]
    _, logdet = jnp.linalg.slogdet(jnp.where(singular, jnp.eye(P), cov))
    log_z = -0.5 * cost + 0.5 * P * jnp.log(2 * jnp.pi) + 0.5 * logdet - jnp.log(length)
    return jnp.where(ok & ~singular, log_z, -jnp.inf)


def mle_fit(est: MLEEstimator, data: MLEData, estimate0: Array) -> MLEFit:
    """The maximum-likelihood fit to every valid sample of `data` (a restart; package docs).

    **Arguments**

    - `est`: the `MLEEstimator` (its unknowns, measurement model and solver settings).
    - `data`: the readings, an `MLEData` (or a tuple of its fields).
    - `estimate0`: `(n,)` or `(4,)` an initial state, one of the starting points (with
      the estimator's nominal parameters); non-finite: at rest mid-edge.

    **Returns** an `MLEFit`. Pure and single-sample: vmap it over recordings.
    """
    data = _as_data(data)
    theta0 = initial_theta(est, _finite_start(est, estimate0))
    t1 = data.times[-1]
    mask = jnp.ones(data.times.shape, bool)
    fit, grid_cost, ends, end_costs = _restart(est, data, mask, t1, theta0, est.final_iterations)
    cov, singular = _covariance(fit.jacobian)
    theta_std = jnp.where(
        singular, jnp.inf, jnp.sqrt(jnp.maximum(jnp.diag(jnp.where(singular, 0.0, cov)), 0.0))
    )
    states_std = _state_std(fit.sensitivity, cov)
    pose, pose_std = _pose(est, data.times, fit.states, fit.sensitivity, cov)
    used = _num_residuals(est, data)
    log_evidence = _log_evidence(est, fit, cov, singular)
    return MLEFit(
        theta=fit.theta,
        theta_std=theta_std,
        covariance=cov,
        states=fit.states,
        states_std=states_std,
        pose=pose,
        pose_std=pose_std,
        cost=fit.cost,
        num_residuals=used,
        log_evidence=log_evidence,
        start_cost=grid_cost,
        refined_theta=ends,
        refined_cost=end_costs,
        status=_fit_status(est, fit, singular),
    )


def mle_information(est: MLEEstimator, data: MLEData, theta: Array) -> tuple[Array, Array]:
    r"""The Fisher information of θ and the Cramér–Rao standard deviations of the states.

    **Arguments:** `est` (the `MLEEstimator`: its unknowns and noise model), `data`
    (`MLEData`), `theta` `(P,)` the point (e.g. `initial_theta(est, true_x0)`).

    For Gaussian readings the information of the data `data` (its times and `valid`
    masks; the readings' values do not enter) about θ is $F = J^\top J$ with $J$ the
    whitened residuals' Jacobian at `theta` (e.g. the truth). Any unbiased estimate of
    the state at the sample times has a standard deviation of at least
    $\sqrt{\operatorname{diag}(S F^{-1} S^\top)}$, with $S = \partial x(t_i)/\partial\theta$.

    **Returns** `(F (P, P), std (K, 4))`; `std` is inf where $F$ is singular.
    """
    data = _as_data(data)
    mask = jnp.ones(data.times.shape, bool)

    def outputs(q):
        r, (states, _) = _residual(
            est, q, data._replace(s=jnp.zeros_like(data.s)), mask, data.times[-1]
        )
        return r, states

    J, S = jax.jacfwd(outputs)(jnp.asarray(theta, dtype=float))
    cov, _ = _covariance(J)
    return J.T @ J, _state_std(S, cov)


def _num_residuals(est: MLEEstimator, data: MLEData) -> Array:
    """The number of readings that enter the likelihood (a force reading counts 2)."""
    count = jnp.zeros((), jnp.int32)
    if est.measurement in ("angle", "both"):
        count = count + jnp.sum(data.valid)
    if est.measurement in ("force", "both"):
        raw_valid = data.valid if data.raw_valid is None else data.raw_valid
        count = count + 2 * jnp.sum(raw_valid)
    if est.offset_prior is not None:
        count = count + 2
    if est.s0_prior is not None:
        count = count + 1
    return count


def _finite_start(est: MLEEstimator, estimate0: Array) -> Array:
    """`estimate0` as an `(n,)` state; a non-finite one becomes at rest mid-edge."""
    x = jnp.asarray(estimate0, dtype=float)[: est.order]
    mid = 0.5 * (est.system.u_lo + est.system.u_hi)
    rest = _rest_state(est, est.system.finger_radius * jnp.pi / 2, mid)
    return jnp.where(jnp.all(jnp.isfinite(x)), x, rest)


def _posterior(log_z: Array) -> Array:
    """Softmax of log-evidences over the leading axis; uniform if none is finite."""
    finite = jnp.isfinite(log_z)
    top = jnp.max(jnp.where(finite, log_z, -jnp.inf), axis=0)
    top = jnp.where(jnp.isfinite(top), top, 0.0)
    weights = jnp.where(finite, jnp.exp(log_z - top), 0.0)
    total = jnp.sum(weights, axis=0)
    uniform = jnp.full_like(log_z, 1.0 / log_z.shape[0])
    return jnp.where(total > 0, weights / jnp.where(total > 0, total, 1.0), uniform)
