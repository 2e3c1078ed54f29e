"""Reading recordings as their owners write them, and the estimate command's outputs.

- MIT Push files: time stamps out of order (put in order, counted), exact duplicates
  (merged), repeated stamps with other values (averaged), gross disorder and duplicate
  JSON keys (refused with one line naming the key and the row), on the shared
  mismatched data (`../shared/data/mitpush-mismatch`, whose `truth.json` lists the
  rows stamped out of order) and on small files built here.
- The streaming reader: the same arrays and the same errors (JSON's own line and column)
  as `json.loads` gives, whatever the size of the chunks it reads, in less memory than
  the file's text.
- `pushjax estimate`: the files of a recording are written before its lines are
  printed, a closed stdout ends it quietly, and each recording's repairs and status
  reach stderr and `estimate.json`. The fit is replaced by a stub here (the fits
  themselves are tested in `test_estimate.py`), so the file runs in seconds.
"""

from __future__ import annotations

import json
import math
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

import pushjax
import pushjax._experiments._recorded_push as recorded_push
import pushjax._plotting
from pushjax._cli import main
from pushjax._sensing import _mitpush

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "mitpush-mismatch"
T0, H = 1.4767e9, 0.004
#: Unix stamps near 1.5e9 s are resolved to 0.24 µs: steps between them to about that.
STAMP = 1e-6


def _rows(n=40, t0=T0, yaw=0.5):
    """`n` rows `[t, x, y, yaw]` at `H` s from `t0`, each with its own values."""
    i = np.arange(n, dtype=float)
    return np.column_stack([t0 + H * i, 0.4 + 1e-3 * i, -0.1 + 2e-3 * i, np.full(n, yaw)])


def _write(tmp_path, tip=None, wrench=None, pose=None, name="push.json") -> Path:
    """An MIT file of the three streams (rows as given, in their order)."""
    path = tmp_path / name
    streams = [_rows() if s is None else np.asarray(s, float) for s in (tip, wrench, pose)]
    data = dict(zip(pushjax.MITPUSH_KEYS, (s.tolist() for s in streams), strict=True))
    path.write_text(json.dumps(data))
    return path


def _error(path, **kwargs) -> str:
    with pytest.raises(pushjax.RecordingError) as info:
        pushjax.read_mitpush(path, **kwargs)
    text = str(info.value)
    assert "\n" not in text and text.startswith(f"{path}: "), text
    return text


# --- The shared mismatched recordings ---------------------------------------------------


@pytest.fixture(scope="module")
def shared():
    if not (SHARED / "truth.json").is_file():
        pytest.skip(f"no shared data at {SHARED}")
    truth = json.loads((SHARED / "truth.json").read_text())["files"]
    # The file with the most rows stamped out of order, and the one with the fewest.
    ranked = sorted(truth, key=lambda e: len(e["out_of_order"]["rows"]))
    return {e["file"]: e for e in (ranked[0], ranked[-1])}


def test_shared_recordings_read_with_their_rows_put_in_order(shared):
    for name, truth in shared.items():
        path = SHARED / name
        rec = pushjax.read_mitpush(path)
        late = truth["out_of_order"]
        repairs = rec.repairs.object_pose
        # The rows that truth.json says carry a late stamp, and the largest step back.
        assert repairs.reordered == len(late["rows"])
        assert repairs.max_step_back == pytest.approx(max(late["step_back_s"]), abs=1e-6)
        assert repairs.duplicates == repairs.averaged == 0
        assert rec.repairs.tip_pose == rec.repairs.ft_wrench == pushjax.StreamRepairs()
        # Every row kept, in the file's order but for the sort by stamp.
        data = json.loads(path.read_text())
        for key, rows in zip(pushjax.MITPUSH_KEYS, (rec.tip, rec.wrench, rec.object_pose)):
            raw = np.array(data[key])
            np.testing.assert_array_equal(rows, raw[np.argsort(raw[:, 0], kind="stable")])
            assert np.all(np.diff(rows[:, 0]) > 0)
        (line,) = rec.repairs.describe()
        assert line.startswith(f"object_pose: {len(late['rows'])} rows out of order by up to ")
        # The strict reading refuses the same file at its first late row.
        first = late["rows"][0]
        assert f"object_pose: time goes backwards or repeats: row {first} " in _error(
            path, repair=False
        )


# --- Disorder built here ----------------------------------------------------------------


def test_a_late_stamp_is_put_in_order_and_counted(tmp_path):
    pose = _rows()
    pose[[10, 25], 0] -= np.array([2.5, 4.5]) * H  # 1.5 and 3.5 periods before the row above
    rec = pushjax.read_mitpush(_write(tmp_path, pose=pose))
    assert rec.repairs.object_pose == (2, pytest.approx(3.5 * H, abs=STAMP), 0, 0)
    np.testing.assert_array_equal(rec.object_pose, pose[np.argsort(pose[:, 0], kind="stable")])
    (line,) = rec.repairs.describe()
    assert line == "object_pose: 2 rows out of order by up to 14 ms put in order"


def test_a_gross_step_back_is_refused_naming_the_row(tmp_path):
    pose = _rows()
    pose[30, 0] = pose[29, 0] - 9 * H  # beyond MAX_STEP_BACK_PERIODS (8)
    text = _error(_write(tmp_path, pose=pose))
    assert "object_pose: row 30 has t = " in text and "in row 29" in text
    assert "36 ms (9 sample periods)" in text


def test_more_than_a_tenth_out_of_order_is_refused(tmp_path):
    wrench = _rows(60)
    for i in range(5, 60, 8):  # 7 of 60 rows, one period early: more than 10 %
        wrench[[i - 1, i]] = wrench[[i, i - 1]]
    text = _error(_write(tmp_path, wrench=wrench))
    assert "ft_wrench: 7 of 60 rows are out of order" in text
    assert "row 5 has t = " in text
    # One fewer is within the limit (6 of 60 = 10 %).
    wrench[[52, 53]] = wrench[[53, 52]]
    assert pushjax.read_mitpush(_write(tmp_path, wrench=wrench)).repairs.ft_wrench.reordered == 6


def test_exact_duplicates_are_merged_and_counted(tmp_path):
    tip = _rows()
    tip = np.insert(tip, [6, 20, 20], tip[[5, 19, 15]], axis=0)  # two repeats, one late
    rec = pushjax.read_mitpush(_write(tmp_path, tip=tip))
    np.testing.assert_array_equal(rec.tip, _rows())
    assert rec.repairs.tip_pose == (1, pytest.approx(4 * H, abs=STAMP), 3, 0)
    assert rec.repairs.describe() == (
        "tip_pose: 1 row out of order by up to 16 ms put in order; 3 duplicates merged",
    )


def test_one_stamp_with_other_values_is_averaged_yaw_on_the_circle(tmp_path):
    pose, wrench = _rows(yaw=math.pi - 0.01), _rows(yaw=3.0)
    other = [pose[12, 0], 0.5, 0.0, -math.pi + 0.03]  # the yaw 0.04 rad on, across ±π
    pose = np.insert(pose, 20, other, axis=0)
    wrench = np.insert(wrench, 20, [wrench[12, 0], 0.5, 0.0, -3.0], axis=0)
    rec = pushjax.read_mitpush(_write(tmp_path, wrench=wrench, pose=pose))
    assert rec.repairs.object_pose == (1, pytest.approx(7 * H, abs=STAMP), 0, 1)
    assert rec.object_pose.shape == (40, 4)
    np.testing.assert_allclose(rec.object_pose[12, 1:3], [(0.412 + 0.5) / 2, (-0.076 + 0.0) / 2])
    assert rec.object_pose[12, 3] == pytest.approx(-math.pi + 0.01)  # the mean on the circle
    assert rec.object_pose[12, 0] == _rows()[12, 0]
    assert rec.wrench[12, 3] == 0.0  # a moment: the plain mean of 3 and -3
    others = np.delete(np.arange(40), 12)
    np.testing.assert_array_equal(rec.object_pose[others], _rows(yaw=math.pi - 0.01)[others])


def test_repairs_leave_too_few_rows(tmp_path):
    tip = np.repeat(_rows(15), 2, axis=0)  # 30 rows, 15 distinct
    assert "tip_pose: only 15 rows with distinct time stamps" in _error(_write(tmp_path, tip=tip))


def test_duplicate_keys_are_refused_naming_the_key(tmp_path):
    path = _write(tmp_path)
    text = path.read_text()
    path.write_text(text[:-1] + ', "ft_wrench": ' + json.dumps(_rows().tolist()) + "}")
    assert "duplicate key 'ft_wrench'" in _error(path)
    # Inside a row: its object is refused (not a number), duplicate keys or not.
    path.write_text(text.replace("[[", '[[{"t": 1, "t": 2}, ', 1))
    assert "duplicate key 't'" in _error(path)


def test_check_mitpush_repairs_and_its_strict_mode():
    tip = _rows()
    tip[[7, 8]] = tip[[8, 7]]
    rec = pushjax.check_mitpush(tip, _rows(), _rows())
    assert rec.repairs.tip_pose.reordered == 1
    np.testing.assert_array_equal(rec.tip, _rows())
    with pytest.raises(pushjax.RecordingError, match="tip_pose: time goes backwards or repeats"):
        pushjax.check_mitpush(tip, _rows(), _rows(), repair=False)
    assert pushjax.MITPush(_rows(), _rows(), _rows()).repairs == pushjax.MITPushRepairs()


def test_write_keeps_the_order_it_is_given(tmp_path):
    pose = _rows()
    pose[[3, 4]] = pose[[4, 3]]
    path = tmp_path / "late.json"
    pushjax.write_mitpush(path, pushjax.MITPush(_rows(), _rows(), pose))
    assert json.loads(path.read_text())["object_pose"] == pose.tolist()
    back = pushjax.read_mitpush(path)
    assert back.repairs.object_pose.reordered == 1
    # In order, a file reads and writes back byte for byte.
    again = tmp_path / "again.json"
    pushjax.write_mitpush(again, back)
    pushjax.write_mitpush(tmp_path / "third.json", pushjax.read_mitpush(again))
    assert (tmp_path / "third.json").read_bytes() == again.read_bytes()


# --- The streaming reader against json.loads ---------------------------------------------


def _reference(path) -> str | list:
    """What the reader must give, from `json.loads`: the three arrays, or the error of
    invalid JSON with json's line and column."""
    try:
        data = json.loads(Path(path).read_text())
    except json.JSONDecodeError as e:
        return f"not valid JSON: {e.msg} at line {e.lineno}, column {e.colno}"
    return [np.array(data[k], dtype=float) for k in pushjax.MITPUSH_KEYS]


def _spaced(tmp_path) -> Path:
    """A valid file with every kind of JSON whitespace, exponents, integers and -0."""
    tip = _rows().tolist()
    tip[0] = [int(T0), 4e-1, -0.0, 5]
    body = ",\n\t".join(
        f'"{k}" :\r\n [' + " ,".join(json.dumps(r).replace(", ", " ,\t") for r in rows) + "\n]"
        for k, rows in zip(pushjax.MITPUSH_KEYS, (tip, _rows().tolist(), _rows().tolist()))
    )
    path = tmp_path / "spaced.json"
    path.write_text("  {\n" + body.replace("0.4", "4.0E-1") + "} \n")
    return path


#: Broken texts: each is a valid file with one change.
BROKEN = {
    "cut short": lambda s: s[: len(s) // 2],
    "cut inside a number": lambda s: s[: s.index("1476700000.02") + 7],
    "missing comma": lambda s: s.replace("], [", "] [", 30),
    "trailing comma": lambda s: s.replace("]]", "],]", 1),
    "bad token": lambda s: s.replace("0.5", "0.5.1", 1),
    "extra data": lambda s: s + " {}",
    "no colon": lambda s: s.replace('"ft_wrench":', '"ft_wrench"', 1),
    "open key": lambda s: s.replace('"ft_wrench"', '"ft_wrench', 1),
    "bare key": lambda s: s.replace('"ft_wrench"', "ft_wrench", 1),
    "empty": lambda s: "",
}


@pytest.mark.parametrize("chunk", [7, 100, 1 << 20])
def test_streaming_reader_gives_what_json_gives(tmp_path, monkeypatch, chunk):
    monkeypatch.setattr(_mitpush, "READ_CHUNK", chunk)
    for path in (_spaced(tmp_path), _write(tmp_path)):
        rec = pushjax.read_mitpush(path)
        for rows, expected in zip((rec.tip, rec.wrench, rec.object_pose), _reference(path)):
            np.testing.assert_array_equal(rows, expected)
    valid = _write(tmp_path).read_text()
    for case, change in BROKEN.items():
        path = tmp_path / "broken.json"
        path.write_text(change(valid))
        expected = _reference(path)
        assert isinstance(expected, str), case
        assert expected in _error(path), case


def test_streaming_reader_holds_less_than_the_text(tmp_path, monkeypatch):
    """20000 rows a stream: the arrays are 1.9 MB, the text 4.7 MB, which `json.loads`
    holds whole, with its lists of floats three times as large (18.9 MB at its peak,
    measured). Read 64 KB at a time, the reader holds the arrays, one stream's parts
    while they are joined, and a chunk's strings: 2.6 MB, below the size of the text."""
    monkeypatch.setattr(_mitpush, "READ_CHUNK", 1 << 16)
    n = 20_000
    rows = _rows(n)
    rows[:, 1:] += np.random.default_rng(0).normal(size=(n, 3))  # 17 digits each
    path = tmp_path / "long.json"
    pushjax.write_mitpush(path, pushjax.MITPush(rows, rows, rows))
    size = path.stat().st_size
    tracemalloc.start()
    try:
        rec = pushjax.read_mitpush(path)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    np.testing.assert_array_equal(rec.wrench, rows)
    assert peak < 0.8 * size, (peak, size)


# --- pushjax estimate: outputs, repairs and status lines --------------------------------

SCENARIO = """\
[object]
vertices = [[-4.5, -4.5], [4.5, -4.5], [4.5, 4.5], [-4.5, 4.5]]
contact_edge = 0
[finger]
radius = 0.475
[friction]
support = 0.3
contact = 0.15
"""


class _Estimate:
    """What the command reads of a `PushEstimate`, for a stubbed fit."""

    def __init__(self, status, messages):
        k = 5
        self.edge, self.edge_probabilities = 0, None
        self.params = {"u0": (0.5, 0.1), "s0": (1.0, 0.01), "bias_x": (3.0, 1.0)}
        self.t = np.linspace(0.0, 0.1, k)
        self.pose = np.zeros((k, 3))
        self.pose_std = np.ones((k, 3))
        self.states = np.zeros((k, 4))
        self.u_std = np.ones(k)
        self.velocity = np.zeros((k, 2))
        self.final_pose = self.pose[-1]
        self.loss, self.samples_used, self.force_noise = 1.0, k, 5000.0
        self.force_vibration = 0.2
        self.status = status
        self.status_messages = () if messages is None else messages
        self.stderr_inflation, self.residual_tau, self.alternatives = 1.0, 0.5, ()
        self.pressure_shift = None


@pytest.fixture
def stubbed(tmp_path, monkeypatch):
    """The command with the fit replaced: `prepare_recording` gives a 60-sample window,
    `fit_recording` an `_Estimate` (status by file name), `score_estimate` None."""
    import matplotlib.pyplot as plt

    calls = []

    class Problem:
        window = (10, 69)

        def __init__(self, name, num_samples):
            # Pytrees like the fit's: the flagged files' fit differs in its structure.
            self.estimator = {"flagged" if name.startswith("flagged") else "plain": 0.0}
            self.data = np.zeros(num_samples or 1)

    def prepare(system, rec, num_samples=None, **options):
        calls.append(("prepare", Path(rec.source).name, num_samples))
        return Problem(calls[-1][1], num_samples)

    def fit(problem):
        name = calls[-1][1]
        if name.startswith("flagged"):
            return _Estimate(("not_identified", "short_window"), ("u0 unknown", "few samples"))
        return _Estimate(("ok",), None)

    monkeypatch.setattr(recorded_push, "prepare_recording", prepare)
    monkeypatch.setattr(recorded_push, "fit_recording", fit)
    monkeypatch.setattr(recorded_push, "score_estimate", lambda *a: None)
    monkeypatch.setattr(pushjax._plotting, "plot_estimate", lambda *a: plt.figure())
    scenario = tmp_path / "square.toml"
    scenario.write_text(SCENARIO)
    late = _rows()
    late[[8, 9]] = late[[9, 8]]
    files = [
        _write(tmp_path, pose=late, name="late.json"),
        _write(tmp_path, name="flagged.json"),
    ]
    cleared = []
    monkeypatch.setattr("jax.clear_caches", lambda: cleared.append(len(calls)))
    return scenario, files, calls, cleared


def test_estimate_writes_then_prints_and_reports_repairs_and_status(stubbed, tmp_path, capsys):
    scenario, files, calls, cleared = stubbed
    out = tmp_path / "out"
    files.insert(1, files[0])  # the same program twice in a row, then another
    assert main(["estimate", str(scenario), *map(str, files), "--out", str(out)]) == 0
    captured = capsys.readouterr()
    # Each recording's window, then its fit padded to a multiple of PAD (60 -> 100).
    assert [c[2] for c in calls] == [None, 100] * 3
    # JAX's compiled programs are dropped once: before the fit that differs.
    assert cleared == [6]
    late = json.loads((out / "late" / "estimate.json").read_text())
    assert late["repairs"]["object_pose"] == {
        "rows_out_of_order": 1,
        "largest_step_back_s": pytest.approx(H, abs=STAMP),
        "duplicate_rows_merged": 0,
        "repeated_stamps_averaged": 0,
    }
    assert late["repairs"]["tip_pose"]["rows_out_of_order"] == 0
    assert late["status"] == ["ok"] and late["status_messages"] == []
    assert late["stderr_inflation"] == 1.0 and late["alternatives"] == []
    flagged = json.loads((out / "flagged" / "estimate.json").read_text())
    assert flagged["status_messages"] == ["u0 unknown", "few samples"]
    for name in ("late", "flagged"):
        assert {p.name for p in (out / name).iterdir()} == {
            "estimate.json",
            "trajectory.csv",
            "estimate.png",
        }
    err = captured.err.splitlines()
    assert "[estimate] late.json: object_pose: 1 row out of order by up to 4 ms put in order" in err
    assert (
        "[estimate] warning: flagged.json: not_identified, short_window: u0 unknown; few samples"
        in err
    )
    assert not any("warning: late.json" in line for line in err)
    printed = captured.out.splitlines()
    assert [line.split(":")[0] for line in printed] == ["late.json", "late.json", "flagged.json"]


class _ClosedStdout:
    """A stdout whose reader has gone (`| head -1` after its line, or `| true`)."""

    def write(self, text):
        raise BrokenPipeError(32, "Broken pipe")

    def flush(self):
        raise BrokenPipeError(32, "Broken pipe")

    def fileno(self):
        raise OSError("no descriptor")


@pytest.mark.parametrize("json_flag", [[], ["--json"]])
def test_a_closed_stdout_ends_quietly_after_the_files(
    stubbed, tmp_path, monkeypatch, capsys, json_flag
):
    scenario, files, _, _ = stubbed
    out = tmp_path / "out"
    monkeypatch.setattr("sys.stdout", _ClosedStdout())
    argv = ["estimate", str(scenario), *map(str, files), "--out", str(out), *json_flag]
    assert main(argv) == 141
    assert "error" not in capsys.readouterr().err
    # Text: the first line fails, after the first recording's files; --json prints
    # once, after all of them.
    written = sorted(p.name for p in out.iterdir())
    assert written == (["flagged", "late"] if json_flag else ["late"])
    assert (out / "late" / "estimate.png").stat().st_size > 0


# --- Cropping to the push ----------------------------------------------------------------


def test_motion_span_finds_the_push_under_jitter():
    """A path at rest for 2 s, a 0.5 s push at 10 cm/s (a 0.05 s ramp), rest for 3 s,
    with 0.02 cm of jitter: the first window (0.1 s) whose displacement crosses a
    quarter of the cruise's 1 cm ends when the finger has moved 0.25 cm, 0.05 s after
    the start, so its centre is at the start to ±0.05 s; likewise at the end."""
    h = 0.004
    t = h * np.arange(int(5.5 / h))
    speed = np.clip((t - 2.0) / 0.05, 0, 1) * (t < 2.5) * 10.0
    x = np.cumsum(speed) * h
    rng = np.random.default_rng(0)
    path = np.stack([x, np.zeros_like(x)], 1) + 0.02 * rng.standard_normal((t.size, 2))
    first, last = recorded_push.motion_span(t, path)
    assert abs(first - 2.0) <= 0.05, first
    assert abs(last - 2.5) <= 0.05, last
    assert recorded_push.motion_span(t, np.zeros((t.size, 2))) is None


def _rested(push, seconds):
    """`push` with `seconds` more rest at both ends: each stream's first and last rows
    repeated at its median period."""
    streams = []
    for rows in (push.tip, push.wrench, push.object_pose):
        h = float(np.median(np.diff(rows[:, 0])))
        n = int(seconds / h)
        head = np.column_stack([rows[0, 0] - h * np.arange(n, 0, -1), np.repeat(rows[:1, 1:], n, 0)])
        tail = np.column_stack([rows[-1, 0] + h * np.arange(1, n + 1), np.repeat(rows[-1:, 1:], n, 0)])
        streams.append(np.concatenate([head, rows, tail]))
    return pushjax.check_mitpush(*streams)


def test_a_long_rest_is_cropped_to_the_same_rows():
    """The crop keeps `CROP_MARGIN` (0.25 s) of rest beyond the span of `motion_span`,
    which is the motion's to ±0.05 s: a file resting longer than 0.3 s at both ends is
    cropped to the same rows as the same file with
    60 s and 120 s more rest; one resting less keeps what it has, and its 60 s and
    120 s versions still agree with each other. The resampling rate is 240 Hz for
    files whose tip streams run at 237–243 Hz (one compiled fit for all)."""
    if not (SHARED / "truth.json").is_file():
        pytest.skip(f"no shared data at {SHARED}")
    truth = json.loads((SHARED / "truth.json").read_text())["files"]
    rates, compared = set(), 0
    for entry in truth[:6]:
        push = pushjax.read_mitpush(SHARED / entry["file"])
        cropped = pushjax.crop_mitpush(push)
        assert cropped.tip.shape[0] < push.tip.shape[0]
        a, b = (pushjax.crop_mitpush(_rested(push, s)) for s in (60.0, 120.0))
        rests = min(entry["push"]["rest_before_s"], entry["push"]["rest_after_s"])
        for key in ("tip", "wrench", "object_pose"):
            assert np.array_equal(getattr(a, key), getattr(b, key)), (entry["file"], key)
            if rests > 0.3:
                assert np.array_equal(getattr(a, key), getattr(cropped, key)), entry["file"]
        compared += rests > 0.3
        rates.add(recorded_push.grid_rate(cropped.tip[:, 0]))
    assert compared >= 1  # the case that matters is checked on at least one file
    assert rates == {240.0}


def test_the_window_covers_the_push_of_a_shared_file():
    """On a shared file (not pushjax's model), the samples counted as the push's are
    those of the probe's motion in truth.json (start to end, at the 240 Hz grid) to
    within 0.1 s (two `motion_span` tolerances), and the fit's window covers more than
    `SHORT_FRACTION` of them: a clean recording is not a `short_window`."""
    if not (SHARED / "truth.json").is_file():
        pytest.skip(f"no shared data at {SHARED}")
    from pushjax._experiments._recording_checks import SHORT_FRACTION

    entry = json.loads((SHARED / "truth.json").read_text())["files"][0]
    system = pushjax.PushSystem(
        pushjax.Polygon([[4.5, 4.5], [-4.5, 4.5], [-4.5, -4.5], [4.5, -4.5]]), edge=0,
        finger_radius=0.475, support_mu=0.3, contact_mu=0.15, mass=837.4,
    )  # fmt: skip
    rec = pushjax.mitpush_recording(pushjax.read_mitpush(SHARED / entry["file"]), system)
    problem = pushjax.prepare_recording(system, rec, edge=int(entry["side"]))
    duration = entry["push"]["end_unix"] - entry["push"]["start_unix"]
    rate = 1.0 / float(rec.t[1] - rec.t[0])
    assert abs(problem.moving_samples - duration * rate) <= 0.1 * rate, problem.moving_samples
    used = int(np.sum(np.asarray(problem.data.raw_valid)))
    assert used > SHORT_FRACTION * problem.moving_samples
