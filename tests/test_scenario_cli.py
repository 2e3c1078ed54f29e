"""Scenario files and the `pushjax simulate` command: schema, errors, CSV output."""

from __future__ import annotations

import csv
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from conftest import polygon_reference

import pushjax
from pushjax._cli import main
from pushjax._cli._scenario import ScenarioError, load_scenario

VERTICES = [[0, 0], [6, 0], [7, 2.5], [5.5, 5], [2.5, 5.5], [-0.5, 4], [-1, 1.5]]
GOOD = textwrap.dedent(
    f"""
    [object]
    vertices = {VERTICES}
    contact_edge = 0
    mass = 100.0
    [finger]
    radius = 1.0
    [friction]
    support = 0.3
    contact = "inf"
    gravity = 981.0
    [push]
    velocity = [0.0, 5.0]
    acceleration = [[0.5, 0.0, 10.0]]
    duration = 0.6
    [initial]
    contact = 0.7
    normal_angle = 90.0
    """
)


def _write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _edit(old: str, new: str) -> str:
    assert old in GOOD, old
    return GOOD.replace(old, new)


def test_good_scenario_parses_to_the_documented_state(tmp_path):
    sc = load_scenario(_write(tmp_path, GOOD))
    # s0 = r * normal_angle, u0, omega0 = 0, v_T0 = v_F . T with T = J n = (-1, 0).
    np.testing.assert_allclose(np.asarray(sc.state0), [np.pi / 2, 0.7, 0.0, 0.0], atol=1e-15)
    assert np.isinf(float(sc.system.contact_mu))
    assert float(sc.system.mass) == 100.0 and sc.duration == 0.6


BAD_CASES = {
    "missing key": (_edit("radius = 1.0\n", ""), "finger.radius: missing required key"),
    "missing section": (_edit("[finger]\nradius = 1.0\n", ""), "[finger]: missing section"),
    "unknown key": (
        _edit("mass = 100.0", "mass = 100.0\ncolour = 3"),
        "object.colour: unknown key",
    ),
    "unknown section": (GOOD + "\n[extra]\nx = 1\n", "[extra]: unknown section"),
    "wrong type": (
        _edit("support = 0.3", 'support = "high"'),
        "friction.support: must be a number",
    ),
    "wrong type edge": (_edit("contact_edge = 0", "contact_edge = 0.5"), "object.contact_edge"),
    "bad mu_c string": (_edit('contact = "inf"', 'contact = "big"'), "friction.contact"),
    "negative mu": (_edit("support = 0.3", "support = -0.3"), "friction.support: must be >= 0"),
    "self-intersecting": (
        _edit(
            "vertices = [[0, 0], [6, 0], [7, 2.5], [5.5, 5], [2.5, 5.5], [-0.5, 4], [-1, 1.5]]",
            "vertices = [[0, 0], [4, 4], [4, 0], [0, 4]]",
        ),
        "edges 0 and 2 intersect",
    ),
    "too few vertices": (
        _edit(
            "vertices = [[0, 0], [6, 0], [7, 2.5], [5.5, 5], [2.5, 5.5], [-0.5, 4], [-1, 1.5]]",
            "vertices = [[0, 0], [6, 0]]",
        ),
        "at least 3 vertices",
    ),
    "edge out of range": (_edit("contact_edge = 0", "contact_edge = 7"), "must be in 0..6"),
    "contact outside edge": (_edit("contact = 0.7", "contact = 3.5"), "initial.contact"),
    "zero radius": (_edit("radius = 1.0", "radius = 0.0"), "finger.radius: must be finite and > 0"),
    "bad duration": (_edit("duration = 0.6", "duration = -1"), "push.duration"),
    "bad acceleration": (
        _edit("acceleration = [[0.5, 0.0, 10.0]]", "acceleration = [[0.5, 0.0]]"),
        "push.acceleration",
    ),
    "not toml": ("[object\nvertices = ", "not valid TOML"),
}


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_bad_scenario_is_one_line_exit_2(case, tmp_path, capsys):
    text, expected = BAD_CASES[case]
    path = _write(tmp_path, text)
    with pytest.raises(ScenarioError, match=None) as err:
        load_scenario(path)
    assert expected in str(err.value)
    code = main(["simulate", str(path), "--out", str(tmp_path / "t.csv")])
    captured = capsys.readouterr()
    assert code == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0] and str(path) in lines[0]
    assert "Traceback" not in captured.err


def test_missing_file_and_bad_option_exit_2(tmp_path, capsys):
    assert main(["simulate", str(tmp_path / "nope.toml")]) == 2
    assert "cannot read scenario file" in capsys.readouterr().err
    assert main(["simulate"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "required" in err[0]
    assert main(["frobnicate"]) == 2


def test_simulate_command_writes_the_documented_csv(tmp_path):
    path = _write(tmp_path, GOOD)
    out = tmp_path / "traj.csv"
    assert main(["simulate", str(path), "--out", str(out), "--samples", "61"]) == 0
    with open(out) as f:
        rows = list(csv.reader(f))
    header = rows[0]
    assert header == [*pushjax.TRAJECTORY_COLUMNS, "outcome"]
    body = np.array([[float(x) for x in r[:-1]] for r in rows[1:]])
    assert len(rows) - 1 == 61 and {r[-1] for r in rows[1:]} == {"completed"}
    assert np.all(np.isfinite(body))
    np.testing.assert_allclose(body[:, 0], np.linspace(0, 0.6, 61), atol=1e-12)
    # Rolling contact: u + s is constant, and the mode column says rolling.
    np.testing.assert_allclose(body[:, 1] + body[:, 2], body[0, 1] + body[0, 2], atol=1e-9)
    assert set(body[:, 10].astype(int)) == {int(pushjax.Mode.ROLLING)}
    # Contact geometry, independently of pushjax: the contact point is r from the
    # finger centre along n, and the centroid is d further along n (d: its distance
    # from the edge-0 line) and u along the edge, so |centroid - p_F| = sqrt((r + d)^2
    # + u^2) exactly. The finger starts at the origin moving north at 5 cm/s, with
    # 10 cm/s^2 for 0.5 s, then 10 cm/s.
    t, u, centroid = body[:, 0], body[:, 2], body[:, 5:7]
    y_finger = np.where(t <= 0.5, 5 * t + 5 * t**2, 3.75 + 10 * (t - 0.5))
    _, c, _ = polygon_reference(VERTICES)
    d = abs(c[1] - VERTICES[0][1])  # edge 0 runs along y = 0
    distance = np.hypot(centroid[:, 0], centroid[:, 1] - y_finger)
    # 1e-9: the CSV's 12 significant digits on lengths of a few cm.
    np.testing.assert_allclose(distance, np.sqrt((1.0 + d) ** 2 + u**2), atol=1e-9)


def test_cli_subprocess_help_and_error_without_traceback(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "pushjax", "--help"], capture_output=True, text=True, check=False
    )
    assert r.returncode == 0 and "simulate" in r.stdout
    bad = _write(tmp_path, _edit("contact = 0.7", "contact = 99.0"))
    r = subprocess.run(
        [sys.executable, "-m", "pushjax", "simulate", str(bad)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert "initial.contact" in r.stderr
