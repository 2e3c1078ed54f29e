"""The paper's figures from observer trials: Figure 1 (actual and perceived scenes),
Figure 4 (state trajectories against their estimates), an animation of both scenes,
and a plot of Table 1.

The functions take NumPy results (one `pushjax.TrialResult`, or Table 1's row
records), draw on the caller's matplotlib Axes or on a new pyplot figure, and return
the Figure; saving it is the caller's (`fig.savefig(path)`). `save_scene_gif` writes
its animation to a file itself. matplotlib is imported on first use, so
`import pushjax` does not import it, and no backend is chosen here.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._model._dynamics import contact_frame, world_pose
from .._model._geometry import world_vertices
from .._model._push import Push, finger_motion
from .._model._system import PushSystem
from ._axes import figure_axes
from ._scene import draw_scene

__all__ = ["plot_figure1", "plot_figure4", "plot_table1", "save_scene_gif", "scene_poses"]


class ScenePoses(NamedTuple):
    """World poses of the object over a trial, in the shape `draw_scene` reads.

    `t` (s), `x`, `y` (centroid, cm), `theta` (rad) and `valid`, each `(K,)`.
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    valid: np.ndarray


def scene_poses(system: PushSystem, push: Push, result, *, estimate: bool) -> ScenePoses:
    """World poses of the true object, or of the object the observer perceives.

    **Arguments**

    - `system`: the trial's `pushjax.PushSystem`.
    - `push`: the finger's `pushjax.Push`; the finger centre at `t` is
      `finger_motion(push, t)[0]` (cm).
    - `result`: a single `pushjax.TrialResult` (NumPy or JAX arrays of shape `(K,)`).
    - `estimate`: `False` for the true object, from `(s, u)`; `True` for the perceived
      one, from the estimates `(s_hat, u_hat)` (`pushjax.perceived_pose`).

    **Returns** a `ScenePoses` of NumPy arrays `(K,)`: `t` (s), the centroid `x`, `y`
    (cm) and orientation `theta` (rad) in the world frame (`pushjax.world_pose`), and
    `result.valid`.
    """
    s = np.asarray(result.s_hat if estimate else result.s)
    u = np.asarray(result.u_hat if estimate else result.u)
    t = np.asarray(result.t)

    def one(si, ui, ti):
        return world_pose(system, jnp.stack([si, ui]), finger_motion(push, ti)[0])

    pose = np.asarray(jax.jit(jax.vmap(one))(s, u, t))
    return ScenePoses(t, pose[:, 0], pose[:, 1], pose[:, 2], np.asarray(result.valid))


def _edge_point(system: PushSystem, pose, u) -> np.ndarray:
    """World position of the edge point at coordinate `u` of an object at `pose`."""
    local = -float(system.d) * np.asarray(system.edge_normal) + u * np.asarray(system.edge_tangent)
    c, s = np.cos(pose[2]), np.sin(pose[2])
    return pose[:2] + np.array([[c, -s], [s, c]]) @ local


def _picks(valid: np.ndarray, instants: int) -> np.ndarray:
    idx = np.flatnonzero(valid)
    return idx[np.linspace(0, len(idx) - 1, min(instants, len(idx))).astype(int)]


def _contacts(ax, system, push, result, poses: ScenePoses, picks, *, perceived: bool):
    """Mark the finger contact (dot) and, on the drawn object, the other contact (cross)."""
    r = float(system.finger_radius)
    s = np.asarray(result.s_hat if perceived else result.s)
    other = np.asarray(result.u if perceived else result.u_hat)
    for j, i in enumerate(picks):
        p_F = np.asarray(finger_motion(push, float(poses.t[i]))[0])
        n = np.asarray(contact_frame(system, s[i])[1])
        pose = np.array([poses.x[i], poses.y[i], poses.theta[i]])
        q = _edge_point(system, pose, other[i])
        labels = ("contact", "true contact" if perceived else "estimated contact")
        last = j == len(picks) - 1
        ax.plot(*(p_F + r * n), "o", color="k", ms=4, label=labels[0] if last else None)
        ax.plot(*q, "x", color="tab:red", ms=6, mew=1.5, label=labels[1] if last else None)


def plot_figure1(
    system: PushSystem, push: Push, result, *, axes=None, instants: int = 6, title: str = ""
):
    """The paper's Figure 1: (a) the actual scene, (b) the scene the observer perceives.

    **Arguments**

    - `system`, `push`: the trial's `pushjax.PushSystem` and finger `pushjax.Push`.
    - `result`: a single `pushjax.TrialResult` (e.g. from `pushjax.figure1_trial`).
    - `axes`: two matplotlib Axes, `[actual, perceived]`; `None` makes a new figure,
      11 × 5.5 in.
    - `instants`: how many instants to draw, evenly spaced over the valid samples.
    - `title`: figure title (`suptitle`); none if empty.

    Each scene draws the object (true pose from `(s, u)`, perceived pose from
    `(s_hat, u_hat)`, see `scene_poses`) and the finger at the chosen instants; dots
    mark the contact on the finger, crosses the other scene's contact point on the
    drawn edge (the estimated contact in the actual scene, the true one in the
    perceived scene). Axes in cm, world frame.

    **Returns** the matplotlib Figure.
    """
    fig, axes = figure_axes(axes, (1, 2), "axes", figsize=(11, 5.5), constrained_layout=True)
    true_poses = scene_poses(system, push, result, estimate=False)
    seen_poses = scene_poses(system, push, result, estimate=True)
    picks = _picks(true_poses.valid, instants)
    for ax, poses, colour, name, perceived in [
        (axes[0, 0], true_poses, "tab:blue", "(a) actual scene", False),
        (axes[0, 1], seen_poses, "tab:orange", "(b) perceived scene", True),
    ]:
        draw_scene(system, push, poses, ax=ax, instants=instants, colour=colour, label="object")
        _contacts(ax, system, push, result, poses, picks, perceived=perceived)
        ax.set_title(name)
        ax.legend(loc="lower right", fontsize=8)
    if title:
        fig.suptitle(title)
    return fig


def plot_figure4(result, *, axes=None, title: str = ""):
    """The paper's Figure 4: `u`, `ω` and `v_T` against their estimates over time.

    **Arguments**

    - `result`: a single `pushjax.TrialResult`; its valid samples are drawn.
    - `axes`: three matplotlib Axes, `[u, omega, v_T]`; `None` makes a new figure of
      three stacked panels sharing the time axis, 7 × 7 in.
    - `title`: figure title (`suptitle`); none if empty.

    Solid black: the truth; dashed orange: the estimate. Units: `u` in cm, `ω` in
    rad/s, `v_T` in cm/s, `t` in s.

    **Returns** the matplotlib Figure.
    """
    fig, axes = figure_axes(
        axes, (3, 1), "axes", figsize=(7, 7), sharex=True, constrained_layout=True
    )
    axes = axes[:, 0]
    valid = np.asarray(result.valid)
    t = np.asarray(result.t)[valid]
    series = [
        ("u (cm)", result.u, result.u_hat),
        ("ω (rad/s)", result.omega, result.omega_hat),
        ("v_T (cm/s)", result.v_T, result.v_T_hat),
    ]
    for ax, (name, truth, est) in zip(axes, series, strict=True):
        ax.plot(t, np.asarray(truth)[valid], color="k", lw=1.5, label="true")
        ax.plot(t, np.asarray(est)[valid], color="tab:orange", lw=1.2, ls="--", label="estimate")
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("t (s)")
    if title:
        fig.suptitle(title)
    return fig


def save_scene_gif(
    system: PushSystem, push: Push, result, path, *, frames: int = 40, fps: float = 12
) -> None:
    """Write an animated GIF of the actual and the perceived scene side by side.

    **Arguments**

    - `system`, `push`, `result`: as for `plot_figure1`.
    - `path`: the GIF file to write (str or `pathlib.Path`).
    - `frames`: number of frames, evenly spaced over the valid samples.
    - `fps`: frames per second of the GIF.

    Each frame draws the object at its true pose (left) and at its perceived pose
    (right) with the finger, on fixed axes in cm. The figure is drawn off screen (a
    `matplotlib.figure.Figure` outside pyplot), whatever the session's backend.

    **Returns** `None`; the animation is in `path` (Pillow writer).
    """
    from matplotlib.animation import FuncAnimation, PillowWriter
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle

    true_poses = scene_poses(system, push, result, estimate=False)
    seen_poses = scene_poses(system, push, result, estimate=True)
    picks = _picks(true_poses.valid, frames)
    r = float(system.finger_radius)
    fig = Figure(figsize=(9, 4.5), constrained_layout=True)
    axes = fig.subplots(1, 2)
    everything = np.concatenate(
        [
            np.asarray(world_vertices(system.polygon, np.array([p.x[i], p.y[i], p.theta[i]])))
            for p in (true_poses, seen_poses)
            for i in picks
        ]
    )
    lo, hi = everything.min(axis=0) - 2 * r, everything.max(axis=0) + 2 * r

    def draw(k):
        i = picks[k]
        p_F = np.asarray(finger_motion(push, float(true_poses.t[i]))[0])
        for ax, poses, colour, name in [
            (axes[0], true_poses, "tab:blue", "actual"),
            (axes[1], seen_poses, "tab:orange", "perceived"),
        ]:
            ax.clear()
            pose = np.array([poses.x[i], poses.y[i], poses.theta[i]])
            verts = np.asarray(world_vertices(system.polygon, pose))
            ax.fill(*np.vstack([verts, verts[:1]]).T, facecolor=colour, alpha=0.3)
            ax.plot(*np.vstack([verts, verts[:1]]).T, color=colour)
            ax.add_patch(Circle(p_F, r, color="0.3", fill=False, lw=1.5))
            ax.set_xlim(lo[0], hi[0])
            ax.set_ylim(lo[1], hi[1])
            ax.set_aspect("equal")
            ax.set_title(f"{name}, t = {float(poses.t[i]):.2f} s")
        return []

    anim = FuncAnimation(fig, draw, frames=len(picks), blit=False)
    anim.save(path, writer=PillowWriter(fps=fps))


def plot_table1(records, *, axes=None):
    """Table 1 as bars: success rate and mean convergence time per row, paper beside ours.

    **Arguments**

    - `records`: Table 1's row records, as `pushjax.table1` returns them (dicts with
      `contact`, `a_F` (cm/s²), `lambda`, `estimator`, optional `inverse`,
      `successes`, `tests`, `mean_time` (s, or `None`), `paper_successes`,
      `paper_tests`, `paper_mean_time` (s)).
    - `axes`: two matplotlib Axes, `[success rate, mean time]`; `None` makes a new
      figure of two stacked panels sharing the row axis.

    Top: the fraction of trials that converged; bottom: their mean convergence time
    (s; no bar for a row without a success). Grey bars: the paper; blue: pushjax.

    **Returns** the matplotlib Figure.
    """
    created = axes is None
    fig, axes = figure_axes(
        axes, (2, 1), "axes", figsize=(max(7, 1.1 * len(records)), 7), sharex=True
    )
    axes = axes[:, 0]
    labels = [
        f"{r['contact'][:5]} a={r['a_F']:g} λ={r['lambda']:g}\n{r['estimator']}"
        + (f"/{r['inverse']}" if r.get("inverse") else "")
        for r in records
    ]
    x = np.arange(len(records))
    ours = [r["successes"] / r["tests"] for r in records]
    paper = [r["paper_successes"] / r["paper_tests"] for r in records]
    axes[0].bar(x - 0.2, paper, 0.4, label="paper", color="0.6")
    axes[0].bar(x + 0.2, ours, 0.4, label="pushjax", color="tab:blue")
    axes[0].set_ylabel("success rate")
    axes[0].set_ylim(0, 1.05)
    axes[0].legend(fontsize=8)
    t_ours = [np.nan if r["mean_time"] is None else r["mean_time"] for r in records]
    axes[1].bar(x - 0.2, [r["paper_mean_time"] for r in records], 0.4, color="0.6")
    axes[1].bar(x + 0.2, t_ours, 0.4, color="tab:blue")
    axes[1].set_ylabel("mean convergence time (s)")
    axes[1].set_xticks(x, labels, fontsize=7)
    if created:
        fig.tight_layout()
    return fig
