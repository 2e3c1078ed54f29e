r"""The MIT Push dataset's JSON format: read, write, and align its three clocks.

The MIT Push dataset (Yu, Bauza, Fazeli, Rodriguez, "More than a million ways to be
pushed", IROS 2016) stores one push per JSON file, an object with exactly three keys,
each a list of `[t, a, b, c]` rows:

| key           | `t`        | `a`, `b`         | `c`              |
|---------------|------------|------------------|------------------|
| `tip_pose`    | Unix s     | probe centre x, y, m | yaw, rad     |
| `ft_wrench`   | Unix s     | force Fx, Fy, N  | moment Mz, N·m   |
| `object_pose` | Unix s     | object frame x, y, m | yaw, rad     |

All in the robot's base frame. The force is the one the object exerts on the probe (it
points from the contact toward the probe centre) and carries a constant bias per file;
`object_pose` comes from motion capture and has dropouts. Each stream has its own
clock: the three agree to a few milliseconds but are not synchronised. File names like
`motion_surface=plywood_shape=rect1_a=0_v=100_i=1.000_s=0.500_t=0.000.json` carry the
experiment's settings (`parse_mitpush_name`); pushjax never needs them.

`MITPush` holds the rows exactly as in the file (SI units, Unix seconds) and converts
them to pushjax units (cm, dyn, dyn·cm; 1 N = 1e5 dyn, 1 N·m = 1e7 dyn·cm).
`align_mitpush` resamples the three streams onto one uniform grid on the tip clock.
"""

from __future__ import annotations

import json
import math
import numbers
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._recording import MIN_SAMPLES, RecordingError

__all__ = [
    "MITPUSH_KEYS",
    "MITPUSH_PROBE_RADIUS",
    "AlignedPush",
    "MITPush",
    "align_mitpush",
    "check_mitpush",
    "parse_mitpush_name",
    "read_mitpush",
    "write_mitpush",
]

#: The three keys of an MIT Push file, in the order pushjax writes them.
MITPUSH_KEYS = ("tip_pose", "ft_wrench", "object_pose")

#: Radius of the dataset's round probe, cm (4.75 mm).
MITPUSH_PROBE_RADIUS = 0.475

#: Centimetres per metre, dyn per newton, dyn·cm per newton-metre.
_CM, _DYN, _DYN_CM = 100.0, 1e5, 1e7

#: Default `max_gap` of `align_mitpush`, in tip sample periods.
MAX_GAP_PERIODS = 2.5

#: A grid point this close to a sample (s) counts as on it when `align_mitpush` marks
#: gaps: Unix stamps near 1.5e9 s are rounded to 0.24 µs.
STAMP_TOLERANCE = 1e-6


@dataclass(frozen=True, eq=False)
class MITPush:
    """One push of the MIT Push dataset, as in its file (NumPy float64, SI units).

    - `tip`: `(N, 4)` rows `[t, x, y, yaw]` of the probe centre (Unix s, m, m, rad).
    - `wrench`: `(M, 4)` rows `[t, Fx, Fy, Mz]`, the force and moment the object exerts
      on the probe (Unix s, N, N, N·m).
    - `object_pose`: `(K, 4)` rows `[t, x, y, yaw]` of the object's frame (Unix s, m,
      m, rad), with the motion-capture dropouts as gaps.
    - `source`: where it came from (a file name), for messages.
    - `name_fields`: the settings parsed from the file name (`parse_mitpush_name`),
      or empty.

    Build one with `check_mitpush` (or `read_mitpush`), which validates the arrays.
    The properties give the streams in pushjax units (cm, dyn, dyn·cm), on their own
    clocks.
    """

    tip: np.ndarray
    wrench: np.ndarray
    object_pose: np.ndarray
    source: str = "<mitpush>"
    name_fields: dict = field(default_factory=dict)

    @property
    def tip_position(self) -> np.ndarray:
        """`(N, 2)` probe-centre positions, cm."""
        return _CM * self.tip[:, 1:3]

    @property
    def force(self) -> np.ndarray:
        """`(M, 2)` force of the object on the probe, dyn."""
        return _DYN * self.wrench[:, 1:3]

    @property
    def moment(self) -> np.ndarray:
        """`(M,)` moment Mz, dyn·cm."""
        return _DYN_CM * self.wrench[:, 3]

    @property
    def object_position(self) -> np.ndarray:
        """`(K, 2)` positions of the object's frame origin, cm."""
        return _CM * self.object_pose[:, 1:3]

    @property
    def object_yaw(self) -> np.ndarray:
        """`(K,)` object yaw, rad, as in the file (not unwrapped)."""
        return self.object_pose[:, 3]


def check_mitpush(tip, wrench, object_pose, source: str = "<mitpush>", name_fields=None) -> MITPush:
    """Validate three streams as an `MITPush` (the rows as in the file, SI units).

    **Arguments**

    - `tip`, `wrench`, `object_pose`: `(N, 4)`, `(M, 4)`, `(K, 4)` rows `[t, a, b, c]`
      (see `MITPush`): finite numbers, `t` strictly increasing within each stream, at
      least `MIN_SAMPLES` (20) rows each.
    - `source`: the name used in error messages (a file name).
    - `name_fields`: the settings parsed from the file name (default: none).

    **Returns** the `MITPush` (float64 copies). Raises `RecordingError`, one line
    naming `source`, the key and the row, when a check fails.
    """
    streams = {}
    for key, rows in zip(MITPUSH_KEYS, (tip, wrench, object_pose), strict=True):
        try:
            a = np.array(rows, dtype=np.float64)
        except (TypeError, ValueError):
            raise RecordingError(f"{source}: {key}: must be rows of 4 numbers") from None
        if a.ndim != 2 or a.shape[1] != 4:
            raise RecordingError(f"{source}: {key}: must be rows of width 4, got shape {a.shape}")
        streams[key] = a
        _check_stream(a, key, source)
    return MITPush(*streams.values(), source=source, name_fields=dict(name_fields or {}))


def _check_stream(rows: np.ndarray, key: str, source: str) -> None:
    bad = ~np.isfinite(rows)
    if bad.any():
        i = int(np.flatnonzero(bad.any(axis=1))[0])
        raise RecordingError(
            f"{source}: {key}: row {i} is {rows[i].tolist()} (values must be finite, no NaN or inf)"
        )
    if rows.shape[0] < MIN_SAMPLES:
        raise RecordingError(
            f"{source}: {key}: only {rows.shape[0]} rows; each stream needs >= {MIN_SAMPLES}"
        )
    dt = np.diff(rows[:, 0])
    if not (dt > 0).all():
        i = int(np.flatnonzero(dt <= 0)[0]) + 1
        raise RecordingError(
            f"{source}: {key}: time goes backwards or repeats: row {i} has t = "
            f"{float(rows[i, 0])!r} s after t = {float(rows[i - 1, 0])!r} s in row {i - 1}"
        )


def _rows(value, key: str, source: str) -> np.ndarray:
    """A key's value as a `(n, 4)` array, checking the JSON types row by row."""
    if not isinstance(value, list):
        raise RecordingError(
            f"{source}: {key}: must be a list of [t, a, b, c] rows, got {type(value).__name__}"
        )
    if not value:
        raise RecordingError(f"{source}: {key}: empty (each stream needs >= {MIN_SAMPLES} rows)")
    for i, row in enumerate(value):
        if not isinstance(row, list) or len(row) != 4:
            what = f"{len(row)} values" if isinstance(row, list) else type(row).__name__
            raise RecordingError(
                f"{source}: {key}: row {i} must be [t, a, b, c] (4 numbers), got {what}"
            )
        for x in row:
            # bool is an int in Python; a JSON true/false is not a measurement.
            if isinstance(x, bool) or not isinstance(x, int | float):
                raise RecordingError(f"{source}: {key}: row {i}: {x!r} is not a number")
    return np.array(value, dtype=np.float64)


def read_mitpush(path) -> MITPush:
    """Read and validate one MIT Push JSON file.

    **Arguments**

    - `path`: the file: a JSON object with exactly the keys `tip_pose`, `ft_wrench`,
      `object_pose`, each a list of `[t, a, b, c]` rows of finite numbers with `t`
      strictly increasing (Unix s), at least 20 rows each.

    **Returns** an `MITPush` holding the rows exactly as in the file (float64), with
    `name_fields` parsed from the file name (empty when it does not match). Raises
    `RecordingError`, one line naming the file and the key (and row), for an
    unreadable file, invalid JSON, a missing or extra key, a value that is not a list
    of 4-number rows, a non-finite value, time going backwards, or a short stream.
    """
    path = Path(path)
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise RecordingError(f"{source}: cannot read MIT push file ({e.strerror})") from None
    except UnicodeDecodeError:
        raise RecordingError(f"{source}: not a text (JSON) file") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise RecordingError(
            f"{source}: not valid JSON: {e.msg} at line {e.lineno}, column {e.colno}"
        ) from None
    if not isinstance(data, dict):
        raise RecordingError(
            f"{source}: must be a JSON object with keys {', '.join(MITPUSH_KEYS)}, got "
            f"{type(data).__name__}"
        )
    missing = [k for k in MITPUSH_KEYS if k not in data]
    if missing:
        raise RecordingError(
            f"{source}: missing key(s) {', '.join(missing)} (an MIT push file has exactly "
            f"{', '.join(MITPUSH_KEYS)})"
        )
    extra = sorted(k for k in data if k not in MITPUSH_KEYS)
    if extra:
        raise RecordingError(
            f"{source}: unexpected key(s) {', '.join(extra)} (an MIT push file has exactly "
            f"{', '.join(MITPUSH_KEYS)})"
        )
    rows = [_rows(data[k], k, source) for k in MITPUSH_KEYS]
    return check_mitpush(*rows, source=source, name_fields=parse_mitpush_name(path.name))


def write_mitpush(path, push: MITPush) -> None:
    """Write an `MITPush` as an MIT Push JSON file (one row per line).

    Floats are written by `repr` (the shortest text that reads back as the same
    float64), so `read_mitpush` gives back identical arrays, and writing what it read
    reproduces the file's values and times.

    **Arguments**

    - `path`: the file to write (overwritten).
    - `push`: the `MITPush` (validated again by `check_mitpush`).

    **Returns** `None`. The keys are written in the order `MITPUSH_KEYS`.
    """
    check_mitpush(push.tip, push.wrench, push.object_pose, push.source)
    parts = []
    for key, rows in zip(MITPUSH_KEYS, (push.tip, push.wrench, push.object_pose), strict=True):
        lines = ",\n".join(
            "  [" + ", ".join(json.dumps(float(x)) for x in row) + "]" for row in rows
        )
        parts.append(f"{json.dumps(key)}: [\n{lines}\n]")
    Path(path).write_text("{\n" + ",\n".join(parts) + "\n}\n", encoding="utf-8")


_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_NAME = re.compile(
    rf"^motion_surface=(?P<surface>[^=]+?)_shape=(?P<shape>[^=]+?)"
    rf"_a=(?P<a>{_NUMBER})_v=(?P<v>{_NUMBER})_i=(?P<i>{_NUMBER})"
    rf"_s=(?P<s>{_NUMBER})_t=(?P<t>{_NUMBER})(?:\.json)?$"
)


def parse_mitpush_name(name) -> dict:
    """The settings in an MIT Push file name (never raises).

    `motion_surface=plywood_shape=rect1_a=0_v=100_i=1.000_s=0.500_t=0.000.json` gives
    `{"surface": "plywood", "shape": "rect1", "a": 0.0, "v": 100.0, "i": 1.0,
    "s": 0.5, "t": 0.0}`: the surface, the object's shape, the probe's acceleration
    `a` and speed `v` (the dataset's units, mm/s² and mm/s), the side `i`, the contact
    position along it `s` and the push angle `t`.

    **Arguments**

    - `name`: a file name or path (only the last component is read).

    **Returns** the dict, or `{}` when the name does not match the pattern.
    """
    try:
        match = _NAME.match(Path(str(name)).name)
    except (TypeError, ValueError):
        return {}
    if match is None:
        return {}
    fields = match.groupdict()
    return {k: (v if k in ("surface", "shape") else float(v)) for k, v in fields.items()}


@dataclass(frozen=True, eq=False)
class AlignedPush:
    """An `MITPush` resampled on one uniform grid of the tip clock (pushjax units).

    - `t0`: Unix time (tip clock) of the grid's `t = 0`, the first tip sample, s.
    - `t`: `(N,)` uniform grid from 0, s.
    - `tip`: `(N, 2)` probe-centre positions, cm.
    - `force`: `(N, 2)` force of the object on the probe, dyn (bias included);
      `force_valid` `(N,)`: inside the wrench stream's span and no gap longer than
      `max_gap`.
    - `object_pose`: `(N, 3)` object frame `x, y` (cm) and yaw (rad, unwrapped);
      `object_valid` `(N,)`: inside the pose stream's span and not inside a dropout
      longer than `max_gap`.
    - `max_gap`: the longest gap (s) across which values are interpolated.
    - `source`: where the push came from.

    Invalid samples hold finite values (interpolated across the gap, or the end value
    outside the span); use the masks.
    """

    t0: float
    t: np.ndarray
    tip: np.ndarray
    force: np.ndarray
    force_valid: np.ndarray
    object_pose: np.ndarray
    object_valid: np.ndarray
    max_gap: float
    source: str = "<mitpush>"

    @property
    def rate(self) -> float:
        """The grid's sample rate, Hz."""
        return float((self.t.shape[0] - 1) / (self.t[-1] - self.t[0]))


def _interpolate(grid, times, values, max_gap):
    """Linear interpolation of `values` `(n, k)` at `grid`, and where it is trusted."""
    out = np.stack([np.interp(grid, times, values[:, j]) for j in range(values.shape[1])], axis=1)
    tol = STAMP_TOLERANCE
    valid = (grid >= times[0] - tol) & (grid <= times[-1] + tol)
    # A grid point strictly inside a long gap has no sample near it on either side.
    k = np.clip(np.searchsorted(times, grid, side="right"), 1, times.shape[0] - 1)
    inside = (grid > times[k - 1] + tol) & (grid < times[k] - tol)
    valid &= ~(inside & (times[k] - times[k - 1] > max_gap))
    return out, valid


def _real(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def align_mitpush(
    push: MITPush,
    *,
    rate: float | None = None,
    force_clock_offset: float = 0.0,
    pose_clock_offset: float = 0.0,
    max_gap: float | None = None,
) -> AlignedPush:
    r"""Resample the three streams of an `MITPush` onto one uniform grid (pushjax units).

    **Clocks.** The three time stamps are taken to be Unix seconds of one common time
    base, each stream's clock off by a known constant: an instant that the tip clock
    stamps $\tau$ is stamped $\tau + \Delta_F$ by the wrench clock and
    $\tau + \Delta_P$ by the pose clock, with $\Delta_F$ = `force_clock_offset` and
    $\Delta_P$ = `pose_clock_offset` (default 0: the clocks agree, which the dataset
    says holds to a few ms). The offsets are not estimated here. Drift within a push
    (a second or two) is neglected.

    The grid is $t_k = k/\text{rate}$ from the first tip sample ($t_0$ Unix s) to the
    last, at the tip stream's rate unless `rate` is given (1 / its mean step, leaving out
    steps over 1.5 times the median: gaps). Each stream is
    interpolated linearly in its (offset-corrected) time; the yaw is unwrapped first.

    **Arguments**

    - `push`: the `MITPush`.
    - `rate`: the grid's rate, Hz (default: the tip stream's rate).
    - `force_clock_offset`, `pose_clock_offset`: $\Delta_F$, $\Delta_P$, s.
    - `max_gap`: a grid point inside a gap between samples longer than this (s) is
      marked invalid (default 2.5 tip periods); so is one outside a stream's span.

    **Returns** an `AlignedPush`. Raises `RecordingError` (one line) for a bad `rate`,
    offset or `max_gap`.
    """
    source = push.source
    for name, value in (
        ("force_clock_offset", force_clock_offset),
        ("pose_clock_offset", pose_clock_offset),
    ):
        if not _real(value) or not math.isfinite(value):
            raise RecordingError(f"{source}: {name}: must be a finite number of s, got {value!r}")
    t_tip = push.tip[:, 0]
    t0 = float(t_tip[0])
    tip_time = t_tip - t0
    # The mean step outside gaps: unlike the median, not moved by timing jitter.
    steps = np.diff(tip_time)
    period = float(np.mean(steps[steps <= 1.5 * np.median(steps)]))
    if rate is None:
        rate = 1.0 / period
    if not (_real(rate) and math.isfinite(rate) and rate > 0):
        raise RecordingError(f"{source}: rate: must be a finite number > 0 Hz, got {rate!r}")
    if max_gap is None:
        max_gap = MAX_GAP_PERIODS * period
    if not (_real(max_gap) and max_gap > 0):
        raise RecordingError(f"{source}: max_gap: must be a number > 0 s, got {max_gap!r}")
    # The last grid point may sit a rounding error past the last sample; keep it.
    num = int(math.floor(tip_time[-1] * rate * (1 + 1e-12))) + 1
    grid = np.arange(num) / rate
    tip, _ = _interpolate(grid, tip_time, push.tip_position, math.inf)
    force, force_valid = _interpolate(
        grid, (push.wrench[:, 0] - t0) - force_clock_offset, push.force, max_gap
    )
    pose_values = np.concatenate(
        [push.object_position, np.unwrap(push.object_yaw)[:, None]], axis=1
    )
    pose, pose_valid = _interpolate(
        grid, (push.object_pose[:, 0] - t0) - pose_clock_offset, pose_values, max_gap
    )
    return AlignedPush(t0, grid, tip, force, force_valid, pose, pose_valid, float(max_gap), source)
