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

`MITPush` holds the rows as in the file (SI units, Unix seconds), each stream in time
order, and converts them to pushjax units (cm, dyn, dyn·cm; 1 N = 1e5 dyn, 1 N·m =
1e7 dyn·cm). Motion capture stamps some rows earlier than the row before them:
`check_mitpush` puts such rows in order, merges repeated stamps and counts what it did
(`MITPush.repairs`), and refuses disorder beyond stamping jitter. `read_mitpush` reads a
file in chunks, in memory proportional to its rows. `align_mitpush` resamples the three
streams onto one uniform grid on the tip clock.
"""

from __future__ import annotations

import json
import math
import numbers
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ._recording import MIN_SAMPLES, RecordingError

__all__ = [
    "MITPUSH_KEYS",
    "MITPUSH_PROBE_RADIUS",
    "AlignedPush",
    "MITPush",
    "MITPushRepairs",
    "StreamRepairs",
    "align_mitpush",
    "check_mitpush",
    "parse_mitpush_name",
    "read_mitpush",
    "stream_period",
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

#: A stream whose time stamps step back by more than this many median sample periods
#: is refused (`check_mitpush`): motion capture stamps a row up to about 5 periods
#: early (typically 1), so more than 8 is not stamping jitter but a broken log.
MAX_STEP_BACK_PERIODS = 8.0

#: A stream with more than this share of its rows out of order or sharing a time stamp
#: with other values is refused (`check_mitpush`): real logs have a few percent.
MAX_DISORDER_FRACTION = 0.1

#: Characters that `read_mitpush` reads from a file at a time.
READ_CHUNK = 1 << 20

#: The streams whose last column is an angle (yaw, rad): averaged on the circle.
_ANGLE_KEYS = ("tip_pose", "object_pose")


class StreamRepairs(NamedTuple):
    """What `check_mitpush` repaired in one stream's time stamps (all zero: nothing).

    - `reordered`: rows stamped earlier than the row before them, put in order (a
      stable sort by `t`).
    - `max_step_back`: the largest amount by which a row is stamped before a row above
      it, s (0 when none is).
    - `duplicates`: exact duplicates (the same `t` and values as another row), merged
      into one row.
    - `averaged`: rows with the same `t` as another row but other values, merged into
      their mean (the yaw of `tip_pose` and `object_pose` as a mean on the circle).
    """

    reordered: int = 0
    max_step_back: float = 0.0
    duplicates: int = 0
    averaged: int = 0

    def describe(self) -> str:
        """The repairs in words, `""` when there are none: e.g. `"7 rows out of order by
        up to 20 ms put in order; 1 duplicate merged"`."""
        parts = []
        if self.reordered:
            parts.append(
                f"{_count(self.reordered, 'row')} out of order by up to "
                f"{1e3 * self.max_step_back:.3g} ms put in order"
            )
        if self.duplicates:
            parts.append(f"{_count(self.duplicates, 'duplicate')} merged")
        if self.averaged:
            parts.append(
                f"{_count(self.averaged, 'row')} with a repeated time stamp and other values "
                "averaged"
            )
        return "; ".join(parts)


class MITPushRepairs(NamedTuple):
    """The repairs of the three streams of an `MITPush` (`StreamRepairs` each), by key."""

    tip_pose: StreamRepairs = StreamRepairs()
    ft_wrench: StreamRepairs = StreamRepairs()
    object_pose: StreamRepairs = StreamRepairs()

    def describe(self) -> tuple[str, ...]:
        """One `"key: repairs in words"` for each stream with repairs (empty if none)."""
        return tuple(
            f"{key}: {text}"
            for key, repairs in zip(MITPUSH_KEYS, self, strict=True)
            if (text := repairs.describe())
        )


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" + ("" if n == 1 else "s")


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
    - `repairs`: what `check_mitpush` repaired in the time stamps (`MITPushRepairs`;
      all zero for rows that were in order).

    Build one with `check_mitpush` (or `read_mitpush`), which validates the arrays and
    puts each stream in time order. The properties give the streams in pushjax units
    (cm, dyn, dyn·cm), on their own clocks.
    """

    tip: np.ndarray
    wrench: np.ndarray
    object_pose: np.ndarray
    source: str = "<mitpush>"
    name_fields: dict = field(default_factory=dict)
    repairs: MITPushRepairs = MITPushRepairs()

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


def check_mitpush(
    tip, wrench, object_pose, source: str = "<mitpush>", name_fields=None, *, repair=True
) -> MITPush:
    r"""Validate three streams as an `MITPush` (the rows as in the file, SI units), and
    put their time stamps in order.

    **Time stamps.** Motion capture stamps some rows earlier than the row before them
    (by up to about 5 sample periods), and a log may repeat a row. With `repair`
    (default), each stream is put in order by a stable sort on `t`; exact duplicate
    rows are merged into one; rows with the same `t` but other values are merged into
    their mean (the yaw of `tip_pose` and `object_pose` on the circle,
    $\operatorname{atan2}(\sum\sin\psi, \sum\cos\psi)$). What was repaired is counted
    in `MITPush.repairs`. Disorder that is not stamping jitter is refused: a row
    stamped more than `MAX_STEP_BACK_PERIODS` (8) median sample periods before a row
    above it, or more than `MAX_DISORDER_FRACTION` (10 %) of a stream's rows out of
    order or sharing a stamp with other values. With `repair=False` any `t` that does
    not strictly increase is refused (the strict check of a file pushjax wrote).

    **Arguments**

    - `tip`, `wrench`, `object_pose`: `(N, 4)`, `(M, 4)`, `(K, 4)` rows `[t, a, b, c]`
      (see `MITPush`): finite numbers, at least `MIN_SAMPLES` (20) rows each (after
      merging).
    - `source`: the name used in error messages (a file name).
    - `name_fields`: the settings parsed from the file name (default: none).
    - `repair`: put the stamps in order as above (default True), or refuse any
      disorder.

    **Returns** the `MITPush` (float64 copies, each stream with `t` strictly
    increasing). Raises `RecordingError`, one line naming `source`, the key and the
    row, when a check fails.
    """
    streams = []
    for key, rows in zip(MITPUSH_KEYS, (tip, wrench, object_pose), strict=True):
        try:
            a = np.array(rows, dtype=np.float64)
        except (TypeError, ValueError):
            raise RecordingError(f"{source}: {key}: must be rows of 4 numbers") from None
        if a.ndim != 2 or a.shape[1] != 4:
            raise RecordingError(f"{source}: {key}: must be rows of width 4, got shape {a.shape}")
        streams.append(a)
    return _checked(streams, source, name_fields, repair)


def _checked(streams: list, source, name_fields, repair) -> MITPush:
    """`check_mitpush` of three `(n, 4)` float64 arrays, taken out of `streams` (so that
    an array out of order is freed once sorted) and not copied when in order."""
    checked, repairs = [], []
    for i, key in enumerate(MITPUSH_KEYS):
        rows, streams[i] = streams[i], None
        _check_values(rows, key, source)
        rows, done = _in_order(rows, key, source, repair)
        checked.append(rows)
        repairs.append(done)
    return MITPush(
        *checked,
        source=source,
        name_fields=dict(name_fields or {}),
        repairs=MITPushRepairs(*repairs),
    )


def _check_values(rows: np.ndarray, key: str, source: str) -> None:
    """Finite values and enough rows, in any order."""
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


def _in_order(rows: np.ndarray, key: str, source: str, repair: bool):
    """The rows with `t` strictly increasing, and the `StreamRepairs` that made them so
    (the rules of `check_mitpush`)."""
    t = rows[:, 0]
    dt = np.diff(t)
    if (dt > 0).all():
        return rows, StreamRepairs()
    n = rows.shape[0]
    first = int(np.flatnonzero(dt <= 0)[0]) + 1
    at_first = f"row {first} has t = {float(t[first])!r} s after t = {float(t[first - 1])!r} s"
    if not repair:
        raise RecordingError(
            f"{source}: {key}: time goes backwards or repeats: {at_first} in row {first - 1}"
        )
    reordered = int(np.count_nonzero(dt < 0))
    # The sample period: the median step forward (a late stamp's steps are a few in 10).
    period = float(np.median(dt[dt > 0])) if (dt > 0).any() else math.inf
    del dt
    # How far each row is stamped before the latest stamp above it (> 0: out of order).
    back = np.maximum.accumulate(t)[:-1]
    back -= t[1:]
    far = np.flatnonzero(back > MAX_STEP_BACK_PERIODS * period)
    if far.size:
        i = int(far[0]) + 1
        j = int(np.argmax(t[:i]))
        raise RecordingError(
            f"{source}: {key}: row {i} has t = {float(t[i])!r} s, {1e3 * back[i - 1]:.3g} ms "
            f"({back[i - 1] / period:.3g} sample periods) before t = {float(t[j])!r} s in row "
            f"{j}; more than {MAX_STEP_BACK_PERIODS:g} periods back is not stamping jitter"
        )
    max_step_back = float(max(back.max(), 0.0))
    del back
    s = rows[np.argsort(t, kind="stable")]
    del rows, t  # the caller's copy is the only other reference (`_checked`)
    steps = np.diff(s[:, 0])
    tie = steps == 0
    duplicates = averaged = 0
    if tie.any():
        # Among the rows that share a stamp, exact duplicates are adjacent once sorted by
        # every column (t first): all but one of each are dropped.
        shared = np.zeros(n, bool)
        shared[1:] |= tie
        shared[:-1] |= tie
        index = np.flatnonzero(shared)
        order = np.lexsort(s[index].T[::-1])
        same = (s[index[order[1:]]] == s[index[order[:-1]]]).all(axis=1)
        keep = np.ones(n, bool)
        keep[index[order[1:]][same]] = False
        duplicates = int(np.count_nonzero(same))
        s = s[keep]
        starts = np.flatnonzero(np.concatenate([[True], np.diff(s[:, 0]) > 0]))
        averaged = s.shape[0] - starts.size
    if reordered + averaged > MAX_DISORDER_FRACTION * n:
        raise RecordingError(
            f"{source}: {key}: {reordered + averaged} of {n} rows are out of order or share "
            f"a time stamp with other values (the first: {at_first}); more than "
            f"{MAX_DISORDER_FRACTION:.0%} of a stream is not stamping jitter"
        )
    if averaged:
        s = _merge_stamps(s, starts, key in _ANGLE_KEYS)
    if s.shape[0] < MIN_SAMPLES:
        raise RecordingError(
            f"{source}: {key}: only {s.shape[0]} rows with distinct time stamps; each "
            f"stream needs >= {MIN_SAMPLES}"
        )
    return s, StreamRepairs(reordered, max_step_back, duplicates, averaged)


def _merge_stamps(rows: np.ndarray, starts: np.ndarray, angle: bool) -> np.ndarray:
    """Rows sorted by `t`, each run of equal `t` (from the indices `starts`) merged into
    its mean; the yaw (last column) on the circle if `angle`. Single rows and the stamps
    are kept exactly (a sum of k equal stamps over k is not always the stamp)."""
    counts = np.diff(np.append(starts, rows.shape[0]))
    multi = counts > 1
    first, size = starts[multi], counts[multi]
    offsets = np.cumsum(size) - size
    members = rows[np.arange(size.sum()) - np.repeat(offsets - first, size)]
    mean = np.add.reduceat(members, offsets, axis=0) / size[:, None]
    if angle:
        yaw = members[:, 3]
        sin, cos = np.add.reduceat(np.sin(yaw), offsets), np.add.reduceat(np.cos(yaw), offsets)
        mean[:, 3] = np.arctan2(sin, cos)
    rows[first, 1:] = mean[:, 1:]
    return rows[starts]


# --- Reading: a streaming JSON scanner -------------------------------------------------

_WS = "[ \t\n\r]*"
#: A JSON number (`json`'s grammar), or Python's NaN and ±Infinity (refused as not
#: finite, after they are read, with the row).
_JSON_NUMBER = r"(?:-?(?:0|[1-9][0-9]*)(?:\.[0-9]+)?(?:[eE][-+]?[0-9]+)?|NaN|-?Infinity)"
_ROW = r"\[" + rf"{_WS},".join([rf"{_WS}{_JSON_NUMBER}"] * 4) + rf"{_WS}\]"
#: Rows, each followed by its comma (possessive: no backtracking over a long run).
_ROWS_THEN_COMMA = re.compile(rf"(?:{_WS}{_ROW}{_WS},)*+")
#: The last row of a list, and the list's `]`.
_LAST_ROW = re.compile(rf"{_WS}{_ROW}{_WS}\]")
_SKIP_WS = re.compile(_WS)
_PUNCTUATION = str.maketrans("[],", "   ")
#: A value's end within this many characters of the buffer's end may be cut short.
_TOKEN_MARGIN = 64


class _DuplicateKey(Exception):
    """A key that a JSON object has twice (`args[0]`)."""


def _no_duplicates(pairs):
    """`json`'s `object_pairs_hook`: the object as a dict, unless a key repeats."""
    seen = set()
    for key, _ in pairs:
        if key in seen:
            raise _DuplicateKey(key)
        seen.add(key)
    return dict(pairs)


#: Decodes the values that are not plain rows (keys, and anything else, for its type or
#: its error), refusing duplicate keys at any depth.
_DECODER = json.JSONDecoder(object_pairs_hook=_no_duplicates)


class _Scanner:
    """A JSON text read `READ_CHUNK` characters at a time: `buf[pos:]` is what is not yet
    parsed, `line` and `column` locate `buf[0]` in the file (1-based)."""

    def __init__(self, file, source: str):
        self.file, self.source = file, source
        self.buf, self.pos, self.eof = "", 0, False
        self.line, self.column = 1, 1

    def fill(self, need: int | None = None) -> None:
        """Read until `need` (default `READ_CHUNK`) characters are left after `pos`, or
        the end of the file; what is already parsed is dropped."""
        need = READ_CHUNK if need is None else need
        if self.eof or len(self.buf) - self.pos >= need:
            return
        done = self.buf[: self.pos]
        lines = done.count("\n")
        if lines:
            self.line += lines
            self.column = len(done) - done.rfind("\n")
        else:
            self.column += len(done)
        pieces = [self.buf[self.pos :]]
        size = len(pieces[0])
        while size < need:
            chunk = self.file.read(READ_CHUNK)
            if not chunk:
                self.eof = True
                break
            pieces.append(chunk)
            size += len(chunk)
        self.buf, self.pos = "".join(pieces), 0

    def where(self, pos: int) -> str:
        last = self.buf.rfind("\n", 0, pos)
        line = self.line + self.buf.count("\n", 0, pos)
        column = pos - last if last >= 0 else self.column + pos
        return f"line {line}, column {column}"

    def invalid(self, message: str, pos: int | None = None) -> RecordingError:
        where = self.where(self.pos if pos is None else pos)
        return RecordingError(f"{self.source}: not valid JSON: {message} at {where}")

    def peek(self) -> str:
        """The next character after whitespace (`""` at the end of the file)."""
        while True:
            self.pos = _SKIP_WS.match(self.buf, self.pos).end()
            if self.pos < len(self.buf) or self.eof:
                return self.buf[self.pos : self.pos + 1]
            self.fill()

    def value(self):
        """The JSON value at `pos` (after `peek`), decoded by `json`, reading more of the
        file while it may be cut short."""
        while True:
            self.fill(_TOKEN_MARGIN)
            try:
                value, end = _DECODER.raw_decode(self.buf, self.pos)
            except json.JSONDecodeError as e:
                if self.eof or (
                    e.pos < len(self.buf) - _TOKEN_MARGIN
                    and not e.msg.startswith("Unterminated string")
                ):
                    raise self.invalid(e.msg, e.pos) from None
            except _DuplicateKey as e:
                raise RecordingError(f"{self.source}: duplicate key {e.args[0]!r}") from None
            else:
                if self.eof or end < len(self.buf) - _TOKEN_MARGIN:
                    self.pos = end
                    return value
            self.fill(2 * (len(self.buf) - self.pos) + READ_CHUNK)

    def rows(self, key: str) -> np.ndarray:
        """The list of `[t, a, b, c]` rows at `pos`, as an `(n, 4)` float64 array."""
        if self.peek() != "[":
            value = self.value()
            raise RecordingError(
                f"{self.source}: {key}: must be a list of [t, a, b, c] rows, got "
                f"{type(value).__name__}"
            )
        self.pos += 1
        if self.peek() == "]":
            raise RecordingError(
                f"{self.source}: {key}: empty (each stream needs >= {MIN_SAMPLES} rows)"
            )
        parts, count = [], 0
        while True:
            self.fill(READ_CHUNK // 2)
            run = _ROWS_THEN_COMMA.match(self.buf, self.pos)
            if run.end() > self.pos:
                parts.append(_parse_rows(run.group()))
                count += parts[-1].shape[0]
                self.pos = run.end()
            last = _LAST_ROW.match(self.buf, self.pos)
            if last is not None:
                parts.append(_parse_rows(last.group()))
                self.pos = last.end()
                break
            if not self.eof and len(self.buf) - self.pos < READ_CHUNK // 2:
                continue  # a row cut at the end of the buffer
            # Not a plain row of 4 numbers: json says what it is.
            self.peek()
            parts.append(_row(self.value(), count, key, self.source))
            count += 1
            following = self.peek()
            self.pos += 1
            if following == "]":
                break
            if following != ",":
                raise self.invalid("Expecting ',' delimiter", self.pos - 1)
        return np.concatenate(parts).reshape(-1, 4)


def _parse_rows(text: str) -> np.ndarray:
    """`(n, 4)` floats of rows matched by `_ROW` (Python's `float`: correctly rounded)."""
    values = np.fromiter(map(float, text.translate(_PUNCTUATION).split()), np.float64)
    return values.reshape(-1, 4)


def _row(value, i: int, key: str, source: str) -> np.ndarray:
    """One row as decoded by `json`, checked: a list of 4 numbers."""
    if not isinstance(value, list) or len(value) != 4:
        what = f"{len(value)} values" if isinstance(value, list) else type(value).__name__
        raise RecordingError(
            f"{source}: {key}: row {i} must be [t, a, b, c] (4 numbers), got {what}"
        )
    for x in value:
        # bool is an int in Python; a JSON true/false is not a measurement.
        if isinstance(x, bool) or not isinstance(x, int | float):
            raise RecordingError(f"{source}: {key}: row {i}: {x!r} is not a number")
    # An integer too large for a float is infinite (refused as not finite, with the row).
    return np.array([[_to_float(x) for x in value]])


def _to_float(x) -> float:
    try:
        return float(x)
    except OverflowError:
        return math.inf if x > 0 else -math.inf


def _scan(file, source: str) -> list[np.ndarray]:
    """The three streams of an MIT Push JSON text, in `MITPUSH_KEYS` order."""
    scan = _Scanner(file, source)
    keys = ", ".join(MITPUSH_KEYS)
    first = scan.peek()
    if first != "{":
        if first == "":
            raise scan.invalid("Expecting value")
        value = scan.value()
        raise RecordingError(
            f"{source}: must be a JSON object with keys {keys}, got {type(value).__name__}"
        )
    scan.pos += 1
    streams = {}
    following = scan.peek()
    while following != "}":
        if following != '"':
            raise scan.invalid("Expecting property name enclosed in double quotes")
        key = scan.value()
        if scan.peek() != ":":
            raise scan.invalid("Expecting ':' delimiter")
        scan.pos += 1
        if key in streams:
            raise RecordingError(
                f"{source}: duplicate key {key!r} (an MIT push file has each of {keys} once)"
            )
        if key not in MITPUSH_KEYS:
            raise RecordingError(
                f"{source}: unexpected key(s) {key} (an MIT push file has exactly {keys})"
            )
        streams[key] = scan.rows(key)
        following = scan.peek()
        if following == ",":
            scan.pos += 1
            following = scan.peek()
            if following == "}":
                raise scan.invalid("Expecting property name enclosed in double quotes")
        elif following != "}":
            raise scan.invalid("Expecting ',' delimiter")
    scan.pos += 1
    if scan.peek() != "":
        raise scan.invalid("Extra data")
    missing = [k for k in MITPUSH_KEYS if k not in streams]
    if missing:
        raise RecordingError(
            f"{source}: missing key(s) {', '.join(missing)} (an MIT push file has exactly "
            f"{keys})"
        )
    return [streams[k] for k in MITPUSH_KEYS]


def read_mitpush(path, *, repair: bool = True) -> MITPush:
    """Read and validate one MIT Push JSON file, in memory proportional to its rows.

    The file is read `READ_CHUNK` characters at a time by a scanner that checks the
    JSON and parses the rows into float64 arrays (8 bytes a value: a file of 2 million
    rows needs about 64 MB per stream, not the gigabytes of `json.loads`). Each value
    is parsed by Python's `float`, as `json` does, so the arrays are those `json`
    would give.

    **Arguments**

    - `path`: the file: a JSON object with exactly the keys `tip_pose`, `ft_wrench`,
      `object_pose` (each once), each a list of `[t, a, b, c]` rows of finite numbers
      (`t` in Unix s), at least 20 rows each.
    - `repair`: put out-of-order time stamps in order and merge repeated ones
      (default), as `check_mitpush` says; False refuses any `t` that does not strictly
      increase.

    **Returns** an `MITPush` holding the rows as in the file (float64), each stream in
    time order, with its `repairs`, and `name_fields` parsed from the file name (empty
    when it does not match). Raises `RecordingError`, one line naming the file and the
    key (and row), for an unreadable file, invalid JSON (with its line and column), a
    missing, extra or duplicate key, a value that is not a list of 4-number rows, a
    non-finite value, time stamps out of order beyond repair (`check_mitpush`), or a
    short stream.
    """
    path = Path(path)
    source = str(path)
    try:
        with open(path, encoding="utf-8") as file:
            streams = _scan(file, source)
    except OSError as e:
        raise RecordingError(f"{source}: cannot read MIT push file ({e.strerror})") from None
    except UnicodeDecodeError:
        raise RecordingError(f"{source}: not a text (JSON) file") from None
    return _checked(streams, source, parse_mitpush_name(path.name), repair)


#: Rows that `write_mitpush` joins into one string before writing it.
_WRITE_BLOCK = 10_000


def write_mitpush(path, push: MITPush) -> None:
    """Write an `MITPush` as an MIT Push JSON file (one row per line).

    Floats are written by `repr` (the shortest text that reads back as the same
    float64), so `read_mitpush` gives back identical arrays, and writing what it read
    reproduces the file's values and times. The rows are written in their order, in
    blocks (a long recording is not built as one string): an `MITPush` built directly
    with rows out of order gives a file with the rows out of order.

    **Arguments**

    - `path`: the file to write (overwritten).
    - `push`: the `MITPush`: its streams must be `(n, 4)` finite numbers, at least 20
      rows each.

    **Returns** `None`. The keys are written in the order `MITPUSH_KEYS`. Raises
    `RecordingError` for streams that are not finite rows of 4 numbers.
    """
    streams = (push.tip, push.wrench, push.object_pose)
    for key, rows in zip(MITPUSH_KEYS, streams, strict=True):
        rows = np.asarray(rows, dtype=np.float64)
        if rows.ndim != 2 or rows.shape[1] != 4:
            raise RecordingError(
                f"{push.source}: {key}: must be rows of width 4, got shape {rows.shape}"
            )
        _check_values(rows, key, push.source)
    with open(path, "w", encoding="utf-8") as f:
        f.write("{\n")
        for k, (key, rows) in enumerate(zip(MITPUSH_KEYS, streams, strict=True)):
            f.write(("" if k == 0 else ",\n") + f"{json.dumps(key)}: [\n")
            rows = np.asarray(rows, dtype=np.float64)
            for start in range(0, rows.shape[0], _WRITE_BLOCK):
                block = rows[start : start + _WRITE_BLOCK].tolist()
                f.write(
                    ("" if start == 0 else ",\n")
                    + ",\n".join(f"  [{a!r}, {b!r}, {c!r}, {d!r}]" for a, b, c, d in block)
                )
            f.write("\n]")
        f.write("\n}\n")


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


def stream_period(times) -> float:
    """A stream's sample period (s): the mean step between its stamps `times`, leaving
    out steps over 1.5 times the median (gaps). Unlike the median, the mean is not
    moved by timing jitter. `align_mitpush`'s default grid runs at 1 / this."""
    steps = np.diff(np.asarray(times, float))
    return float(np.mean(steps[steps <= 1.5 * np.median(steps)]))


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
    period = stream_period(tip_time)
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
