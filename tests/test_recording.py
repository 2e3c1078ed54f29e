"""Recording CSV files and the push read off a finger path."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pushjax
from pushjax._sensing._finger_path import push_from_positions

_motion = jax.jit(jax.vmap(pushjax.finger_motion, in_axes=(None, 0)))


def _samples(push, duration, n):
    t = np.asarray(jnp.linspace(0.0, duration, n))
    p, _, a = _motion(push, jnp.asarray(t))
    return t, np.asarray(p), np.asarray(a)


def _recording(n=50):
    t = np.linspace(0.0, 0.49, n)
    finger = np.stack([0.1 * t, 5.0 * t + 2.0 * t**2], axis=1)
    raw = np.stack([100.0 + t, -2.5e4 + 10 * t], axis=1)
    return pushjax.check_recording(t, finger, raw, "rec.csv")


def test_write_then_read_is_exact(tmp_path):
    rec = _recording()
    path = tmp_path / "rec.csv"
    pushjax.write_recording(path, rec, comments=["truth: 1"])
    back = pushjax.read_recording(path)
    np.testing.assert_array_equal(back.t, rec.t)
    np.testing.assert_array_equal(back.finger, rec.finger)
    np.testing.assert_array_equal(back.raw, rec.raw)
    assert back.comments == ("truth: 1",)


def test_columns_in_any_order_extra_columns_ignored_and_time_shifted(tmp_path):
    path = tmp_path / "rec.csv"
    lines = ["raw_y,extra,t,raw_x,finger_y,finger_x"]
    for i in range(25):
        lines.append(f"{-2e4 + i},{i * 7},{3.0 + 0.01 * i},{50.0 + i},{0.05 * i},0.0")
    path.write_text("\n".join(lines) + "\n")
    rec = pushjax.read_recording(path)
    np.testing.assert_allclose(rec.t, 0.01 * np.arange(25), atol=1e-12)
    np.testing.assert_array_equal(rec.raw[:, 0], 50.0 + np.arange(25))
    np.testing.assert_array_equal(rec.finger[:, 1], 0.05 * np.arange(25))


def _csv(tmp_path, rows, header="t,finger_x,finger_y,raw_x,raw_y"):
    path = tmp_path / "bad.csv"
    path.write_text(header + "\n" + "\n".join(",".join(map(str, r)) for r in rows) + "\n")
    return path


def _good_rows(n=30):
    return [[0.01 * i, 0.0, 0.05 * i, 10.0, -2e4] for i in range(n)]


def _with(rows, i, j, value):
    rows = [list(r) for r in rows]
    rows[i][j] = value
    return rows


BAD = {
    "missing column": (dict(header="t,finger_x,finger_y,raw_x"), "missing column(s) raw_y"),
    "non-monotonic time": (dict(rows=_with(_good_rows(), 10, 0, 0.05)), "not strictly increasing"),
    "repeated time": (dict(rows=_with(_good_rows(), 10, 0, 0.09)), "not strictly increasing"),
    "NaN": (dict(rows=_with(_good_rows(), 7, 3, "nan")), "column raw_x: nan (recordings must"),
    "inf": (dict(rows=_with(_good_rows(), 7, 1, "inf")), "column finger_x: inf"),
    "too few samples": (dict(rows=_good_rows(5)), "only 5 samples; a recording needs >= 20"),
    "non-numeric": (dict(rows=_with(_good_rows(), 3, 4, "abc")), "'abc' is not a number"),
    "non-uniform": (dict(rows=_with(_good_rows(), 10, 0, 0.1003)), "not uniformly sampled"),
    "short row": (dict(rows=_good_rows()[:-1] + [[0.29, 0.0, 1.45]]), "has 3 fields"),
    "duplicate": (dict(header="t,t,finger_x,finger_y,raw_x,raw_y"), "duplicate column(s) t"),
}


@pytest.mark.parametrize("case", BAD)
def test_bad_recordings_raise_one_line(tmp_path, case):
    spec, message = BAD[case]
    kwargs = {"rows": _good_rows(), **spec}
    if "header" in spec and spec["header"].count(",") == 5:
        kwargs["rows"] = [[r[0], *r] for r in kwargs["rows"]]
    path = _csv(tmp_path, **kwargs)
    with pytest.raises(pushjax.RecordingError) as err:
        pushjax.read_recording(path)
    text = str(err.value)
    assert message in text and "\n" not in text and str(path) in text


def test_empty_and_missing_files(tmp_path):
    (tmp_path / "empty.csv").write_text("# only a comment\n")
    with pytest.raises(pushjax.RecordingError, match="empty recording"):
        pushjax.read_recording(tmp_path / "empty.csv")
    with pytest.raises(pushjax.RecordingError, match="cannot read recording"):
        pushjax.read_recording(tmp_path / "nope.csv")


PUSHES = [
    (pushjax.Push([0.0, 5.0], [[0.5, 0.0, 10.0]], position=[1.0, -2.0]), 1.5, 3001),
    (pushjax.Push([0.0, 5.0], [[0.5, 0.0, 10.0]]), 1.5, 3000),  # jump between samples
    (
        pushjax.Push([1.0, 5.0], [[0.2, 3, 10], [0.31234, -4, 0], [0.1, 0, 0], [0.4, 1, 1]]),
        1.2,
        481,
    ),
    (pushjax.Push([1.0, 5.0], [[2.0, 0.0, 0.0]]), 1.0, 201),
    (pushjax.Push([1.0, 5.0], [[0.5, 0.0, 0.0], [1.0, 0.0, 1e-3]]), 1.0, 401),  # tiny jump
]


@pytest.mark.parametrize("digits", [17, 12])
@pytest.mark.parametrize("case", range(len(PUSHES)))
def test_push_from_positions_recovers_the_push(case, digits):
    """The inferred push has the generating push's accelerations at every sample."""
    push, duration, n = PUSHES[case]
    t, p, a = _samples(push, duration, n)
    p = np.vectorize(lambda x: float(f"{x:.{digits}g}"))(p)  # as read back from a CSV
    fitted, error = push_from_positions(t, p)
    assert error < (1e-12 if digits == 17 else 1e-8)
    t_, p_fit, a_fit = _samples(fitted, duration, n)
    np.testing.assert_allclose(p_fit, p, atol=1e-8)
    h = duration / (n - 1)
    ends = np.cumsum(np.asarray(push.durations))
    # The last sample has the left limit (docs). With 12 digits a jump is located to
    # ~1e-3 steps, so a sample right on it may get either side.
    near = np.zeros(n, bool) if digits == 17 else (np.abs(t[:, None] - ends).min(1) <= h)
    near[-1] = True
    np.testing.assert_allclose(a_fit[~near], a[~near], atol=1e-6)
    np.testing.assert_allclose(np.asarray(fitted.velocity), np.asarray(push.velocity), atol=1e-6)
    # Jump times: each true jump (with a change of acceleration) has a fitted one close by.
    fitted_jumps = np.cumsum(np.asarray(fitted.durations))[:-1]
    accel = np.concatenate([np.asarray(push.accelerations), np.zeros((1, 2))])
    for tau, change in zip(ends, np.diff(accel, axis=0), strict=True):
        if tau < duration - h and np.abs(change).max() > 0:
            assert np.min(np.abs(fitted_jumps - tau)) < (1e-6 if digits == 17 else 1e-2) * h


def test_canonical_push_agrees_with_the_inferred_one_at_every_sample():
    for push, duration, n in PUSHES:
        t, p, _ = _samples(push, duration, n)
        fitted, _ = push_from_positions(t, p)
        canonical = pushjax.canonical_push(push, t)
        _, p_c, a_c = _samples(canonical, duration, n)
        _, p_f, a_f = _samples(fitted, duration, n)
        np.testing.assert_allclose(a_f, a_c, atol=1e-6)
        np.testing.assert_allclose(p_f, p_c, atol=1e-9)


def test_noisy_or_smooth_finger_paths_are_rejected():
    t = np.linspace(0.0, 1.0, 401)
    smooth = np.stack([np.sin(t), 5 * t], axis=1)  # acceleration varies continuously
    with pytest.raises(pushjax.RecordingError, match="finger path"):
        push_from_positions(t, smooth)
    _, p, _ = _samples(pushjax.Push([0.0, 5.0], [[0.5, 0.0, 10.0]]), 1.0, 401)
    noisy = p + 1e-5 * np.random.default_rng(0).standard_normal(p.shape)
    with pytest.raises(pushjax.RecordingError, match="finger path") as err:
        push_from_positions(t, noisy, source="rec.csv")
    assert "\n" not in str(err.value) and "rec.csv" in str(err.value)
