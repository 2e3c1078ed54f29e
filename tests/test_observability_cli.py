"""`pushjax observability`: JSON report, plot, and one-line errors (exit code 2)."""

import json

import numpy as np
import pytest

from pushjax import PAPER_HEPTAGON
from pushjax._cli import main

SCENARIO = """
[object]
vertices = {vertices}
contact_edge = 0
[finger]
radius = 1.0
[friction]
support = 0.0
contact = 0.0
[push]
velocity = [1.0, 5.0]
duration = 1.0
[initial]
contact = 0.7
normal_angle = 90.0
"""


@pytest.fixture
def scenario(tmp_path):
    path = tmp_path / "push.toml"
    path.write_text(SCENARIO.format(vertices=PAPER_HEPTAGON))
    return path


def _run(capsys, *argv):
    code = main(["observability", *map(str, argv)])
    out, err = capsys.readouterr()
    return code, out, err


def test_json_report(scenario, capsys):
    code, out, err = _run(capsys, scenario, "--state", "1.5,0.7,0.3,4", "--json")
    assert code == 0, err
    report = json.loads(out)
    assert report["dimension"] == 6
    assert report["rank"] == 6 and report["full_rank"]
    assert report["order"] == 3
    sv = np.array(report["singular_values"])
    assert sv.shape == (6,) and np.all(np.diff(sv) <= 0)
    np.testing.assert_allclose(report["normalised_singular_values"], sv / sv[0])
    np.testing.assert_allclose(report["tolerance"], report["rtol"] * sv[0])
    # v_FT, v_FN: the finger velocity (1, 5) in the frame at s = 1.5 (r = 1), N = -n.
    phi = 1.5
    n, t = np.array([np.cos(phi), np.sin(phi)]), np.array([-np.sin(phi), np.cos(phi)])
    state = report["state"]
    np.testing.assert_allclose([state["v_FT"], state["v_FN"]], [t @ [1, 5], -(n @ [1, 5])])
    assert [state[k] for k in ("s", "u", "omega", "v_T")] == [1.5, 0.7, 0.3, 4.0]
    assert report["gho"]["rank"] == 4 and report["gho"]["condition_number"] > 1


def test_default_state_and_plot(scenario, tmp_path, capsys):
    png = tmp_path / "map.png"
    code, out, err = _run(capsys, scenario, "--plot", png, "--grid", "5")
    assert code == 0, err
    assert "rank 6 of 6" in out
    # The scenario starts at ω = 0 with v_T = v_FT: the GHO map is singular there.
    assert "GHO map: rank 2 of 4" in out
    # A PNG of the figure's 11 x 4.4 in at the commands' 120 dpi.
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert (int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")) == (1320, 528)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--state", "1,2,3"], "--state: expected 4 comma-separated numbers"),
        (["--state", "1,0.5,x,4"], "--state: omega must be a number"),
        (["--state", "1,0.5,nan,4"], "--state: omega must be finite"),
        (["--state", "1,9,0,4"], "--state: u = 9.0 is not on contact edge 0"),
        (["--order", "7"], "--order: must be in 1..6"),
        (["--order", "two"], "--order: must be"),
        (["--grid", "1"], "--grid: must be >= 2"),
        (["--drift", "wrong"], "invalid choice"),
    ],
)
def test_bad_input_is_one_line_exit_2(scenario, capsys, argv, message):
    code, out, err = _run(capsys, scenario, *argv)
    assert code == 2
    assert out == ""
    assert err.count("\n") == 1 and err.startswith("pushjax")
    assert message in err


def test_bad_scenario_is_one_line_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(SCENARIO.format(vertices=PAPER_HEPTAGON).replace("radius = 1.0", "radius = -1"))
    code, out, err = _run(capsys, bad, "--json")
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "finger.radius" in err
    code, out, err = _run(capsys, tmp_path / "missing.toml")
    assert code == 2 and err.count("\n") == 1 and "cannot read scenario file" in err
