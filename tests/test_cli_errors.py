"""Input errors against bugs: `pushjax.InputError` is one line and exit code 2; anything
else is a traceback; `--debug` shows the traceback of an input error too.

Every case here fails before a simulation is compiled, except where a command's
library call is replaced by a stub that raises, so the file runs in seconds.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import pushjax
import pushjax._simulation
from pushjax._cli import CLIError, main
from pushjax._cli._scenario import ScenarioError

SCENARIO = textwrap.dedent(
    f"""
    [object]
    vertices = {pushjax.PAPER_HEPTAGON}
    contact_edge = 0
    [finger]
    radius = 1.0
    [friction]
    support = 0.3
    contact = 0.0
    [push]
    velocity = [0.0, 5.0]
    duration = 0.5
    [initial]
    contact = 0.7
    normal_angle = 90.0
    """
)


@pytest.fixture
def good(tmp_path):
    path = tmp_path / "good.toml"
    path.write_text(SCENARIO)
    return path


def _mit_rows(n=30, late=None):
    rows = [[1.4767e9 + 0.004 * i, 0.4, -0.1, 0.5] for i in range(n)]
    if late is not None:  # row `late` stamped 10 periods before the row above it
        rows[late][0] = rows[late - 1][0] - 0.04
    return rows


@pytest.fixture
def mit(tmp_path):
    """MIT Push files that the reader refuses: a duplicate key, a gross step back."""
    streams = {k: _mit_rows() for k in ("tip_pose", "ft_wrench", "object_pose")}
    dup = tmp_path / "dup.json"
    dup.write_text(json.dumps(streams)[:-1] + ', "object_pose": ' + json.dumps(_mit_rows()) + "}")
    gross = tmp_path / "gross.json"
    gross.write_text(json.dumps({**streams, "object_pose": _mit_rows(late=12)}))
    return {"dup": dup, "gross": gross}


@pytest.fixture
def bad(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(SCENARIO.replace("contact = 0.7", "contact = 99.0"))
    return path


def test_the_input_errors_are_one_class_and_value_errors():
    for cls in (ScenarioError, pushjax.RecordingError, CLIError):
        assert issubclass(cls, pushjax.InputError)
    assert issubclass(pushjax.InputError, ValueError)


def _one_line(capsys) -> str:
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("pushjax") and "Traceback" not in captured.err
    return lines[0]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["simulate", "{bad}"], "initial.contact"),
        (["simulate", "{good}", "--samples", "1"], "--samples: must be >= 2"),
        (["simulate", "{missing}"], "cannot read scenario file"),
        (["simulate"], "the following arguments are required"),
        (["observability", "{good}", "--order", "9"], "--order: must be in 1..6"),
        (["record", "{good}", "--out", "{tmp}/r.csv", "--gain", "1,0"], "gains must be > 0"),
        (["calibrate", "{good}", "{missing}"], "cannot read recording"),
        (["estimate", "{missing}", "{good}"], "cannot read scenario file"),
        (["estimate", "{good}", "{missing}.csv"], "cannot read recording"),
        (["estimate", "{good}", "{good}"], "cannot tell the format"),
        (["table1", "--trials", "0"], "--trials: must be >= 1"),
        (["table1", "--noise", "-1"], "--noise: must be a number of degrees >= 0"),
        (["figure1", "--out", "{tmp}/f", "--duration", "-1"], "--duration: must be"),
        (["figure1", "--out", "{tmp}/f", "--error", "99"], "--u0 + --error"),
        (["demo", "--out", "{tmp}/d", "--contact", "99"], "initial.contact"),
        (["demo", "--out", "{good}"], "File exists"),  # an OSError: --out is a file
        # --out before anything is read (the recording is missing) or run.
        (["estimate", "{good}", "{missing}.csv", "--out", "{good}"], "--out: "),
        (["estimate", "{good}", "{missing}.csv", "--out", "{good}/sub"], "--out: cannot write"),
        (["table1", "--out", "{good}"], "--out: "),
        (["estimate", "{good}", "{dup}"], "duplicate key 'object_pose'"),
        (["estimate", "{good}", "{gross}"], "object_pose: row 12 has t = "),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, good, bad, mit, capsys, argv, message):
    names = {"good": good, "bad": bad, "missing": tmp_path / "missing", "tmp": tmp_path, **mit}
    code = main([arg.format(**names) for arg in argv])
    line = _one_line(capsys)
    assert code == 2
    assert message in line, line


def _broken(error):
    def simulate(*args, **kwargs):
        raise error

    return simulate


@pytest.mark.parametrize("error", [ValueError("shapes (3,) and (4,) differ"), KeyError("mode")])
def test_a_bug_in_a_command_propagates_instead_of_exit_2(good, monkeypatch, capsys, error):
    # A ValueError from inside the library is a bug, not bad input: it must not be
    # turned into a one-line message.
    monkeypatch.setattr(pushjax._simulation, "simulate", _broken(error))
    with pytest.raises(type(error)) as raised:
        main(["simulate", str(good)])
    assert raised.value is error
    assert capsys.readouterr().err == ""


def test_a_bug_shows_a_traceback_and_exit_code_1(good):
    program = textwrap.dedent(
        """
        import sys

        import pushjax._simulation
        from pushjax._cli import main


        def simulate(*args, **kwargs):
            raise ValueError("an internal bug")


        pushjax._simulation.simulate = simulate
        sys.exit(main(sys.argv[1:]))
        """
    )
    r = subprocess.run(
        [sys.executable, "-c", program, "simulate", str(good)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert r.returncode == 1, r.stderr
    assert "Traceback (most recent call last)" in r.stderr
    assert r.stderr.strip().splitlines()[-1] == "ValueError: an internal bug"


@pytest.mark.parametrize(
    "argv",
    [
        ["--debug", "simulate", "{bad}"],
        ["simulate", "{bad}", "--debug"],
        ["--debug", "table1", "--trials", "0"],
        ["--debug", "simulate"],  # a parse error
    ],
)
def test_debug_shows_the_traceback_of_an_input_error(bad, capsys, argv):
    code = main([arg.format(bad=bad) for arg in argv])
    err = capsys.readouterr().err
    assert code == 2
    assert "Traceback (most recent call last)" in err
    assert "InputError" in err or "Error:" in err
    assert err.strip().splitlines()[-1].startswith("pushjax")


#: `pushjax ARGV` through the console script, in a fresh process: its exit code, whether
#: it printed the usage, and whether JAX was imported.
HELP_PROGRAM = """
import contextlib, io, json, sys
import _pushjax_cli
sys.argv = ["pushjax", *sys.argv[1:]]
out = io.StringIO()
with contextlib.redirect_stdout(out):
    code = _pushjax_cli.main()
print(json.dumps({"code": code, "usage": out.getvalue().startswith("usage: pushjax"),
                  "jax": "jax" in sys.modules, "pushjax": "pushjax" in sys.modules}))
"""


@pytest.mark.parametrize("argv", [["--help"], ["estimate", "--help"], ["table1", "-h"], []])
def test_help_imports_no_jax(argv):
    """Help is answered from the parsers alone: `pushjax --help` needs no JAX (seconds
    to import), and leaves no part of the package imported."""
    r = subprocess.run(
        [sys.executable, "-c", HELP_PROGRAM, *argv],
        capture_output=True,
        text=True,
        check=False,
        cwd=Path(__file__).resolve().parent.parent,
    )
    assert r.returncode == 0, r.stderr
    result = json.loads(r.stdout.strip().splitlines()[-1])
    assert result == {"code": 0 if argv else 2, "usage": True, "jax": False, "pushjax": False}


def test_debug_is_in_the_help(capsys):
    with pytest.raises(SystemExit):
        main(["simulate", "--help"])
    assert "--debug" in capsys.readouterr().out


HEPTAGON = pushjax.PAPER_HEPTAGON


def _system():
    return pushjax.PushSystem(HEPTAGON, edge=0, finger_radius=1.0, support_mu=0.3)


#: One bad argument for each constructor or entry point that validates user input.
LIBRARY_CASES = {
    "polygon": lambda: pushjax.Polygon([[0, 0], [1, 0]]),
    "finger": lambda: pushjax.Finger(0.0),
    "edge": lambda: pushjax.PushSystem(HEPTAGON, edge=7),
    "support_mu": lambda: pushjax.PushSystem(HEPTAGON, support_mu=-1.0),
    "push": lambda: pushjax.Push([0.0, 5.0], [[-1.0, 0.0, 0.0]]),
    "initial_state": lambda: pushjax.initial_state(
        _system(), pushjax.Push([0.0, 5.0]), contact=99.0, normal_angle=math.pi / 2
    ),
    "force_sensor": lambda: pushjax.ForceSensor(gain=(1.0, -1.0)),
    "angle_sensor": lambda: pushjax.AngleSensor(rate=0.0),
    "contact_system": lambda: pushjax.frictionless_contact_system(_system(), drift="wrong"),
    "linear_system": lambda: pushjax.linear_system([[1.0, 2.0]], [], [[1.0, 0.0]]),
    "lie_words": lambda: pushjax.lie_words(2, -1),
    "gain": lambda: pushjax.gho_gain(0, 5.0),
    "observer": lambda: pushjax.GHOObserver(_system(), pushjax.Push([0, 5]), inverse="bogus"),
    "newton": lambda: pushjax.NewtonEstimator(_system(), pushjax.Push([0, 5]), window=0.0),
    "trial_config": lambda: pushjax.TrialConfig(_system(), duration=-1.0),
    "table1_system": lambda: pushjax.table1_system("sticky"),
    "figure1_trial": lambda: pushjax.figure1_trial(duration=-1.0),
    "stack": lambda: pushjax.stack([]),
    "calibrate": lambda: pushjax.calibrate(_system(), [], normal_angle=math.pi / 2),
    "recording": lambda: pushjax.check_recording([0.0, 1.0], [[0, 0]] * 2, [[0, 0]] * 2),
    "mitpush": lambda: pushjax.check_mitpush([[0, 0, 0]], [[0, 0, 0, 0]], [[0, 0, 0, 0]]),
    "estimate_recording": lambda: pushjax.prepare_recording(
        _system(), pushjax.PushRecording(*([None] * 4)), fit=("friction",)
    ),
    "estimate_pressure_std": lambda: pushjax.prepare_recording(
        _system(), pushjax.PushRecording(*([None] * 4)), pressure_std=2.0
    ),
}


@pytest.mark.parametrize("case", sorted(LIBRARY_CASES))
def test_library_validation_raises_input_error(case):
    with pytest.raises(pushjax.InputError) as err:
        LIBRARY_CASES[case]()
    message = str(err.value)
    assert message and "\n" not in message.strip()
