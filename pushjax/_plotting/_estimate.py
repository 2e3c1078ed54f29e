"""The estimate of a recorded push: its scene over time and its force fit.

Lengths in cm, times in s, forces in dyn. `plot_estimate` draws on the caller's Axes
or a new pyplot figure and returns the Figure; saving it is the caller's.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from ._axes import figure_axes
from ._scene import draw_scene

__all__ = ["plot_estimate"]


def plot_estimate(estimate, recording=None, *, axes=None, instants: int = 6):
    """The estimated scene over time, and the measured against the predicted force.

    **Arguments**

    - `estimate`: a `pushjax.PushEstimate` (`pushjax.estimate_recording`).
    - `recording`: its `pushjax.PushRecording`; where it has the true pose, the true
      object is drawn too (grey), at the same instants.
    - `axes`: two matplotlib Axes (scene, force), or None for a new figure.
    - `instants`: how many poses the scene shows.

    **Returns** the Figure. Left: the object at `instants` times of the window (blue,
    darker later) with the finger, the centroid's path dashed. Right: the world-frame
    force on the finger, bias removed, measured (dots) and fitted (lines), x and y.
    """
    fig, ax = figure_axes(axes, (1, 2), "axes", figsize=(11, 4.5))
    scene, force = ax[0, 0], ax[0, 1]
    tau = estimate.t - estimate.t[0]
    valid = np.ones(tau.shape, bool)
    fitted = SimpleNamespace(
        t=tau, x=estimate.pose[:, 0], y=estimate.pose[:, 1], theta=estimate.pose[:, 2], valid=valid
    )
    if recording is not None and recording.truth is not None:
        i_s, i_e = estimate.window
        truth = np.asarray(recording.truth)[i_s : i_e + 1]
        true = SimpleNamespace(
            t=tau,
            x=truth[:, 0],
            y=truth[:, 1],
            theta=truth[:, 2],
            valid=np.asarray(recording.truth_valid, bool)[i_s : i_e + 1],
        )
        if true.valid.any():
            draw_scene(
                estimate.system,
                estimate.push,
                true,
                ax=scene,
                instants=instants,
                colour="0.5",
                label="true",
            )
    draw_scene(
        estimate.system,
        estimate.push,
        fitted,
        ax=scene,
        instants=instants,
        colour="tab:blue",
        label="estimate",
    )
    scene.legend(loc="best", fontsize="small")
    scene.set_title(f"edge {estimate.edge}, u0 = {estimate.params['u0'][0]:.3g} cm")
    ok = np.asarray(estimate.force_valid, bool)
    for k, (name, colour) in enumerate((("x", "tab:red"), ("y", "tab:green"))):
        force.plot(
            tau[ok],
            estimate.force[ok, k],
            ".",
            ms=2,
            color=colour,
            alpha=0.5,
            label=f"measured $f_{name}$",
        )
        force.plot(
            tau,
            estimate.predicted_force[:, k],
            "-",
            color=colour,
            lw=1.2,
            label=f"fitted $f_{name}$",
        )
    force.set_xlabel("t from the window's start (s)")
    force.set_ylabel("force on the finger (dyn)")
    force.legend(loc="best", fontsize="small")
    force.set_title("force: measured against fitted")
    return fig
