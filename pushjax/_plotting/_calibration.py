"""Plot of a force-sensor calibration: the residuals before and after."""

from __future__ import annotations

import numpy as np

from ._axes import figure_axes

__all__ = ["plot_calibration_residuals"]


def plot_calibration_residuals(result, recordings, *, axes=None):
    """Residuals of every recording, before and after calibration, per bridge.

    **Arguments**

    - `result`: the `pushjax.CalibrationResult` of `pushjax.calibrate`; its
      `initial_residuals` and `residuals` are, per recording, `(N, 2)` arrays of
      model minus raw reading (dyn), at the starting guess and at the optimum.
    - `recordings`: the `pushjax.Recording`s calibrated on, in the same order (their
      sample times `t`, s, are the horizontal axis).
    - `axes`: a 2 × 2 grid of matplotlib Axes, rows `[before, after]`, columns
      `[raw_x, raw_y]` (four Axes in row-major order); `None` makes a new figure,
      10 × 6 in, with shared time axes and shared residual axes per row.

    One line per recording. After a good calibration the residuals are the sensor
    noise, centred on 0.

    **Returns** the matplotlib Figure.
    """
    created = axes is None
    fig, axes = figure_axes(axes, (2, 2), "axes", figsize=(10, 6), sharex=True, sharey="row")
    for row, (label, residuals) in enumerate(
        [("before", result.initial_residuals), ("after", result.residuals)]
    ):
        for col, axis in enumerate("xy"):
            ax = axes[row, col]
            for rec, r in zip(recordings, residuals, strict=True):
                ax.plot(np.asarray(rec.t), np.asarray(r)[:, col], lw=0.6, alpha=0.7)
            ax.set_title(f"raw_{axis} residual, {label} calibration")
            ax.set_ylabel("model − raw (dyn)")
            ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("t (s)")
    if created:
        fig.tight_layout()
    return fig
