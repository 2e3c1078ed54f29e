"""Newton-estimator trials: Zimmer's estimator on the same trials as the GHO observer.

`newton_trial` is the Newton counterpart of `pushjax.gho_trial`: the same
`TrialConfig`, `Trial`, plant record, sensor readings and `TrialResult`, so both run on
the same trials (`pushjax.run_trials(..., estimator="newton")`).
"""

from __future__ import annotations

from typing import NamedTuple

import equinox as eqx
import jax.numpy as jnp

from .._estimators._gho import GHOStatus
from .._estimators._newton import (
    InitialPose,
    NewtonEstimator,
    NewtonStatus,
    initial_pose,
    newton_run,
    num_windows,
    rest_state,
)
from .._model._push import Push
from .._sensing._angle_sensor import AngleSensor
from .._types import Array
from ._experiments import Trial, TrialConfig, TrialResult, plant_record, trial_result

__all__ = ["INITIALS", "NewtonDetails", "newton_trial", "newton_trial_details"]

INITIALS = ("pose", "estimate")


class NewtonDetails(NamedTuple):
    """What `newton_trial_details` returns beside the `TrialResult`.

    - `status`: the run's `NewtonStatus` flags (`NewtonRun.status`).
    - `pose`: the `InitialPose` solved on the first window (for either `initial`).
    - `window_cost`: `(K,)` RMS output error of each window, cm.
    """

    status: Array
    pose: InitialPose
    window_cost: Array


def _trial(
    config: TrialConfig,
    trial: Trial,
    use_pose,
    *,
    window: float = 0.1,
    stride: float = 0.02,
    iterations: int = 2,
    first_iterations: int = 10,
    pose_starts: int = 8,
    pose_iterations: int = 10,
    solver: str = "projected",
) -> tuple[TrialResult, NewtonDetails]:
    # `use_pose` may be traced: both starts are computed and one is selected.
    sensor = config.sensor if config.sensor is not None else AngleSensor(noise=0.0)
    est = NewtonEstimator(
        config.system,
        Push([0.0, 0.0]),
        window=window,
        stride=stride,
        iterations=iterations,
        first_iterations=first_iterations,
        sample_rate=sensor.rate,
        contact=config.contact,
        solver=solver,
    )
    est = eqx.tree_at(lambda e: e.push, est, trial.push)
    record = plant_record(config, trial)
    if record.t.shape[0] < est.window + 1:
        raise ValueError(
            f"newton.window: {window} s is longer than the trial ({config.duration} s)"
        )
    first = slice(0, est.window + 1)
    guess = jnp.asarray(trial.estimate0, dtype=float)
    pose = initial_pose(
        est,
        record.s_measured[first],
        record.valid[first],
        starts=pose_starts,
        iterations=pose_iterations,
        u_guess=guess[1],
    )
    pose_ok = (pose.status & int(NewtonStatus.FAILED)) == 0
    start = jnp.where(use_pose & pose_ok, rest_state(est, pose.s, pose.u), guess)
    run = newton_run(est, guess, record.s_measured, record.valid, start=start)
    solves = num_windows(est, record.t.shape[0]) * (iterations + 1) + first_iterations - iterations
    # trial_result reads GHOStatus flags; of the Newton flags only FAILED is shared.
    failed = (run.status & int(NewtonStatus.FAILED)) != 0
    observer_status = jnp.where(failed, int(GHOStatus.FAILED), 0)
    result = trial_result(config, record, run.states, observer_status, solves)
    return result, NewtonDetails(status=run.status, pose=pose, window_cost=run.window_cost)


def newton_trial_details(
    config: TrialConfig, trial: Trial, *, initial: str = "pose", **settings
) -> tuple[TrialResult, NewtonDetails]:
    """`newton_trial`, and the Newton estimator's own diagnostics (`NewtonDetails`)."""
    if initial not in INITIALS:
        raise ValueError(f"newton.initial: must be one of {INITIALS}, got {initial!r}")
    return _trial(config, trial, initial == "pose", **settings)


def newton_trial(config: TrialConfig, trial: Trial, **settings) -> TrialResult:
    """Run one trial of the Newton estimator: the `gho_trial` of Zimmer's estimator.

    The plant and its sensor readings come from `pushjax.plant_record` (noise-free at
    2000 Hz when `config.sensor is None`), exactly as the GHO trials see them, and the
    result follows the same convergence rules (`pushjax.trial_result`).
    `observer_status` carries `FAILED` only; the Newton flags are in
    `newton_trial_details`. Until the first window is full (`window` seconds) the
    estimate is `trial.estimate0` run open-loop.

    `settings` (keyword-only, static):

    - `window`, `stride`, `iterations`, `first_iterations`, `solver`: see
      `NewtonEstimator` (0.1 s, 0.02 s, 2, 10, `"projected"`).
    - `initial`: `"pose"` (default) starts the first window from the initial pose
      solved on that window's samples (`initial_pose`, which assumes the push starts
      with the object at rest relative to the finger), with `pose_starts` grid
      starts (default 8) plus `trial.estimate0`'s `u`, `pose_iterations` steps each
      (default 10). `"estimate"` starts it from `trial.estimate0` (Zimmer's
      estimator alone).

    Pure and single-sample: vmap it over trials (`pushjax.run_trials(...,
    estimator="newton")` does). On CPU, `jax.lax.map` over trials runs several times
    faster than `jax.vmap`.
    """
    return newton_trial_details(config, trial, **settings)[0]
