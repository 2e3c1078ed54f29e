"""The MIT Push dataset's format, its clock alignment, the smoothing fit of a push, and
the synthetic MIT-format generator."""

import functools
import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import polygon_reference

import pushjax

HEPTAGON = [[0.0, 0.0], [6.0, 0.0], [7.0, 2.5], [5.5, 5.0], [2.5, 5.5], [-0.5, 4.0], [-1.0, 1.5]]
RADIUS = 0.475
U0 = 0.8
RATE = 250.0
H = 1.0 / RATE
FRAME = (40.0, 10.0, 0.3)
OFFSETS = (0.003, -0.002)
DROPOUT = (0.098, 0.1)  # leaves out the samples at 0.100 .. 0.196 s
BIAS = np.array([1.0e5, -5.0e4])  # dyn: 1 N and -0.5 N
NAME = "motion_surface=plywood_shape=rect1_a=0_v=100_i=1.000_s=0.500_t=0.000.json"

_motion = jax.jit(jax.vmap(pushjax.finger_motion, in_axes=(None, 0)))


def _system():
    return pushjax.PushSystem(
        HEPTAGON, edge=0, finger_radius=RADIUS, support_mu=0.3, contact_mu=0.2, mass=100.0
    )


def _push():
    # From a small speed (simulate cannot start at rest): ramp up, cruise, ramp down.
    return pushjax.Push(
        [0.0, 0.5], [[0.05, 0.0, 190.0], [0.2, 0.0, 0.0], [0.05, 0.0, -190.0]], [2.0, -RADIUS]
    )


@functools.cache
def _synthetic(noisy: bool):
    """One compiled simulation serves both (same shapes)."""
    system, push = _system(), _push()
    state0 = pushjax.initial_state(system, push, U0, math.pi / 2)
    noise = dict(
        force_noise=500.0,
        oscillation=(0.05, 14.0),
        jitter=1e-4,
        pose_noise=(0.01, 0.001),
        tip_noise=0.005,
    )
    return pushjax.synthetic_mitpush(
        system,
        push,
        state0,
        0.3,
        key=jax.random.key(3),
        rate=RATE,
        force_bias=BIAS,
        clock_offsets=OFFSETS,
        dropouts=[DROPOUT],
        frame=FRAME,
        **(noise if noisy else {}),
    )


# --- Reading and writing ------------------------------------------------------------


def test_synthetic_write_read_write_is_identical(tmp_path):
    rec, _ = _synthetic(True)
    first, second = tmp_path / NAME, tmp_path / "again.json"
    pushjax.write_mitpush(first, rec)
    back = pushjax.read_mitpush(first)
    for a, b in (
        (back.tip, rec.tip),
        (back.wrench, rec.wrench),
        (back.object_pose, rec.object_pose),
    ):
        np.testing.assert_array_equal(a, b)
    pushjax.write_mitpush(second, back)
    assert second.read_bytes() == first.read_bytes()
    assert back.name_fields["surface"] == "plywood" and back.name_fields["v"] == 100.0
    assert pushjax.read_mitpush(second).name_fields == {}


def _rows(n=25, t0=1.47e9, values=(0.5, -0.25, 0.1)):
    return [[t0 + 0.004 * i, *values] for i in range(n)]


def _file(tmp_path, data, name="push.json"):
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    return path


def _good():
    return {
        "tip_pose": _rows(),
        "ft_wrench": _rows(values=(1.5, -2.0, 0.01)),
        "object_pose": _rows(),
    }


def test_units_and_values_as_in_the_file(tmp_path):
    data = _good()
    data["tip_pose"][3] = [1.47e9 + 0.012, 0.5, 0, 1]  # integers read as floats
    text = json.dumps(data).replace("0.5,", "5e-1,", 1)
    path = _file(tmp_path, text)
    rec = pushjax.read_mitpush(path)
    np.testing.assert_allclose(rec.tip_position[0], [50.0, -25.0], rtol=1e-15)
    np.testing.assert_allclose(rec.force[0], [1.5e5, -2.0e5], rtol=1e-15)
    np.testing.assert_allclose(rec.moment[0], 1.0e5, rtol=1e-15)  # 0.01 N m = 1e5 dyn cm
    np.testing.assert_allclose(rec.object_position[0], [50.0, -25.0], rtol=1e-15)
    # Writing what was read reproduces the file's values and times.
    out = tmp_path / "out.json"
    pushjax.write_mitpush(out, rec)
    again = json.loads(out.read_text())
    for key in pushjax.MITPUSH_KEYS:
        assert again[key] == [[float(x) for x in row] for row in data[key]]


def _with(key, change):
    data = _good()
    change(data[key])
    return data


def _backwards(rows):
    rows[7][0] = rows[6][0] - 1e-3


def _repeat(rows):
    rows[9][0] = rows[8][0]


BAD = {
    "missing key": (
        {k: v for k, v in _good().items() if k != "ft_wrench"},
        "missing key(s) ft_wrench",
    ),
    "extra key": ({**_good(), "camera": []}, "unexpected key(s) camera"),
    "row of width 3": (
        _with("tip_pose", lambda r: r[4].pop()),
        "tip_pose: row 4 must be [t, a, b, c] (4 numbers), got 3",
    ),
    "NaN": (
        json.dumps(_good()).replace("-0.25", "NaN", 1),
        "tip_pose: row 0 is [1470000000.0, 0.5, nan, 0.1]",
    ),
    "not a number": (
        _with("object_pose", lambda r: r[2].__setitem__(1, "x")),
        "object_pose: row 2: 'x' is not a number",
    ),
    "null": (
        _with("ft_wrench", lambda r: r[0].__setitem__(3, None)),
        "ft_wrench: row 0: None is not a number",
    ),
    "duplicate key": (
        json.dumps(_good())[:-1] + ', "tip_pose": ' + json.dumps(_rows()) + "}",
        "duplicate key 'tip_pose'",
    ),
    "not a list": (
        {**_good(), "tip_pose": {"t": 1}},
        "tip_pose: must be a list of [t, a, b, c] rows, got dict",
    ),
    "empty stream": ({**_good(), "object_pose": []}, "object_pose: empty"),
    "too few rows": (
        {**_good(), "ft_wrench": _rows(5)},
        "ft_wrench: only 5 rows; each stream needs >= 20",
    ),
    "not JSON": ('{"tip_pose": [[1, 2, 3, 4],', "not valid JSON"),
    "not an object": ("[1, 2]", "must be a JSON object with keys tip_pose"),
}


@pytest.mark.parametrize("case", BAD)
def test_bad_file_is_one_line_naming_file_and_key(tmp_path, case):
    data, message = BAD[case]
    path = _file(tmp_path, data)
    with pytest.raises(pushjax.RecordingError) as info:
        pushjax.read_mitpush(path)
    text = str(info.value)
    assert "\n" not in text
    assert text.startswith(str(path) + ": ")
    assert message in text


STRICT = {
    "time backwards": (
        _with("ft_wrench", _backwards),
        "ft_wrench: time goes backwards or repeats: row 7 has t = 1470000000.023 s after "
        "t = 1470000000.024 s in row 6",
    ),
    "repeated time": (
        _with("object_pose", _repeat),
        "object_pose: time goes backwards or repeats: row 9",
    ),
}


@pytest.mark.parametrize("case", STRICT)
def test_strict_reading_refuses_any_disorder_naming_both_times(tmp_path, case):
    data, message = STRICT[case]
    path = _file(tmp_path, data)
    with pytest.raises(pushjax.RecordingError, match=message) as info:
        pushjax.read_mitpush(path, repair=False)
    assert "\n" not in str(info.value)
    # By default the same files are repaired: a row 1 ms early, an exact duplicate.
    rec = pushjax.read_mitpush(path)
    key = message.split(":")[0]
    repairs = rec.repairs._asdict()[key]
    expected = (1, 0) if case == "time backwards" else (0, 1)
    assert (repairs.reordered, repairs.duplicates) == expected


def test_missing_file(tmp_path):
    with pytest.raises(pushjax.RecordingError, match="cannot read MIT push file"):
        pushjax.read_mitpush(tmp_path / "nope.json")


def test_name_parsing():
    assert pushjax.parse_mitpush_name("/data/abs/" + NAME) == {
        "surface": "plywood",
        "shape": "rect1",
        "a": 0.0,
        "v": 100.0,
        "i": 1.0,
        "s": 0.5,
        "t": 0.0,
    }
    assert pushjax.parse_mitpush_name("motion_surface=abs_shape=tri1_a=-1e3_v=20_i=2_s=.7_t=-0.5")[
        "a"
    ] == pytest.approx(-1000.0)
    for other in (
        "push.json",
        "motion_surface=abs_shape=rect1_a=0_v=fast_i=1_s=0_t=0.json",
        None,
        3,
    ):
        assert pushjax.parse_mitpush_name(other) == {}


# --- Alignment ------------------------------------------------------------------------

T0 = 1.47e9 + 0.123


def _tip(tau):
    return np.stack([0.02 + 0.1 * tau, 0.3 - 0.05 * tau], axis=1)  # m


def _force(tau):
    return np.stack([2.0 + 3.0 * tau - 4.0 * tau**2, -1.0 + 0.5 * tau], axis=1)  # N


def _pose(tau):
    return np.stack([0.1 + 0.08 * tau, 0.2 + 0.01 * tau, math.pi - 0.2 + 1.5 * tau], axis=1)


def _analytic_push():
    """Three streams of known functions of the tip clock's time, with clock offsets."""
    tau = np.arange(126) * H  # 0.5 s on the tip clock
    force_tau = np.arange(-3, 130) * H + 0.0013  # the wrench stream samples other instants
    pose_tau = np.arange(5, 125) * H + 0.0007
    # Dropouts: one sample (a gap of 2 periods, bridged) and a long one (0.2 .. 0.3 s).
    pose_tau = pose_tau[(np.abs(pose_tau - 0.1007) > 1e-9) & ~((pose_tau > 0.2) & (pose_tau < 0.3))]
    df, dp = 0.0042, -0.0031
    yaw = _pose(pose_tau)[:, 2]
    tip = np.column_stack([T0 + tau, _tip(tau), np.zeros_like(tau)])
    wrench = np.column_stack([T0 + force_tau + df, _force(force_tau), np.zeros_like(force_tau)])
    pose = np.column_stack(
        [T0 + pose_tau + dp, _pose(pose_tau)[:, :2], np.arctan2(np.sin(yaw), np.cos(yaw))]
    )
    return pushjax.check_mitpush(tip, wrench, pose, "analytic.json"), pose_tau, df, dp


def test_alignment_against_analytic_streams():
    push, pose_tau, df, dp = _analytic_push()
    a = pushjax.align_mitpush(push, force_clock_offset=df, pose_clock_offset=dp)
    assert a.t0 == T0 and a.rate == pytest.approx(RATE, rel=1e-6)
    np.testing.assert_allclose(a.t, np.arange(126) * H, atol=1e-6)  # Unix-time rounding
    # Stamps near 1.47e9 s are rounded to 2.4e-7 s; linear interpolation of a function
    # with second derivative f'' is off by at most h^2 |f''| / 8.
    stamp = 2.4e-7
    np.testing.assert_allclose(a.tip, 100 * _tip(a.t), atol=100 * 0.1 * stamp + 1e-12)
    force_bound = 1e5 * (H**2 * 8.0 / 8 + 3.0 * 2 * stamp)
    assert a.force_valid.all()
    np.testing.assert_allclose(a.force, 1e5 * _force(a.t), atol=force_bound)
    expected_pose = _pose(a.t)
    expected_pose[:, :2] *= 100
    v = a.object_valid
    np.testing.assert_allclose(
        a.object_pose[v, :2], expected_pose[v, :2], atol=100 * 0.08 * 2 * stamp
    )
    np.testing.assert_allclose(a.object_pose[v, 2], expected_pose[v, 2], atol=1.5 * 2 * stamp)
    # Invalid: before the pose stream starts and strictly inside the long dropout.
    before, after = pose_tau[pose_tau < 0.2].max(), pose_tau[pose_tau > 0.3].min()
    expected_valid = (a.t >= pose_tau[0] - 1e-9) & ~((a.t > before) & (a.t < after))
    expected_valid &= a.t <= pose_tau[-1]
    np.testing.assert_array_equal(v, expected_valid)
    assert v[np.argmin(np.abs(a.t - 0.1))]  # the one-sample gap is bridged
    # Ignoring the wrench clock's offset is visibly wrong (3 N/s times 4.2 ms).
    wrong = pushjax.align_mitpush(push, pose_clock_offset=dp)
    assert np.abs(wrong.force - 1e5 * _force(a.t))[:, 0].max() > 100 * force_bound


def test_alignment_bad_arguments():
    push, *_ = _analytic_push()
    for kw, message in (
        (dict(rate=0.0), "rate: must be a finite number > 0"),
        (dict(force_clock_offset=math.nan), "force_clock_offset: must be a finite number"),
        (dict(max_gap=-1.0), "max_gap: must be a number > 0"),
    ):
        with pytest.raises(pushjax.RecordingError, match=message):
            pushjax.align_mitpush(push, **kw)


def test_alignment_of_a_synthetic_push_matches_its_truth():
    rec, truth = _synthetic(False)
    a = pushjax.align_mitpush(rec, force_clock_offset=OFFSETS[0], pose_clock_offset=OFFSETS[1])
    tau = a.t + (a.t0 - truth.t0_unix)  # push time of the grid
    c, s = math.cos(FRAME[2]), math.sin(FRAME[2])
    world_force = (a.force - BIAS) @ np.array([[c, -s], [s, c]])  # base -> world
    # Grid points on the force samples, up to the Unix stamps' rounding (< 1e-6 s): there
    # the interpolated force is the sample's, off by at most the change to a neighbour
    # times 1e-6 / h (the force jumps with the acceleration and at the push's ends).
    on = np.abs(tau[:, None] - truth.force_time[None, :]) < 1e-6
    i, j = np.nonzero(on)
    assert i.size > 0.9 * tau.size
    step = np.abs(np.diff(truth.force, axis=0))
    change = np.maximum(np.vstack([step, step[-1:]]), np.vstack([step[:1], step]))
    bound = change[j] * (1e-6 / H) + 1e-6
    assert (np.abs(world_force[i] - truth.force[j]) <= bound).all()
    # The pose dropout (samples 0.100 .. 0.196 s left out) is marked, nothing else.
    inside = (tau > DROPOUT[0]) & (tau < sum(DROPOUT))
    assert inside.sum() == 25
    np.testing.assert_array_equal(a.object_valid, ~inside)


# --- The smoothing fit ------------------------------------------------------------------

#: Rest, ramp up to 10 cm/s, cruise, ramp down, rest; jumps between samples.
FIT_SEGMENTS = [[0.1013, 0.0, 0.0], [0.0503, 159.0, 119.25], [0.3011, 0.0, 0.0],
                [0.0497, -160.9, -120.7], [0.2, 0.0, 0.0]]  # fmt: skip
FIT_RATE = 250.0


def _fit_samples(noise, seed=0):
    push = pushjax.Push([0.0, 0.0], FIT_SEGMENTS, position=[1.0, 2.0])
    t = np.arange(int(0.6 * FIT_RATE) + 1) / FIT_RATE
    p = np.asarray(_motion(push, jnp.asarray(t))[0])
    rng = np.random.default_rng(seed)
    return push, t, p, p + noise * rng.standard_normal(p.shape)


def _true_breakpoints():
    return np.cumsum([row[0] for row in FIT_SEGMENTS])[:-1]


def test_fit_of_exact_positions_is_exact():
    push, t, p, _ = _fit_samples(0.0)
    fit = pushjax.fit_push(t, p)
    assert fit.num_segments == 5 and fit.cruise == 2
    np.testing.assert_allclose(fit.breakpoints, _true_breakpoints(), atol=1e-9)
    np.testing.assert_allclose(fit.accelerations, np.array(FIT_SEGMENTS)[:, 1:], atol=1e-6)
    fitted = np.asarray(_motion(fit.push, jnp.asarray(t))[0])
    np.testing.assert_allclose(fitted, p, atol=1e-9)
    assert fit.rms < 1e-9
    v = np.hypot(159.0, 119.25) * 0.0503
    assert fit.cruise_speed == pytest.approx(v, rel=1e-9)
    # Half the cruise speed: half way up the ramp.
    assert fit.start_time(0.5) == pytest.approx(0.1013 + 0.0503 / 2, abs=1e-9)
    assert fit.deceleration_time == pytest.approx(0.1013 + 0.0503 + 0.3011, abs=1e-9)


def test_fit_of_noisy_positions_recovers_the_push():
    sigma = 0.01
    push, t, p, noisy = _fit_samples(sigma)
    fit = pushjax.fit_push(t, noisy, noise=sigma)
    assert fit.num_segments == 5 and fit.cruise == 2
    # A straight-line fit to n samples spread over D has a slope error of
    # sigma sqrt(12 / n) / D; the joint fit is at least as good. 6 standard errors.
    n_cruise, d_cruise = 0.3011 * FIT_RATE, 0.3011
    tolerance = 6 * sigma * math.sqrt(12 / n_cruise) / d_cruise
    true_speed = np.hypot(159.0, 119.25) * 0.0503
    assert abs(fit.cruise_speed - true_speed) < tolerance
    assert fit.cruise_speed_stderr < tolerance / 6 * 1.2
    np.testing.assert_allclose(fit.breakpoints, _true_breakpoints(), atol=3 / FIT_RATE)
    assert fit.start_time(0.5) == pytest.approx(0.1013 + 0.0503 / 2, abs=2 / FIT_RATE)
    assert fit.rms == pytest.approx(sigma, rel=0.15)
    # The fitted path is closer to the truth than the samples are.
    fitted = np.asarray(_motion(fit.push, jnp.asarray(t))[0])
    assert np.sqrt(np.mean((fitted - p) ** 2)) < 0.5 * sigma


def test_fit_picks_few_segments_for_a_constant_velocity():
    t = np.linspace(0.0, 0.2, 51)
    p = np.stack([3.0 + 5.0 * t, -1.0 + 0.0 * t], axis=1)
    fit = pushjax.fit_push(t, p)
    assert fit.num_segments == 1 and fit.cruise == 0
    assert fit.cruise_speed == pytest.approx(5.0, rel=1e-12)
    assert math.isnan(fit.deceleration_time) and fit.start_time() == 0.0


@pytest.mark.parametrize(
    "t, p, kw, message",
    [
        (np.arange(5.0), np.zeros((5, 2)), {}, "only 5 samples; the fit needs >= 8"),
        (np.arange(10.0), np.full((10, 2), np.nan), {}, "sample 0: positions is [nan, nan]"),
        (np.r_[0, 2, 1, 3:10.0], np.zeros((10, 2)), {}, "not strictly increasing: sample 2"),
        (np.arange(10.0), np.zeros((10, 3)), {}, "shapes (N,) and (N, 2)"),
        (np.arange(10.0), np.zeros((10, 2)), dict(noise=-1.0), "noise must be a finite number > 0"),
        (np.arange(10.0), np.zeros((10, 2)), dict(max_segments=0), "max_segments must be"),
    ],
)
def test_fit_bad_input(t, p, kw, message):
    with pytest.raises(pushjax.RecordingError) as info:
        pushjax.fit_push(t, p, source="rec.json", **kw)
    assert str(info.value).startswith("rec.json: fit_push: ") and message in str(info.value)


# --- The generator ----------------------------------------------------------------------


def _to_base(p):
    c, s = math.cos(FRAME[2]), math.sin(FRAME[2])
    return np.array(FRAME[:2]) + np.asarray(p) @ np.array([[c, s], [-s, c]])


def test_generator_pose_at_rest_is_the_pose_of_state0():
    rec, truth = _synthetic(False)
    push = _push()
    x, y, yaw = rec.object_pose[0, 1] * 100, rec.object_pose[0, 2] * 100, rec.object_pose[0, 3]
    # The contact point in the base frame, from the finger and s0 (normal angle pi/2).
    phi = truth.state0[0] / RADIUS
    assert phi == pytest.approx(math.pi / 2)
    contact = _to_base(
        np.asarray(push.position) + RADIUS * np.array([math.cos(phi), math.sin(phi)])
    )
    # Back in the polygon's own frame it lies on edge 0 (y = 0), |u0| from the
    # centroid's foot, and the edge's inner normal (0, 1) points along n.
    c, s = math.cos(yaw), math.sin(yaw)
    local = np.array([[c, s], [-s, c]]) @ (contact - [x, y])
    _, centroid, _ = polygon_reference(HEPTAGON)
    assert local[1] == pytest.approx(0.0, abs=1e-12)
    assert abs(local[0] - centroid[0]) == pytest.approx(U0, abs=1e-12)
    assert (yaw - FRAME[2] - (phi - math.pi / 2) + math.pi) % (2 * math.pi) == pytest.approx(
        math.pi
    )
    # Still until the push starts; the tip at the push's start.
    rest = truth.pose_time < 0
    np.testing.assert_array_equal(
        rec.object_pose[rest, 1:], rec.object_pose[:1, 1:].repeat(rest.sum(), 0)
    )
    still = rec.tip[truth.tip_time < 0, 1:3] * 100
    np.testing.assert_allclose(still, _to_base(push.position)[None].repeat(50, 0), atol=1e-12)


def test_generator_streams_clocks_bias_and_dropouts():
    rec, truth = _synthetic(False)
    h = truth.period
    assert h == pytest.approx(0.3 / round(0.3 * RATE))
    n_before, n_after = round(0.2 / h), math.floor((truth.end_time + 0.2) / h)
    assert truth.outcome == "completed" and truth.trajectory.num_switches > 0
    assert rec.tip.shape[0] == rec.wrench.shape[0] == n_before + n_after + 1
    np.testing.assert_allclose(np.diff(rec.tip[:, 0]), h, atol=1e-6)
    np.testing.assert_allclose(rec.wrench[:, 0] - rec.tip[:, 0], OFFSETS[0], atol=1e-6)
    assert rec.tip[n_before, 0] == pytest.approx(1.47e9 + 0.2, abs=1e-6)
    # The bias: the force when nothing touches (before the push).
    np.testing.assert_allclose(rec.wrench[:n_before, 1:3], BIAS[None].repeat(n_before, 0) / 1e5)
    # The force on the probe points from the contact to the probe centre (-n).
    force = rec.wrench[n_before : n_before + 70, 1:3] * 1e5 - BIAS
    n_base = np.array([-math.sin(FRAME[2]), math.cos(FRAME[2])])  # n = (0, 1) in the world
    assert (force @ n_base < 0).all()
    # Dropouts: the pose samples in [0.1, 0.2) s are gone, all others are there.
    pose_tau = rec.object_pose[:, 0] - truth.t0_unix - OFFSETS[1]
    assert not ((pose_tau >= DROPOUT[0] - 1e-6) & (pose_tau < sum(DROPOUT) - 1e-6)).any()
    assert rec.object_pose.shape[0] == rec.tip.shape[0] - round(DROPOUT[1] / h)
    gaps = np.diff(rec.object_pose[:, 0])
    assert np.sum(gaps > 1.5 * h) == 1 and gaps.max() == pytest.approx(DROPOUT[1] + h, abs=1e-6)


def test_generator_noise_is_as_asked():
    rec, truth = _synthetic(True)
    clean, _ = _synthetic(False)
    n_before = int(np.sum(truth.force_time < 0))
    noise = rec.wrench[:n_before, 1:3] * 1e5 - BIAS  # bias + noise before the push
    # Mean within 6 standard errors of zero, standard deviation within 6 of 500 dyn.
    assert np.abs(noise.mean(axis=0)).max() < 6 * 500 / math.sqrt(n_before)
    assert abs(noise.std() - 500) < 6 * 500 / math.sqrt(2 * 2 * n_before)
    jitter = rec.tip[:, 0] - clean.tip[:, 0]
    assert 0 < np.abs(jitter).max() <= 1e-4 + 1e-6
