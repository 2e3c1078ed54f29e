"""Plotting: no backend chosen by the library, figures drawn on the caller's Axes or a new
figure and returned, and what is drawn is the data given.

The inputs are small hand-made trajectories and trial results (plain NumPy arrays in
namespaces with the fields the functions read), so no simulation is compiled.
"""

from __future__ import annotations

import ast
import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path
from types import SimpleNamespace

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.patches import Circle

import pushjax

PACKAGE = Path(pushjax.__file__).parent
K = 21


def _system():
    return pushjax.PushSystem(pushjax.PAPER_HEPTAGON, edge=0, finger_radius=1.0, contact_mu=0.0)


def _push():
    return pushjax.Push([0.0, 5.0], [[0.5, 0.0, 10.0]])


def _trajectory():
    """A `Trajectory`-shaped namespace: the object at rest in front of a moving finger
    would not be physical, but the plots only draw the columns they are given."""
    t = np.linspace(0.0, 0.5, K)
    valid = np.arange(K) < K - 3  # the last 3 samples are past the end
    return SimpleNamespace(
        t=t,
        x=np.linspace(0.0, 1.0, K),
        y=4.0 + 5 * t,
        theta=0.1 * t,
        u=0.7 + 0.2 * t,
        omega=np.sin(t),
        f_n=1000.0 + 100 * t,
        mode=np.where(t < 0.25, int(pushjax.Mode.FRICTIONLESS), int(pushjax.Mode.ROLLING)),
        valid=valid,
        outcome=int(pushjax.Outcome.COMPLETED),
        end_time=float(t[valid][-1]),
    )


def _trial_result():
    t = np.linspace(0.0, 0.5, K)
    s = np.full(K, math.pi / 2)
    return SimpleNamespace(
        t=t,
        s=s,
        u=0.7 + 0.1 * t,
        omega=0.2 * t,
        v_T=np.full(K, 0.0),
        s_hat=s + 0.01,
        u_hat=2.5 - 3 * t,
        omega_hat=0.3 * t,
        v_T_hat=0.1 * t,
        valid=np.arange(K) < K - 2,
    )


def test_the_library_never_selects_a_backend():
    """No `matplotlib.use`, `pyplot.switch_backend` or `rcParams["backend"]` in pushjax:
    choosing one would break inline plots in Jupyter for the rest of the session."""
    offenders = []
    for path in PACKAGE.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Attribute) and node.attr in ("use", "switch_backend"):
                if isinstance(node.value, ast.Name) and node.value.id in ("matplotlib", "plt"):
                    offenders.append(f"{path.relative_to(PACKAGE)}:{node.lineno}")
            if isinstance(node, ast.Constant) and node.value == "backend":
                offenders.append(f"{path.relative_to(PACKAGE)}:{node.lineno}")
    assert offenders == []


def test_plotting_keeps_the_sessions_backend(tmp_path):
    # In a fresh process on the (non-Agg) svg backend, drawing every figure leaves the
    # backend as it was; `matplotlib.use("Agg")` anywhere in the library would not.
    program = textwrap.dedent(
        """
        import sys

        import matplotlib
        import matplotlib.pyplot as plt

        sys.path.insert(0, sys.argv[1])
        import test_plotting as t

        import pushjax

        system, push, result = t._system(), t._push(), t._trial_result()
        pushjax.plot_push(system, push, t._trajectory())
        pushjax.plot_figure1(system, push, result)
        pushjax.plot_figure4(result)
        pushjax.plot_table1(t.TABLE1_RECORDS)
        pushjax.plot_calibration_residuals(*t._calibration())
        pushjax.save_scene_gif(system, push, result, sys.argv[2], frames=2)
        print(matplotlib.get_backend(), len(plt.get_fignums()))
        """
    )
    env = {**os.environ, "MPLBACKEND": "svg"}
    r = subprocess.run(
        [sys.executable, "-c", program, str(Path(__file__).parent), str(tmp_path / "a.gif")],
        capture_output=True,
        text=True,
        check=False,
        env=env,
    )
    assert r.returncode == 0, r.stderr
    # Five pyplot figures, left open for the caller to show or save; the GIF's is not one.
    assert r.stdout.split() == ["svg", "5"]


def test_import_pushjax_does_not_import_matplotlib():
    r = subprocess.run(
        [sys.executable, "-c", "import sys, pushjax; print('matplotlib' in sys.modules)"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert r.stdout.strip() == "False"


def _lines(ax):
    return [(np.asarray(line.get_xdata()), np.asarray(line.get_ydata())) for line in ax.lines]


def test_plot_figure4_draws_the_valid_samples_on_given_axes():
    result = _trial_result()
    fig = Figure()
    axes = fig.subplots(3, 1)
    assert pushjax.plot_figure4(result, axes=axes) is fig
    ok = result.valid
    for ax, truth, estimate in zip(
        axes,
        [result.u, result.omega, result.v_T],
        [result.u_hat, result.omega_hat, result.v_T_hat],
        strict=True,
    ):
        (t1, y1), (t2, y2) = _lines(ax)
        np.testing.assert_array_equal(t1, result.t[ok])
        np.testing.assert_array_equal(y1, truth[ok])
        np.testing.assert_array_equal(t2, result.t[ok])
        np.testing.assert_array_equal(y2, estimate[ok])


def test_plot_figure4_makes_its_own_figure_of_the_documented_size():
    before = set(plt.get_fignums())
    fig = pushjax.plot_figure4(_trial_result(), title="caption")
    try:
        assert isinstance(fig, Figure) and fig.number not in before
        np.testing.assert_allclose(fig.get_size_inches(), [7, 7])
        assert len(fig.axes) == 3 and fig.get_suptitle() == "caption"
    finally:
        plt.close(fig)


def test_draw_scene_draws_the_polygon_at_each_chosen_pose():
    system, push, traj = _system(), _push(), _trajectory()
    fig = Figure()
    ax = fig.subplots()
    assert pushjax.draw_scene(system, push, traj, ax=ax, instants=3) is fig
    valid = np.flatnonzero(traj.valid)
    picks = valid[np.linspace(0, len(valid) - 1, 3).astype(int)]  # evenly spaced
    # Outlines: closed polygons at the picked poses, world vertices by rotation about
    # the centroid, computed here independently of pushjax.world_vertices.
    v = np.asarray(pushjax.PAPER_HEPTAGON, float)
    _, centroid, _ = _polygon_centroid(v)
    outlines = [line for line in _lines(ax) if len(line[0]) == len(v) + 1]
    assert len(outlines) == 3
    for (x, y), i in zip(outlines, picks, strict=True):
        c, s = math.cos(traj.theta[i]), math.sin(traj.theta[i])
        world = np.array([traj.x[i], traj.y[i]]) + (v - centroid) @ np.array([[c, s], [-s, c]])
        np.testing.assert_allclose(np.stack([x, y], 1)[:-1], world, atol=1e-12)
    # Finger circles of the documented radius, centred on the finger path.
    circles = [p for p in ax.patches if isinstance(p, Circle)]
    assert len(circles) == 3 and all(p.radius == 1.0 for p in circles)
    for p, i in zip(circles, picks, strict=True):
        np.testing.assert_allclose(p.center, pushjax.finger_motion(push, traj.t[i])[0])
    # The centroid path (dashed) covers exactly the valid samples.
    np.testing.assert_array_equal(_lines(ax)[-1][1], traj.y[traj.valid])


def _polygon_centroid(v):
    from conftest import polygon_reference

    return polygon_reference(v)


def test_plot_push_uses_four_given_axes_and_shades_modes():
    system, push, traj = _system(), _push(), _trajectory()
    fig = Figure()
    axes = fig.subplots(1, 4)
    assert pushjax.plot_push(system, push, traj, axes=axes) is fig
    scene, u_ax, omega_ax, fn_ax = axes
    assert scene.get_title() == "push: completed at t = 0.425 s"
    for ax, column in [(u_ax, traj.u), (omega_ax, traj.omega), (fn_ax, traj.f_n)]:
        t, y = _lines(ax)[0]
        np.testing.assert_array_equal(t, traj.t[traj.valid])
        np.testing.assert_array_equal(y, column[traj.valid])
    labels = {text.get_text() for text in u_ax.get_legend().get_texts()}
    assert labels == {"frictionless", "rolling"}
    # u panel: the contact edge's ends, u_lo and u_hi.
    levels = sorted(line.get_ydata()[0] for line in u_ax.lines[1:])
    np.testing.assert_allclose(levels, [float(system.u_lo), float(system.u_hi)])


def test_wrong_axes_are_an_input_error():
    fig = Figure()
    with pytest.raises(pushjax.InputError, match="axes: expected 3 matplotlib Axes"):
        pushjax.plot_figure4(_trial_result(), axes=fig.subplots(1, 2))
    other = Figure().subplots()
    with pytest.raises(pushjax.InputError, match="one figure"):
        pushjax.plot_figure1(_system(), _push(), _trial_result(), axes=[fig.subplots(), other])


def test_plot_figure1_marks_contacts_on_both_scenes():
    system, push, result = _system(), _push(), _trial_result()
    fig = pushjax.plot_figure1(system, push, result, instants=4, title="t")
    try:
        assert len(fig.axes) == 2
        np.testing.assert_allclose(fig.get_size_inches(), [11, 5.5])
        for ax, title in zip(fig.axes, ["(a) actual scene", "(b) perceived scene"], strict=True):
            assert ax.get_title() == title
            # 4 instants: a dot (finger contact) and a cross (other contact) each.
            markers = [line.get_marker() for line in ax.lines]
            assert markers.count("o") == 4 and markers.count("x") == 4
        # The actual scene's contact dot is at p_F + r n(s), n = (cos s/r, sin s/r).
        dot = next(line for line in fig.axes[0].lines if line.get_marker() == "o")
        p_F = np.asarray(pushjax.finger_motion(push, result.t[0])[0])
        phi = result.s[0] / 1.0
        np.testing.assert_allclose(
            [dot.get_xdata()[0], dot.get_ydata()[0]],
            p_F + [math.cos(phi), math.sin(phi)],
            atol=1e-12,
        )
    finally:
        plt.close(fig)


def test_scene_poses_put_the_centroid_at_distance_r_plus_d_and_u():
    system, push, result = _system(), _push(), _trial_result()
    for estimate, s, u in [(False, result.s, result.u), (True, result.s_hat, result.u_hat)]:
        poses = pushjax.scene_poses(system, push, result, estimate=estimate)
        p_F = np.stack([np.asarray(pushjax.finger_motion(push, t)[0]) for t in result.t])
        gap = np.hypot(poses.x - p_F[:, 0], poses.y - p_F[:, 1])
        r_plus_d = 1.0 + float(system.d)
        np.testing.assert_allclose(gap, np.hypot(r_plus_d, u), rtol=1e-12)
        np.testing.assert_array_equal(poses.valid, result.valid)
        # Edge 0 lies along y = 0 below the body: the object is unrotated when the
        # finger pushes straight up, n = (0, 1), i.e. at φ = s/r = π/2; θ = φ - π/2.
        np.testing.assert_allclose(poses.theta, s / 1.0 - math.pi / 2, atol=1e-12)


TABLE1_RECORDS = [
    dict(
        contact="frictionless",
        a_F=0.0,
        estimator="gho",
        successes=27,
        tests=30,
        mean_time=0.4,
        paper_successes=30,
        paper_tests=30,
        paper_mean_time=0.5,
        **{"lambda": 5.0},
    ),
    dict(
        contact="rolling",
        a_F=10.0,
        estimator="gho",
        inverse="damped",
        successes=0,
        tests=30,
        mean_time=None,
        paper_successes=24,
        paper_tests=30,
        paper_mean_time=0.7,
        **{"lambda": 10.0},
    ),
]


def test_plot_table1_bars_are_the_rates_and_times():
    fig = Figure()
    rate_ax, time_ax = fig.subplots(2, 1)
    assert pushjax.plot_table1(TABLE1_RECORDS, axes=[rate_ax, time_ax]) is fig
    heights = [p.get_height() for p in rate_ax.patches]
    np.testing.assert_allclose(heights, [30 / 30, 24 / 30, 27 / 30, 0 / 30])
    times = [p.get_height() for p in time_ax.patches]
    np.testing.assert_allclose(times, [0.5, 0.7, 0.4, np.nan])
    labels = [label.get_text() for label in time_ax.get_xticklabels()]
    assert labels == ["frict a=0 λ=5\ngho", "rolli a=10 λ=10\ngho/damped"]


def _calibration():
    t = np.linspace(0.0, 0.1, 5)
    recordings = [SimpleNamespace(t=t), SimpleNamespace(t=t[:4])]
    before = [np.stack([t, -t], 1) * 100, np.ones((4, 2))]
    after = [np.stack([t, -t], 1), np.zeros((4, 2))]
    return SimpleNamespace(initial_residuals=before, residuals=after), recordings


def test_plot_calibration_residuals_draws_each_bridge_before_and_after():
    result, recordings = _calibration()
    fig = pushjax.plot_calibration_residuals(result, recordings)
    try:
        np.testing.assert_allclose(fig.get_size_inches(), [10, 6])
        axes = np.reshape(fig.axes, (2, 2))
        for row, residuals in enumerate([result.initial_residuals, result.residuals]):
            for col in range(2):
                drawn = _lines(axes[row, col])
                assert len(drawn) == len(recordings)
                for (t, y), rec, r in zip(drawn, recordings, residuals, strict=True):
                    np.testing.assert_array_equal(t, rec.t)
                    np.testing.assert_array_equal(y, r[:, col])
    finally:
        plt.close(fig)


def test_save_scene_gif_writes_the_frames(tmp_path):
    from PIL import Image

    path = tmp_path / "scene.gif"
    before = plt.get_fignums()
    pushjax.save_scene_gif(_system(), _push(), _trial_result(), path, frames=5, fps=10)
    assert plt.get_fignums() == before  # drawn off pyplot: nothing left open
    with Image.open(path) as gif:
        assert gif.format == "GIF" and gif.n_frames == 5
        assert gif.size == (9 * 100, int(4.5 * 100))  # 9 x 4.5 in at PillowWriter's 100 dpi
