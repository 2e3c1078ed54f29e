"""Scenes of a simulated push: the object and the finger over time, and a push's summary.

Lengths in cm, times in s, angles in rad, forces in dyn (as `pushjax.Trajectory`).
The functions draw on the caller's matplotlib Axes, or on a new pyplot figure, and
return the Figure; saving it is the caller's (`fig.savefig(path)`).
"""

from __future__ import annotations

import numpy as np

from .._model._dynamics import Mode
from .._model._geometry import world_vertices
from .._model._push import Push, finger_motion
from .._model._system import PushSystem
from .._simulation._simulate import Outcome, Trajectory
from ._axes import figure_axes

__all__ = ["draw_scene", "plot_push"]

_MODE_COLOURS = {
    Mode.FRICTIONLESS: "tab:blue",
    Mode.ROLLING: "tab:green",
    Mode.SLIDING_POSITIVE: "tab:orange",
    Mode.SLIDING_NEGATIVE: "tab:red",
}


def draw_scene(
    system: PushSystem,
    push: Push,
    traj,
    *,
    ax=None,
    instants: int = 6,
    colour="tab:blue",
    label: str | None = None,
):
    """Draw the object and the finger at `instants` evenly spaced valid samples.

    **Arguments**

    - `system`: the `pushjax.PushSystem` (its polygon and finger radius, cm).
    - `push`: the finger's `pushjax.Push`; the finger centre at time `t` is
      `finger_motion(push, t)[0]` (cm).
    - `traj`: anything with the pose columns of a `pushjax.Trajectory`: `t` (s),
      `x`, `y` (centroid, cm), `theta` (rad) and the boolean `valid`, one entry per
      sample (a `Trajectory`, or `pushjax.scene_poses` of an observer trial).
    - `ax`: the matplotlib Axes to draw on; `None` makes a new figure.
    - `instants`: how many poses to draw, the first and last valid samples included;
      later ones are drawn darker.
    - `colour`: matplotlib colour of the object.
    - `label`: legend label of the last pose drawn.

    The dotted line is the finger centre's path, the dashed line the centroid's. The
    Axes get equal aspect and `x (cm)`, `y (cm)` labels.

    **Returns** the matplotlib Figure that holds `ax`.
    """
    from matplotlib.patches import Circle

    fig, axes = figure_axes(ax, (1, 1), "ax")
    ax = axes[0, 0]
    valid = np.flatnonzero(np.asarray(traj.valid))
    picks = valid[np.linspace(0, len(valid) - 1, min(instants, len(valid))).astype(int)]
    r = float(system.finger_radius)
    pose = np.stack([np.asarray(traj.x), np.asarray(traj.y), np.asarray(traj.theta)], axis=-1)
    for j, i in enumerate(picks):
        alpha = 0.25 + 0.75 * (j + 1) / len(picks)
        verts = np.asarray(world_vertices(system.polygon, pose[i]))
        ax.fill(*np.vstack([verts, verts[:1]]).T, facecolor=colour, alpha=0.08 * alpha)
        ax.plot(
            *np.vstack([verts, verts[:1]]).T,
            color=colour,
            alpha=alpha,
            lw=1.2,
            label=label if j == len(picks) - 1 else None,
        )
        p_F = np.asarray(finger_motion(push, float(traj.t[i]))[0])
        ax.add_patch(Circle(p_F, r, color="0.3", alpha=alpha * 0.6, fill=False, lw=1.2))
    p_F = np.stack(
        [np.asarray(finger_motion(push, float(t))[0]) for t in np.asarray(traj.t)[valid]]
    )
    ax.plot(p_F[:, 0], p_F[:, 1], color="0.3", lw=0.8, ls=":")
    ax.plot(np.asarray(traj.x)[valid], np.asarray(traj.y)[valid], color=colour, lw=0.8, ls="--")
    ax.set_aspect("equal")
    ax.set_xlabel("x (cm)")
    ax.set_ylabel("y (cm)")
    return fig


def plot_push(system: PushSystem, push: Push, traj: Trajectory, *, axes=None, title: str = ""):
    """One simulated push: the scene beside `u`, `ω` and `f_n` against time.

    **Arguments**

    - `system`, `push`: the push system and the finger's push that `traj` simulates.
    - `traj`: the `pushjax.Trajectory` from `pushjax.simulate`.
    - `axes`: four matplotlib Axes, `[scene, u, omega, f_n]`; `None` makes a new
      figure with the scene on the left and the three time series stacked on the right.
    - `title`: title of the scene; default `"push: <outcome> at t = <end time> s"`.

    The time series are `u` (cm, with the contact edge's ends `u_lo`, `u_hi` dotted),
    `ω` (rad/s) and `f_n` (dyn), against `t` (s), over the valid samples; the
    background is shaded by contact mode (`pushjax.Mode`).

    **Returns** the matplotlib Figure.
    """
    if axes is None:
        import matplotlib.pyplot as plt

        fig = plt.figure(figsize=(11, 5.5), constrained_layout=True)
        grid = fig.add_gridspec(3, 2, width_ratios=[1.2, 1])
        axes = [fig.add_subplot(grid[:, 0])] + [fig.add_subplot(grid[k, 1]) for k in range(3)]
    fig, axes = figure_axes(axes, (1, 4), "axes")
    scene, *panels = axes[0]
    valid = np.asarray(traj.valid)
    t = np.asarray(traj.t)[valid]
    draw_scene(system, push, traj, ax=scene)
    outcome = Outcome(int(traj.outcome)).label
    scene.set_title(title or f"push: {outcome} at t = {float(traj.end_time):.3g} s")
    series = [("u (cm)", traj.u), ("ω (rad/s)", traj.omega), ("f_n (dyn)", traj.f_n)]
    mode = np.asarray(traj.mode)[valid]
    for k, (a, (name, values)) in enumerate(zip(panels, series, strict=True)):
        a.plot(t, np.asarray(values)[valid], color="k", lw=1.2)
        for m, colour in _MODE_COLOURS.items():
            sel = mode == m
            if sel.any():
                a.fill_between(
                    t,
                    0,
                    1,
                    where=sel,
                    color=colour,
                    alpha=0.12,
                    transform=a.get_xaxis_transform(),
                    label=m.name.lower(),
                )
        if name.startswith("u"):
            a.axhline(float(system.u_lo), color="0.5", ls=":", lw=0.8)
            a.axhline(float(system.u_hi), color="0.5", ls=":", lw=0.8)
            a.legend(loc="best", fontsize=7)
        a.set_ylabel(name)
        if k == len(series) - 1:
            a.set_xlabel("t (s)")
    return fig
