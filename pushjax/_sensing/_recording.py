"""Recordings of pushes: finger positions and raw force-sensor readings, as CSV.

A recording is a CSV file with a header row and the columns

    t, finger_x, finger_y, raw_x, raw_y        (s, cm, cm, dyn, dyn)

in any order; other columns are ignored, and lines starting with `#` are comments
(`pushjax record` writes the true parameters of a synthetic recording there). The
samples must be finite, at least `MIN_SAMPLES` of them, with `t` strictly increasing
and uniformly spaced (the simulator samples `linspace(0, duration, N)`). `t` may start
anywhere; it is shifted to start at 0.

`read_recording` checks all of that and raises `RecordingError`, one line naming the
file, the row or column and what is wrong. Whether the finger touches the object and
whether the finger path is a push pushjax can simulate are checked against the
scenario by `pushjax.calibrate`.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._errors import InputError

__all__ = [
    "RECORDING_COLUMNS",
    "Recording",
    "RecordingError",
    "check_recording",
    "read_recording",
    "write_recording",
]

RECORDING_COLUMNS = ("t", "finger_x", "finger_y", "raw_x", "raw_y")
"""The columns a recording CSV must have, in this order when pushjax writes one.

`t` (s), `finger_x`, `finger_y` (finger centre, cm, world frame), `raw_x`, `raw_y`
(raw bridge readings, dyn).
"""

#: Fewest samples a recording may have.
MIN_SAMPLES = 20

#: Largest relative deviation of a time step from the mean step.
UNIFORM_TOLERANCE = 1e-6


class RecordingError(InputError):
    """A recording that cannot be used; the message is one line naming the file.

    Raised by `read_recording`, `check_recording`, `pushjax.push_from_positions` and
    `pushjax.calibrate`; a subclass of `pushjax.InputError` (and `ValueError`). The
    `pushjax` command prints it as one line and exits with code 2.
    """


@dataclass(frozen=True)
class Recording:
    """One recorded push (NumPy float64 arrays).

    - `t`: `(N,)` sample times, s, from 0, uniformly spaced.
    - `finger`: `(N, 2)` finger-centre positions, cm, world frame.
    - `raw`: `(N, 2)` raw bridge readings, dyn.
    - `source`: where it came from (a file name), for messages.
    - `comments`: the file's `#` lines, without the `#`.
    """

    t: np.ndarray
    finger: np.ndarray
    raw: np.ndarray
    source: str = "<recording>"
    comments: tuple[str, ...] = field(default=())

    @property
    def num_samples(self) -> int:
        return int(self.t.shape[0])

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])


def check_recording(t, finger, raw, source: str = "<recording>") -> Recording:
    """Validate arrays as a recording (see the module docstring).

    **Arguments**

    - `t`: `(N,)` sample times, s: finite, strictly increasing, uniformly spaced,
      `N >= MIN_SAMPLES` (20).
    - `finger`: `(N, 2)` finger-centre positions, cm.
    - `raw`: `(N, 2)` raw bridge readings, dyn.
    - `source`: the name used in error messages (a file name).

    **Returns** a `Recording` with `t` shifted to start at 0. Raises `RecordingError`,
    one line naming `source` and the sample, when a check fails.
    """
    t = np.asarray(t, dtype=np.float64)
    finger = np.asarray(finger, dtype=np.float64)
    raw = np.asarray(raw, dtype=np.float64)
    n = t.shape[0] if t.ndim == 1 else -1
    if t.ndim != 1 or finger.shape != (n, 2) or raw.shape != (n, 2):
        raise RecordingError(
            f"{source}: t, finger and raw must have shapes (N,), (N, 2), (N, 2); got "
            f"{t.shape}, {finger.shape}, {raw.shape}"
        )
    for name, values in (("t", t[:, None]), ("finger", finger), ("raw", raw)):
        bad = ~np.isfinite(values)
        if bad.any():
            row = int(np.flatnonzero(bad.any(axis=1))[0])
            raise RecordingError(
                f"{source}: sample {row}: {name} is {values[row].tolist()} "
                "(recordings must be finite, no NaN or inf)"
            )
    if n < MIN_SAMPLES:
        raise RecordingError(f"{source}: only {n} samples; a recording needs >= {MIN_SAMPLES}")
    dt = np.diff(t)
    if not (dt > 0).all():
        k = int(np.flatnonzero(dt <= 0)[0])
        raise RecordingError(
            f"{source}: t is not strictly increasing: sample {k + 1} has t = {t[k + 1]:.9g} s "
            f"after t = {t[k]:.9g} s"
        )
    step = (t[-1] - t[0]) / (n - 1)
    worst = float(np.max(np.abs(dt - step)))
    if worst > UNIFORM_TOLERANCE * step:
        raise RecordingError(
            f"{source}: t is not uniformly sampled: steps range from {dt.min():.6g} to "
            f"{dt.max():.6g} s (pushjax needs a constant sample rate)"
        )
    return Recording(t - t[0], finger, raw, source)


def read_recording(path) -> Recording:
    """Read and validate a recording CSV.

    **Arguments**

    - `path`: the CSV file: a header row with at least the `RECORDING_COLUMNS`
      (`t, finger_x, finger_y, raw_x, raw_y`: s, cm, cm, dyn, dyn) in any order, other
      columns ignored, `#` lines kept as comments.

    **Returns** a `Recording` (`t` from 0; `source` is the path, `comments` the `#`
    lines). Raises `RecordingError`, one line naming the file and the line or column,
    for an unreadable file, missing or duplicate columns, a non-numeric or non-finite
    value, or the checks of `check_recording`.
    """
    path = Path(path)
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise RecordingError(f"{source}: cannot read recording ({e.strerror})") from None
    except UnicodeDecodeError:
        raise RecordingError(f"{source}: not a text CSV file") from None
    comments, lines, numbers = [], [], []
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            comments.append(stripped[1:].strip())
            continue
        lines.append(line)
        numbers.append(number)
    if not lines:
        raise RecordingError(f"{source}: empty recording (no header row)")
    rows = list(csv.reader(lines))
    header = [h.strip() for h in rows[0]]
    if len(set(header)) != len(header):
        dup = sorted({h for h in header if header.count(h) > 1})
        raise RecordingError(f"{source}: duplicate column(s) {', '.join(dup)}")
    missing = [c for c in RECORDING_COLUMNS if c not in header]
    if missing:
        raise RecordingError(
            f"{source}: missing column(s) {', '.join(missing)} "
            f"(a recording needs {', '.join(RECORDING_COLUMNS)}; found {', '.join(header)})"
        )
    index = [header.index(c) for c in RECORDING_COLUMNS]
    data = np.empty((len(rows) - 1, len(RECORDING_COLUMNS)))
    for i, (row, line_no) in enumerate(zip(rows[1:], numbers[1:], strict=True)):
        if len(row) != len(header):
            raise RecordingError(
                f"{source}: line {line_no} has {len(row)} fields, the header has {len(header)}"
            )
        for j, k in enumerate(index):
            cell = row[k].strip()
            try:
                value = float(cell)
            except ValueError:
                raise RecordingError(
                    f"{source}: line {line_no}, column {RECORDING_COLUMNS[j]}: "
                    f"{cell!r} is not a number"
                ) from None
            if not math.isfinite(value):
                raise RecordingError(
                    f"{source}: line {line_no}, column {RECORDING_COLUMNS[j]}: {cell} "
                    "(recordings must be finite, no NaN or inf)"
                )
            data[i, j] = value
    rec = check_recording(data[:, 0], data[:, 1:3], data[:, 3:5], source)
    return Recording(rec.t, rec.finger, rec.raw, source, tuple(comments))


def write_recording(path, recording: Recording, comments=()) -> None:
    """Write a recording as CSV (17 significant digits, so it reads back exactly).

    **Arguments**

    - `path`: the file to write (overwritten).
    - `recording`: the `Recording`; its own `comments` are written first, as `#` lines.
    - `comments`: more comment lines (strings, without the `#`).

    **Returns** `None`. The columns are `RECORDING_COLUMNS`, in that order.
    """
    with open(path, "w", newline="") as f:
        for line in (*recording.comments, *comments):
            f.write(f"# {line}\n")
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(RECORDING_COLUMNS)
        for i in range(recording.num_samples):
            values = (recording.t[i], *recording.finger[i], *recording.raw[i])
            writer.writerow([f"{float(x):.17g}" for x in values])
