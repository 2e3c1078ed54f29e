"""Newton-estimator trials: Zimmer's estimator on the same trials as the GHO observer.

`newton_trial(config, trial, **settings)` runs `pushjax.NewtonEstimator` (built from
`settings`) on the trial of `config`: the same plant record, sensor readings and
convergence rule (`pushjax.trial_result`) as every other estimator. It is
`pushjax.estimator_trial` with `config.estimator` replaced, kept for its settings.
"""

from __future__ import annotations

from .._estimators._newton import NewtonDetails, NewtonEstimator, newton_estimate
from .._model._push import Push
from ._plant import plant_record
from ._scoring import trial_result
from ._trials import Trial, TrialConfig, TrialResult

__all__ = ["newton_trial", "newton_trial_details"]


def _estimator(config: TrialConfig, settings: dict) -> NewtonEstimator:
    rate = float(config.sensor.rate) if config.sensor is not None else 2000.0
    return NewtonEstimator(
        config.system, Push([0.0, 0.0]), sample_rate=rate, contact=config.contact, **settings
    )


def _trial(
    config: TrialConfig, trial: Trial, use_pose, **settings
) -> tuple[TrialResult, NewtonDetails]:
    """`newton_trial_details` with the start chosen by `use_pose` (may be traced)."""
    est = _estimator(config, settings).for_trial(trial.push, trial.lam)
    record = plant_record(config, trial)
    run = newton_estimate(est, record.s_measured, record.valid, trial.estimate0, use_pose)
    return trial_result(config, record, run), run.details


def newton_trial_details(
    config: TrialConfig, trial: Trial, **settings
) -> tuple[TrialResult, NewtonDetails]:
    """`newton_trial(config, trial, **settings)`, and the estimator's own diagnostics.

    Returns `(result, details)`: the `TrialResult` and the run's `NewtonDetails`
    (its `NewtonStatus` flags, the initial pose, each window's RMS output error).
    """
    est = _estimator(config, settings)
    return _trial(config, trial, est.initial == "pose", **settings)


def newton_trial(config: TrialConfig, trial: Trial, **settings) -> TrialResult:
    """Run one trial of the Newton estimator: the `gho_trial` of Zimmer's estimator.

    The plant and its sensor readings come from `pushjax.plant_record` (noise-free at
    2000 Hz when `config.sensor is None`), exactly as the GHO trials see them, and the
    result follows the same convergence rules (`pushjax.trial_result`). `status`
    carries `FAILED` only; `flags` the run's `NewtonStatus`. Until the first window is
    full (`window` seconds) the estimate is `trial.estimate0` run open-loop.

    `settings` (keyword-only, static) are `pushjax.NewtonEstimator`'s: `window`,
    `stride`, `iterations`, `first_iterations`, `solver` (0.1 s, 0.02 s, 2, 10,
    `"projected"`), and `initial` (`"pose"`, default, or `"estimate"`),
    `pose_starts`, `pose_iterations` (8 and 10).

    Pure and single-sample: vmap it over trials. On CPU, `jax.lax.map` over trials runs
    several times faster than `jax.vmap`.
    """
    return newton_trial_details(config, trial, **settings)[0]
