"""Figures drawn with matplotlib (Agg backend; nothing is shown on screen)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .._model._dynamics import Mode  # noqa: E402
from .._model._geometry import world_vertices  # noqa: E402
from .._model._push import Push, finger_motion  # noqa: E402
from .._model._system import PushSystem  # noqa: E402
from .._simulation._simulate import Outcome, Trajectory  # noqa: E402

__all__ = ["draw_scene", "plot_push"]

_MODE_COLOURS = {
    Mode.FRICTIONLESS: "tab:blue",
    Mode.ROLLING: "tab:green",
    Mode.SLIDING_POSITIVE: "tab:orange",
    Mode.SLIDING_NEGATIVE: "tab:red",
}


def draw_scene(
    ax,
    system: PushSystem,
    push: Push,
    traj: Trajectory,
    instants: int = 6,
    colour="tab:blue",
    label=None,
) -> None:
    """Draw the object and finger at `instants` evenly spaced valid samples."""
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
        ax.add_patch(plt.Circle(p_F, r, color="0.3", alpha=alpha * 0.6, fill=False, lw=1.2))
    p_F = np.stack(
        [np.asarray(finger_motion(push, float(t))[0]) for t in np.asarray(traj.t)[valid]]
    )
    ax.plot(p_F[:, 0], p_F[:, 1], color="0.3", lw=0.8, ls=":")
    ax.plot(np.asarray(traj.x)[valid], np.asarray(traj.y)[valid], color=colour, lw=0.8, ls="--")
    ax.set_aspect("equal")
    ax.set_xlabel("x (cm)")
    ax.set_ylabel("y (cm)")


def plot_push(system: PushSystem, push: Push, traj: Trajectory, path, title: str = "") -> None:
    """Scene (object and finger over time) beside u, ω and f_n against time."""
    valid = np.asarray(traj.valid)
    t = np.asarray(traj.t)[valid]
    fig = plt.figure(figsize=(11, 5.5), constrained_layout=True)
    grid = fig.add_gridspec(3, 2, width_ratios=[1.2, 1])
    ax = fig.add_subplot(grid[:, 0])
    draw_scene(ax, system, push, traj)
    outcome = Outcome(int(traj.outcome)).label
    ax.set_title(title or f"push: {outcome} at t = {float(traj.end_time):.3g} s")
    series = [("u (cm)", traj.u), ("ω (rad/s)", traj.omega), ("f_n (dyn)", traj.f_n)]
    mode = np.asarray(traj.mode)[valid]
    for k, (name, values) in enumerate(series):
        a = fig.add_subplot(grid[k, 1])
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
    fig.savefig(path, dpi=120)
    plt.close(fig)
