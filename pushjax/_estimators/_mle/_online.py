r"""On-line use (`mle_estimate`): updates every `update_interval`, by refits or by
linearisation, and the on-line edge bank (package docs, "Online use")."""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..._errors import InputError
from ..._types import Array
from .._base import EstimatorRun, EstimatorStatus
from .._least_squares import marquardt_step
from ._fit import (
    REFINED_MINIMA,
    _covariance,
    _finite_start,
    _fit_status,
    _inverse_information,
    _laplace_log_evidence,
    _log_evidence,
    _posterior,
    _profiled_cost,
    _refine,
    _restart_points,
    _s0_shifts,
    _starts,
    _state_std,
    _status,
)
from ._model import _model, _project, _residual
from ._parameters import (
    LINEARISED_DAMPING,
    LINEARISED_RESTARTS,
    MLEData,
    MLEStatus,
    _as_data,
    initial_theta,
)

if TYPE_CHECKING:
    from ._estimator import MLEEstimator

__all__ = ["MLEDetails", "mle_estimate"]


def update_indices(est: MLEEstimator, num_samples: int) -> np.ndarray:
    """The sample index of each on-line update: every `update_interval` samples, and the
    last sample (static)."""
    step = est.update_interval
    count = max(1, -(-(num_samples - 1) // step))
    return np.minimum(step * np.arange(1, count + 1), num_samples - 1)


def _num_solves(est: MLEEstimator, restart: np.ndarray) -> int:
    """Model solves of an on-line run: each start of a restart evaluates its start and
    one candidate per step, as does each warm update; plus the prior's solve."""
    restarts = int(np.sum(restart))
    warm = restart.size - restarts
    per_restart = est.starts + (REFINED_MINIMA + 1) * (est.restart_iterations + 1)
    final = (REFINED_MINIMA + 1) * (est.final_iterations - est.restart_iterations)
    return restarts * per_restart + final + warm * (est.iterations + 1) + 1


class MLEDetails(NamedTuple):
    """The MLE's own diagnostics of an on-line run (`EstimatorRun.details`).

    - `theta`, `theta_std`: the last update's estimate of θ and its standard errors.
    - `update_index`: `(U,)` the sample index of each update; `update_theta`: `(U, P)`
      the estimate after each; `update_cost`: `(U,)` its χ²; `update_log_evidence`:
      `(U,)` its Laplace log-evidence (`mle_edge_bank`); `update_status`: `(U,)`
      `MLEStatus` flags.
    - `edge_probabilities`: `(E,)` the posterior of each hypothesised edge at the last
      update (`MLEEstimator.edges`), or None for a known edge.
    """

    theta: Array
    theta_std: Array
    update_index: Array
    update_theta: Array
    update_cost: Array
    update_log_evidence: Array
    update_status: Array
    edge_probabilities: Array | None = None


def mle_estimate(est: MLEEstimator, data: MLEData, estimate0: Array) -> EstimatorRun:
    """On-line maximum-likelihood estimates at every sample of `data` (package docs).

    **Arguments:** `est` (the `MLEEstimator`), `data` (`MLEData`), `estimate0` `(n,)`
    the initial estimate: the model is run from it until the first update, and it is
    a starting point of the first restart.

    With `est.edges`, the edge bank on-line: one run per hypothesised edge (vmapped,
    each started at rest mid-edge), and at each sample the run of the edge with the
    highest Laplace evidence at the latest update; `EstimatorRun.edge` is the edge
    chosen at the end, `details.edge_probabilities` the posterior there. Otherwise:

    Updates at `update_indices`: each fits the samples up to its index (a restart at
    the first, at updates 2ᵏ and at the last; otherwise `iterations` steps from the
    previous solution) and predicts to the next update. Returns an `EstimatorRun`
    with the estimates `(K, 4)`, their standard errors `std` (the delta method on
    each update's Laplace covariance), `MLEStatus` flags in `flags` (of the last
    update, plus `FAILED` if any update failed), and `MLEDetails`. Pure and
    single-sample: vmap it over trials.
    """
    if est.contact == "coulomb" and est.online == "refit":
        raise InputError(
            "mle.contact: the refit on-line updates need contact 'frictionless' or "
            "'rolling'; update Coulomb contact with online='linearised', or fit it with "
            "pushjax.mle_fit or pushjax.mle_edge_bank"
        )
    data = _as_data(data)
    if est.edges is not None:
        return _bank_estimate(est, data)
    return _online_run(est, data, estimate0)


def _online(est: MLEEstimator, data: MLEData, estimate0: Array) -> EstimatorRun:
    """`mle_estimate` on the known edge `est.system.edge` (whatever `est.edges` says)."""
    K = data.times.shape[0]
    idx = update_indices(est, K)
    U = idx.shape[0]
    step = est.update_interval
    restart = np.isin(np.arange(U), _restart_updates(U))
    x0 = _finite_start(est, estimate0)
    theta0 = initial_theta(est, x0)
    sample = jnp.arange(K)
    ahead = np.minimum(idx + step, K - 1)

    def update(carry, xs):
        theta, lam, last_ok = carry
        j, j_ahead, is_restart, iterations = xs
        mask = sample <= j
        t1 = data.times[j_ahead]
        # A restart refines the grid's minima and θ (`_restart`), an update θ alone; one
        # `_refine` serves both, so the program holds one copy of the fit's derivatives.
        def start(points, count, damping, n):  # one dtype for either branch of the cond
            i32 = jnp.int32
            return points, jnp.asarray(count, i32), jnp.asarray(damping, float), jnp.asarray(n, i32)

        points, count, damping, n = jax.lax.cond(
            is_restart,
            lambda: start(
                _restart_points(est, data, mask, t1, theta)[0],
                REFINED_MINIMA + 1,
                est.damping,
                iterations,
            ),
            lambda: start(
                jnp.broadcast_to(theta, (REFINED_MINIMA + 1, theta.shape[0])),
                1,
                lam,
                est.iterations,
            ),
        )
        fit, _, _ = _refine(est, data, mask, t1, points, count, damping, n)
        cov, singular = _covariance(fit.jacobian)
        pad = jnp.concatenate([fit.states, jnp.broadcast_to(fit.states[-1], (step, 4))])
        sens = jnp.concatenate(
            [
                fit.sensitivity,
                jnp.broadcast_to(fit.sensitivity[-1], (step, *fit.sensitivity.shape[1:])),
            ]
        )
        states = jax.lax.dynamic_slice_in_dim(pad, j, step)
        std = _state_std(jax.lax.dynamic_slice_in_dim(sens, j, step), cov)
        status = _fit_status(est, fit, singular)
        # A failed update keeps the previous solution (and its damping).
        new_theta = jnp.where(fit.ok, fit.theta, theta)
        new_lam = jnp.where(fit.ok, jnp.where(is_restart, lam, fit.damping), lam)
        out = (
            states,
            std,
            new_theta,
            jnp.where(fit.ok, jnp.sqrt(jnp.diag(jnp.where(singular, jnp.inf, cov))), jnp.inf),
            fit.cost,
            _log_evidence(est, fit, cov, singular),
            status,
            fit.ok,
        )
        return (new_theta, new_lam, fit.ok), out

    carry0 = (theta0, est.damping, jnp.asarray(True))
    # The last update is the all-samples fit: its restart takes `final_iterations`.
    iterations = np.where(np.arange(U) == U - 1, est.final_iterations, est.restart_iterations)
    xs = (jnp.asarray(idx), jnp.asarray(ahead), jnp.asarray(restart), jnp.asarray(iterations))
    _, (states_u, std_u, thetas, theta_std, costs, log_z, status_u, oks) = jax.lax.scan(
        update, carry0, xs
    )
    # The prior: the model run from the initial estimate, before the first update.
    prior_states, _, _, _, prior_ok = _model(est, theta0, data.times, data.times[idx[0]])
    which = jnp.searchsorted(jnp.asarray(idx), sample, side="right") - 1
    offset = sample - jnp.asarray(idx)[jnp.maximum(which, 0)]
    from_update = states_u[jnp.maximum(which, 0), jnp.clip(offset, 0, step - 1)]
    std_update = std_u[jnp.maximum(which, 0), jnp.clip(offset, 0, step - 1)]
    before = (which < 0)[:, None]
    states = jnp.where(before, prior_states, from_update)
    std = jnp.where(before, jnp.inf, std_update)
    any_failed = ~jnp.all(oks) | ~prior_ok
    # Estimates of a failed update hold its previous solution's prediction: mark FAILED.
    flags = status_u[-1] | jnp.where(any_failed, int(MLEStatus.FAILED), 0)
    finite = jnp.all(jnp.isfinite(states))
    states = jnp.where(finite, states, 0.0)
    failed = any_failed | ~finite
    return EstimatorRun(
        states=states,
        status=jnp.where(failed, int(EstimatorStatus.FAILED), 0).astype(jnp.int32),
        flags=(flags | jnp.where(failed, int(MLEStatus.FAILED), 0)).astype(jnp.int32),
        num_steps=jnp.asarray(_num_solves(est, restart), jnp.int32),
        details=MLEDetails(
            theta=thetas[-1],
            theta_std=theta_std[-1],
            update_index=jnp.asarray(idx),
            update_theta=thetas,
            update_cost=costs,
            update_log_evidence=log_z,
            update_status=status_u,
        ),
        std=std,
    )


def _online_run(est: MLEEstimator, data: MLEData, estimate0: Array) -> EstimatorRun:
    """`mle_estimate` on the known edge `est.system.edge`, updated as `est.online` says."""
    if est.online == "linearised":
        return _linearised(est, data, estimate0)
    return _online(est, data, estimate0)


def _restart_updates(num_updates: int) -> np.ndarray:
    """The on-line updates that restart (refit) or re-linearise (linearised): the first,
    those numbered 2ᵏ − 1 and the last (static)."""
    U = num_updates
    return np.array([k for k in range(U) if k == 0 or k == U - 1 or (k + 1) & k == 0])


def _residual_samples(est: MLEEstimator, K: int) -> np.ndarray:
    """The sample index of each entry of `_residual`'s r (static): angle readings one per
    sample, force readings two, and -1 for the priors' (always counted)."""
    parts = []
    if est.measurement in ("angle", "both"):
        parts.append(np.arange(K))
    if est.measurement in ("force", "both"):
        parts.append(np.repeat(np.arange(K), 2))
    if est.offset_prior is not None:
        parts.append(np.full(2, -1))
    if est.s0_prior is not None:
        parts.append(np.full(1, -1))
    return np.concatenate(parts)


def _linearisation(est: MLEEstimator, data: MLEData, theta: Array, t1):
    """The model linearised at θ: `(r, J, states, sensitivity, ok)`, the whitened
    residuals of every sample `(M,)` (0 where invalid) and their Jacobian `(M, P)`, the states
    `(K, 4)` and their sensitivities `(K, 4, P)`, solved on `[0, t1]` (one forward-mode
    pass through one solve)."""
    mask = jnp.ones(data.times.shape[0], bool)

    def f(q):
        r, (states, ok) = _residual(est, q, data, mask, t1)
        return (r, states), (r, states, ok)

    (J, S), (r, states, ok) = jax.jacfwd(f, has_aux=True)(theta)
    # Only the solve decides `ok`: a non-finite reading spoils the updates from its
    # sample on (through the cumulative sums), never the earlier ones.
    ok = ok & jnp.all(jnp.isfinite(states)) & jnp.all(jnp.isfinite(S))
    return r, jnp.where(ok, J, 0.0), states, jnp.where(ok, S, 0.0), ok


def _linearised(est: MLEEstimator, data: MLEData, estimate0: Array) -> EstimatorRun:
    r"""`mle_estimate` by linearised updates (`online="linearised"`; package docs).

    At the re-linearisation updates (updates 2ᵏ − 1 up to half the data, and the last)
    θ_lin is the latest estimate (at the first `LINEARISED_RESTARTS` of them, the
    lowest cost of it and a restart's grid, on the data up to the third of them), and
    one forward-mode solve gives the
    residuals $r_i$ and Jacobian $J_i$ of every sample at θ_lin, up to the horizon of
    the next re-linearisation. Each update k until then is the Gauss–Newton step
    $\hat\theta_k = \theta_\text{lin} - H_k^{-1} b_k$ with
    $H_k = \sum_{i \le j_k} J_i^\top J_i$, $b_k = \sum_{i \le j_k} J_i^\top r_i$
    (cumulative sums; a tiny Marquardt damping keeps an early, nearly singular $H_k$
    finite), projected into the box, and its covariance is $H_k^{-1}$. Its states are
    the linearised model $x_\text{lin}(t) + S(t)(\hat\theta_k - \theta_\text{lin})$.
    """
    K = data.times.shape[0]
    idx = update_indices(est, K)
    U = idx.shape[0]
    step = est.update_interval
    levels = np.array([k for k in _restart_updates(U) if 2 * k <= U - 1 or k == U - 1])
    ends = np.append(levels[1:], U)
    restarts = min(LINEARISED_RESTARTS, levels.size)
    prefix_len = int(min(K, idx[levels[restarts - 1]] + step + 1))
    prefix = MLEData(*(None if a is None else a[:prefix_len] for a in data))
    samples_of = jnp.asarray(_residual_samples(est, K))
    sample = jnp.arange(K)
    idx_j = jnp.asarray(idx)
    which = jnp.searchsorted(idx_j, sample, side="right") - 1  # the update of each sample
    x0 = _finite_start(est, estimate0)
    theta0 = initial_theta(est, x0)
    P = theta0.shape[0]

    coulomb = est.contact == "coulomb"

    def horizon_time(times, h):
        # Coulomb contact simulates on the data's own grid, to its end (`_model`).
        return times[-1] if coulomb else times[h]

    def restart(theta, j0):
        # The lowest of the grid's and θ's costs (vmapped, no derivatives); the
        # re-linearisation's Gauss–Newton step then refines it.
        mask = jnp.arange(prefix_len) <= j0
        t1 = horizon_time(prefix.times, jnp.minimum(j0 + step, prefix_len - 1))
        points = _starts(est, prefix, theta)
        cost = jax.vmap(lambda q: _profiled_cost(est, prefix, mask, t1, q))(points)
        best = jnp.argmin(jnp.where(jnp.isnan(cost), jnp.inf, cost))
        return jnp.where(jnp.isfinite(cost[best]), points[best], theta)

    def level(carry, xs):
        theta, out = carry
        number, k0, k1 = xs
        theta_lin = jax.lax.cond(number < restarts, restart, lambda t, _: t, theta, idx_j[k0])
        t1 = horizon_time(data.times, jnp.minimum(idx_j[k1 - 1] + step, K - 1))
        r, J, states, S, ok = _linearisation(est, data, theta_lin, t1)
        # Per-sample sums of JᵀJ, Jᵀr and r², then cumulative: H_k, b_k, c_k at each update.
        seg = samples_of + 1
        H = jnp.cumsum(jax.ops.segment_sum(J[:, :, None] * J[:, None, :], seg, K + 1), axis=0)
        b = jnp.cumsum(jax.ops.segment_sum(J * r[:, None], seg, K + 1), axis=0)
        c = jnp.cumsum(jax.ops.segment_sum(r * r, seg, K + 1), axis=0)
        H, b, c = H[idx_j + 1], b[idx_j + 1], c[idx_j + 1]
        steps = jax.vmap(lambda h, g: marquardt_step(h, g, LINEARISED_DAMPING))(H, b)
        thetas = jax.vmap(lambda d: _project(est, theta_lin + d))(steps)
        delta = thetas - theta_lin
        cost = c + 2.0 * jnp.einsum("up,up->u", b, delta)
        cost = cost + jnp.einsum("up,upq,uq->u", delta, H, delta)
        cov, singular = jax.vmap(_inverse_information)(H)
        good = ok & jnp.all(jnp.isfinite(thetas), axis=1) & jnp.isfinite(cost)
        mine = (jnp.arange(U) >= k0) & (jnp.arange(U) < k1)
        # A failed re-linearisation keeps the estimate it started from.
        thetas = jnp.where(good[:, None], thetas, theta_lin)
        delta = jnp.where(good[:, None], delta, 0.0)
        theta_std = jnp.where(
            good[:, None],
            jnp.sqrt(jnp.diagonal(jnp.where(singular[:, None, None], jnp.inf, cov), 0, 1, 2)),
            jnp.inf,
        )
        status = jax.vmap(lambda t, g, sg: _status(est, t, g, sg))(thetas, good, singular)
        log_z = jax.vmap(lambda cst, g, cv, sg: _laplace_log_evidence(est, cst, g, cv, sg))(
            cost, good, cov, singular
        )
        u = jnp.maximum(which, 0)
        covered = (which >= k0) & (which < k1)
        x = states + jnp.einsum("kip,kp->ki", S, delta[u])
        std = jax.vmap(_state_std)(S, cov[u])
        std = jnp.where(good[u][:, None], std, jnp.inf)
        new = dict(
            states=jnp.where(covered[:, None], x, out["states"]),
            std=jnp.where(covered[:, None], std, out["std"]),
            theta=jnp.where(mine[:, None], thetas, out["theta"]),
            theta_std=jnp.where(mine[:, None], theta_std, out["theta_std"]),
            cost=jnp.where(mine, jnp.where(good, cost, jnp.inf), out["cost"]),
            log_z=jnp.where(mine, log_z, out["log_z"]),
            status=jnp.where(mine, status, out["status"]),
            ok=jnp.where(mine, good, out["ok"]),
        )
        return (thetas[k1 - 1], new), None

    out0 = dict(
        states=jnp.zeros((K, 4)),
        std=jnp.full((K, 4), jnp.inf),
        theta=jnp.zeros((U, P)),
        theta_std=jnp.full((U, P), jnp.inf),
        cost=jnp.full(U, jnp.inf),
        log_z=jnp.full(U, -jnp.inf),
        status=jnp.zeros(U, jnp.int32),
        ok=jnp.zeros(U, bool),
    )
    xs = (jnp.arange(levels.size), jnp.asarray(levels), jnp.asarray(ends))
    (_, out), _ = jax.lax.scan(level, (theta0, out0), xs)
    # The prior: the model run from the initial estimate, before the first update.
    prior_states, _, _, _, prior_ok = _model(
        est, theta0, data.times, horizon_time(data.times, idx[0])
    )
    before = (which < 0)[:, None]
    states = jnp.where(before, prior_states, out["states"])
    std = jnp.where(before, jnp.inf, out["std"])
    any_failed = ~jnp.all(out["ok"]) | ~prior_ok
    flags = out["status"][-1] | jnp.where(any_failed, int(MLEStatus.FAILED), 0)
    finite = jnp.all(jnp.isfinite(states))
    states = jnp.where(finite, states, 0.0)
    failed = any_failed | ~finite
    per_restart = _s0_shifts(est).shape[0] * est.starts + 1
    return EstimatorRun(
        states=states,
        status=jnp.where(failed, int(EstimatorStatus.FAILED), 0).astype(jnp.int32),
        flags=(flags | jnp.where(failed, int(MLEStatus.FAILED), 0)).astype(jnp.int32),
        num_steps=jnp.asarray(levels.size + restarts * per_restart + 1, jnp.int32),
        details=MLEDetails(
            theta=out["theta"][-1],
            theta_std=out["theta_std"][-1],
            update_index=idx_j,
            update_theta=out["theta"],
            update_cost=out["cost"],
            update_log_evidence=out["log_z"],
            update_status=out["status"],
        ),
        std=std,
    )


def _bank_estimate(est: MLEEstimator, data: MLEData) -> EstimatorRun:
    """The on-line edge bank (see `mle_estimate`)."""
    index = jnp.asarray(est.edges)
    start = jnp.full(est.order, jnp.nan)  # at rest mid-edge (`_finite_start`)
    runs = jax.vmap(
        lambda e: _online_run(eqx.tree_at(lambda x: x.system.edge, est, e), data, start)
    )(index)
    probabilities = _posterior(runs.details.update_log_evidence)  # (E, U)
    best = jnp.argmax(probabilities, axis=0)  # (U,)
    idx = runs.details.update_index[0]
    sample = jnp.arange(data.times.shape[0])
    which = jnp.searchsorted(idx, sample, side="right") - 1
    # Before the first update the edges are equally likely: the first listed is shown.
    chosen = jnp.where(which < 0, 0, best[jnp.maximum(which, 0)])
    final = best[-1]
    return EstimatorRun(
        states=runs.states[chosen, sample],
        status=runs.status[final],
        flags=runs.flags[final],
        num_steps=jnp.sum(runs.num_steps),
        details=runs.details._replace(
            theta=runs.details.theta[final],
            theta_std=runs.details.theta_std[final],
            edge_probabilities=probabilities[:, -1],
        ),
        std=runs.std[chosen, sample],
        edge=index[final].astype(jnp.int32),
    )
