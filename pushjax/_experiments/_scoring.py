r"""Scoring: a trial's outcome and convergence from its plant record and estimates.

**Convergence rule.** A trial converged when its plant stayed valid to the horizon,
the estimator did not fail or stop, and $|\hat u - u| <$ `tolerance` from some time on
until the horizon. The convergence time is the first such time: the last crossing of
the tolerance, interpolated linearly between samples.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .._estimators._base import EstimatorRun, EstimatorStatus
from ._trials import PlantOutcome, PlantRecord, TrialConfig, TrialOutcome, TrialResult

__all__ = ["accuracy_summary", "row_summary", "trial_result"]

#: A non-finite estimate is scored as this far (cm) from the truth: never converged,
#: and every number of the result stays finite.
NONFINITE_ERROR = 1e3


def trial_result(
    config: TrialConfig, record: PlantRecord, run: EstimatorRun, crlb_u=0.0
) -> TrialResult:
    """Score an estimator's run on a plant record (see the module docs).

    `config` gives the tolerance; `record` the sampled plant (`pushjax.plant_record`);
    `run` the estimator's `EstimatorRun`; `crlb_u` the Cramér–Rao standard deviation
    of u at the last valid sample (cm; 0 for exact measurements).

    `run.states` are `(K, 4)` estimates at `record.t`. The outcome, in priority:
    `INVALID_INITIAL` (the true initial state is outside the model), `FAILED` (a
    `FAILED` status, a non-finite estimate while the plant is valid, or a failed plant
    solve), `SINGULAR` (a `SINGULAR` status), `LEFT_EDGE`, `SEPARATED`, then
    `CONVERGED` or `DIVERGED`. Returns a `TrialResult`.
    """
    t = record.t
    truth = record.states
    estimates = jnp.asarray(run.states, dtype=float)
    finite = jnp.all(jnp.isfinite(estimates), axis=-1)
    lost = jnp.where(jnp.all(finite | ~record.valid), 0, int(EstimatorStatus.FAILED))
    status = jnp.asarray(run.status, jnp.int32) | lost
    flags = jnp.asarray(run.flags, jnp.int32) | lost
    estimates = jnp.where(finite[:, None], estimates, truth + NONFINITE_ERROR)
    valid = record.valid
    err = jnp.abs(estimates[:, 1] - truth[:, 1])
    bad = (err >= config.tolerance) | ~valid
    idx = jnp.arange(t.shape[0])
    last_bad = jnp.max(jnp.where(bad, idx, -1))
    lb = jnp.clip(last_bad, 0, t.shape[0] - 2)
    e0, e1 = err[lb], err[lb + 1]
    # Linear interpolation of the last crossing of the tolerance; 0/0 cannot occur
    # since e0 >= tol > e1 there, but the unselected branch must stay finite.
    denom = jnp.where(e0 > e1, e0 - e1, 1.0)
    frac = jnp.clip((e0 - config.tolerance) / denom, 0.0, 1.0)
    t_cross = jnp.where(last_bad < 0, t[0], t[lb] + frac * (t[lb + 1] - t[lb]))
    completed = record.outcome == PlantOutcome.COMPLETED
    failed = (record.outcome == PlantOutcome.FAILED) | ((status & EstimatorStatus.FAILED) != 0)
    singular = (status & EstimatorStatus.SINGULAR) != 0
    converged = completed & ~failed & ~singular & ~bad[-1]
    # Lowest priority first: each later `where` overrides the earlier ones.
    outcome = jnp.where(converged, TrialOutcome.CONVERGED, TrialOutcome.DIVERGED)
    outcome = jnp.where(record.outcome == PlantOutcome.SEPARATED, TrialOutcome.SEPARATED, outcome)
    outcome = jnp.where(record.outcome == PlantOutcome.LEFT_EDGE, TrialOutcome.LEFT_EDGE, outcome)
    outcome = jnp.where(singular, TrialOutcome.SINGULAR, outcome)
    outcome = jnp.where(failed, TrialOutcome.FAILED, outcome)
    # A trial whose true initial state is outside the model measures nothing.
    invalid = record.outcome == PlantOutcome.INVALID_INITIAL
    outcome = jnp.where(invalid, TrialOutcome.INVALID_INITIAL, outcome).astype(jnp.int32)
    last_valid = jnp.maximum(jnp.sum(valid) - 1, 0)
    if run.std is None:
        u_std = jnp.full(t.shape, jnp.inf)
    else:
        std = jnp.asarray(run.std, dtype=float)[:, 1]
        # A missing or non-finite standard error is no bound: inf, never NaN.
        u_std = jnp.where(finite & (std >= 0), std, jnp.inf)
    tail = valid & (t >= (2.0 / 3.0) * record.end_time)
    rms = jnp.sqrt(jnp.sum(jnp.where(tail, err**2, 0.0)) / jnp.maximum(jnp.sum(tail), 1))
    return TrialResult(
        t=t,
        s=truth[:, 0],
        u=truth[:, 1],
        omega=truth[:, 2],
        v_T=truth[:, 3],
        s_hat=estimates[:, 0],
        u_hat=estimates[:, 1],
        omega_hat=estimates[:, 2],
        v_T_hat=estimates[:, 3],
        valid=valid,
        outcome=outcome,
        converged=converged,
        convergence_time=jnp.where(converged, t_cross, jnp.inf),
        final_error=err[last_valid],
        rms_error=rms,
        end_time=record.end_time,
        cone_broken=record.cone_broken,
        status=status,
        flags=flags,
        num_steps=jnp.asarray(run.num_steps, jnp.int32),
        u_hat_std=u_std,
        crlb_u=jnp.asarray(crlb_u, dtype=float),
        plant_valid=completed,
        edge=jnp.asarray(config.system.edge if run.edge is None else run.edge, jnp.int32),
    )


def row_summary(result: TrialResult, flag_names: dict[str, int] | None = None) -> dict:
    """Counts and averages of a batch of `TrialResult`s (`result`, NumPy), JSON-ready.

    Keys: `tests`; `successes` (converged) with their `mean_time` and `median_time`
    (s, None without successes) and `rms_error_converged` (cm); one count per
    `TrialOutcome` (`diverged`, `left_edge`, ...); `cone_broken` and
    `cone_broken_successes`; `escaped` (neutral status); one count per entry of
    `flag_names` (`{label: bit}` of the estimator's own flags, e.g.
    `estimator.flag_names()`); `mean_steps`; and `accuracy_summary`'s keys.
    """
    outcome = np.asarray(result.outcome)
    status = np.asarray(result.status)
    flags = np.asarray(result.flags)
    conv = outcome == TrialOutcome.CONVERGED
    times = np.asarray(result.convergence_time)[conv]
    finals = np.asarray(result.rms_error)[conv]
    counts = {o.label: int(np.sum(outcome == o)) for o in TrialOutcome}
    summary = {
        "tests": int(outcome.size),
        "successes": counts.pop("converged"),
        "mean_time": float(times.mean()) if times.size else None,
        "median_time": float(np.median(times)) if times.size else None,
        **counts,
        "cone_broken": int(np.sum(np.asarray(result.cone_broken))),
        "cone_broken_successes": int(np.sum(np.asarray(result.cone_broken) & conv)),
    }
    for label, bit in (flag_names or {}).items():
        summary[label] = int(np.sum((flags & bit) != 0))
    summary["escaped"] = int(np.sum((status & EstimatorStatus.ESCAPED) != 0))
    summary["rms_error_converged"] = float(np.sqrt(np.mean(finals**2))) if finals.size else None
    summary["mean_steps"] = float(np.mean(np.asarray(result.num_steps)))
    summary.update(accuracy_summary(result))
    return summary


#: The two-sided 95% point of the standard normal distribution.
Z95 = 1.959963984540054


def accuracy_summary(result: TrialResult) -> dict:
    """Accuracy of a batch of `TrialResult`s at the horizon, over its valid plants.

    Keys: `plant_valid` (trials whose plant stayed valid to the horizon);
    `rmse_u` (cm, RMS of û - u at the horizon over those trials); `crlb_u` (cm, RMS of
    the trials' Cramér–Rao standard deviations, `TrialResult.crlb_u`: the `rmse_u` an
    efficient unbiased estimator would reach); `coverage` (the fraction of those
    trials whose 95% interval û ± 1.96 σ̂ contains u, for estimators that give σ̂,
    else None; an infinite σ̂ covers). None where no plant stayed valid.
    """
    plant = np.asarray(result.plant_valid, bool)
    err = np.asarray(result.final_error)[plant]
    last = np.maximum(np.sum(np.asarray(result.valid), axis=-1) - 1, 0)
    std = np.take_along_axis(np.asarray(result.u_hat_std), last[:, None], axis=-1)[:, 0][plant]
    crlb = np.asarray(result.crlb_u)[plant]
    has_std = bool(np.any(np.isfinite(std)))
    return {
        "plant_valid": int(plant.sum()),
        "rmse_u": float(np.sqrt(np.mean(err**2))) if plant.any() else None,
        "crlb_u": float(np.sqrt(np.mean(crlb**2))) if plant.any() else None,
        "coverage": float(np.mean(err <= Z95 * std)) if has_std else None,
    }
