"""`pushjax record` and `pushjax calibrate`: outputs, and one-line exit-2 errors."""

import json
import math

import numpy as np
import pytest

import pushjax
from pushjax._cli import main
from tests import calibration_cases as cases


def _scenario(tmp_path, k=0, **overrides):
    velocity, segments, contact = cases.PUSHES[k]
    spec = dict(velocity=velocity, segments=segments, contact=contact) | overrides
    path = tmp_path / f"scenario{k}.toml"
    path.write_text(cases.scenario_text(**spec))
    return path


def _one_error_line(capsys):
    err = capsys.readouterr().err.strip().splitlines()
    errors = [line for line in err if not line.startswith("[calibrate]")]
    assert len(errors) == 1, err
    assert errors[0].startswith("pushjax: error:") and "Traceback" not in errors[0]
    return errors[0]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """Three recordings written by `pushjax record`, noise 150 dyn, seeds 0-2."""
    tmp = tmp_path_factory.mktemp("rec")
    paths = []
    for k in range(len(cases.PUSHES)):
        out = tmp / f"rec{k}.csv"
        code = main(
            [
                "record",
                str(_scenario(tmp, k)),
                "--offset",
                "600,-400",
                "--rotation",
                "1.5",
                "--noise",
                str(cases.NOISE),
                "--seed",
                str(k),
                "--rate",
                str(cases.RATE),
                "--out",
                str(out),
            ]
        )
        assert code == 0
        paths.append(out)
    return tmp, paths


def test_record_writes_a_readable_recording_with_its_truth(recorded):
    _, paths = recorded
    rec = pushjax.read_recording(paths[0])
    assert rec.num_samples == int(cases.DURATION * cases.RATE) + 1
    truth = json.loads(rec.comments[0].removeprefix("pushjax record: "))
    assert truth["offset"] == [600.0, -400.0] and truth["rotation_deg"] == 1.5
    assert truth["contact"] == cases.PUSHES[0][2]
    # The readings are the noise-free ones plus noise of the stated size.
    clean = cases.clean_recordings()[0]
    np.testing.assert_allclose(rec.finger, clean.finger, atol=1e-12)
    noise = rec.raw - clean.raw
    assert abs(noise.std() - cases.NOISE) < 6 * cases.NOISE / math.sqrt(2 * noise.size)


def test_calibrate_prints_the_json_and_writes_the_plot(recorded, capsys):
    tmp, paths = recorded
    out = tmp / "cal"
    argv = ["calibrate", str(_scenario(tmp)), *map(str, paths)]
    code = main([*argv, "--fit", "offset,rotation,gain", "--json", "--out", str(out)])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert set(summary) >= {"offset", "rotation_deg", "gain", "stderr", "contacts", "loss"}
    assert json.loads((out / "calibration.json").read_text()) == summary
    # The residual figure: a PNG of 10 x 6 in at the commands' 120 dpi.
    png = (out / "residuals.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert (int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big")) == (1200, 720)
    se = summary["stderr"]
    assert np.all(np.abs(np.subtract(summary["offset"], [600, -400])) < 6 * np.array(se["offset"]))
    assert abs(summary["rotation_deg"] - 1.5) < 6 * se["rotation_deg"]
    assert np.all(np.abs(np.subtract(summary["gain"], 1.0)) < 6 * np.array(se["gain"]))
    assert np.all(
        np.abs(np.subtract(summary["contacts"], cases.true_contacts()))
        < 6 * np.array(se["contacts"])
    )
    # At the optimum the residuals are the noise: with n readings and p fitted
    # parameters the d.o.f.-corrected noise estimate has standard error
    # NOISE / sqrt(2 (n - p)).
    n = 2 * sum(pushjax.read_recording(path).num_samples for path in paths)
    p = 5 + len(paths)  # offset (2), rotation, gain (2); one u0 per recording
    assert abs(summary["noise"] - cases.NOISE) < 6 * cases.NOISE / math.sqrt(2 * (n - p))
    assert summary["loss"] < summary["initial_loss"]
    assert summary["outcomes"] == ["completed"] * 3


def test_record_refuses_a_push_that_loses_contact(tmp_path, capsys):
    # The finger brakes harder than support friction can stop the object: separation.
    scenario = _scenario(tmp_path, segments=[[0.4, 0.0, -500.0]])
    code = main(
        ["record", str(scenario), "--rate", str(cases.RATE), "--out", str(tmp_path / "r.csv")]
    )
    assert code == 2
    assert "ended early" in _one_error_line(capsys)


def _write(tmp_path, name, rec_or_text):
    path = tmp_path / name
    if isinstance(rec_or_text, str):
        path.write_text(rec_or_text)
    else:
        pushjax.write_recording(path, rec_or_text)
    return path


def _bad_recordings(tmp_path):
    clean = cases.clean_recordings()[0]
    header = ",".join(pushjax.RECORDING_COLUMNS)

    def rows(t, finger, raw):
        return "\n".join(
            ",".join(f"{x:.17g}" for x in (ti, *fi, *ri))
            for ti, fi, ri in zip(t, finger, raw, strict=True)
        )

    text = rows(clean.t, clean.finger, clean.raw)
    lines = text.splitlines()
    swapped = lines[:10] + [lines[11], lines[10]] + lines[12:]
    nan = lines[:5] + [lines[5].rsplit(",", 1)[0] + ",nan"] + lines[6:]
    t = clean.t.copy()
    smooth = np.stack([0.2 * np.sin(3 * t), 5 * t], axis=1)
    return {
        "missing column": (
            "t,finger_x,finger_y,raw_x\n" + "\n".join(r.rsplit(",", 1)[0] for r in lines),
            "missing column(s) raw_y",
        ),
        "non-monotonic time": (header + "\n" + "\n".join(swapped), "not strictly increasing"),
        "NaN": (header + "\n" + "\n".join(nan), "column raw_y: nan"),
        "too few samples": (header + "\n" + "\n".join(lines[:12]), "only 12 samples"),
        "never touches": (
            pushjax.Recording(clean.t, clean.finger, 40.0 + 0 * clean.raw),
            "the finger never touches the object",
        ),
        "non-uniform time": (
            header + "\n" + rows(t * (1 + 0.01 * t), clean.finger, clean.raw),
            "not uniformly sampled",
        ),
        "finger path": (
            pushjax.Recording(clean.t, smooth, clean.raw),
            "no push with piecewise-constant acceleration fits it",
        ),
    }


@pytest.mark.parametrize(
    "case",
    [
        "missing column",
        "non-monotonic time",
        "NaN",
        "too few samples",
        "never touches",
        "non-uniform time",
        "finger path",
    ],
)
def test_bad_recordings_exit_2_with_one_line(tmp_path, capsys, case):
    content, message = _bad_recordings(tmp_path)[case]
    bad = _write(tmp_path, "bad.csv", content)
    good = _write(tmp_path, "good.csv", cases.clean_recordings()[1])
    code = main(["calibrate", str(_scenario(tmp_path)), str(good), str(bad), "--json"])
    assert code == 2
    line = _one_error_line(capsys)
    assert message in line and "bad.csv" in line, line


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--fit", "offset,tilt"], "--fit: expected a comma-separated subset"),
        (["--grid", "0"], "--grid: must be >= 1"),
    ],
)
def test_bad_options_exit_2(tmp_path, capsys, argv, message):
    good = _write(tmp_path, "good.csv", cases.clean_recordings()[1])
    assert main(["calibrate", str(_scenario(tmp_path)), str(good), *argv]) == 2
    assert message in _one_error_line(capsys)


def test_record_bad_options_exit_2(tmp_path, capsys):
    argv = ["record", str(_scenario(tmp_path)), "--out", str(tmp_path / "r.csv")]
    assert main([*argv, "--offset", "1"]) == 2
    assert "--offset: expected two numbers" in _one_error_line(capsys)
    assert main([*argv, "--gain", "1,-1"]) == 2
    assert "gains must be > 0" in _one_error_line(capsys)
