r"""The push a recorded finger path stands for: piecewise-constant acceleration.

A recording stores finger positions $p_i$ at uniform times $t_i = i h$. pushjax
simulates pushes whose finger acceleration is piecewise constant (`pushjax.Push`), so
`push_from_positions` finds the `Push` whose path goes through the samples:

1. **Segments.** Central second differences $D_i = (p_{i+1} - 2p_i + p_{i-1})/h^2$ are
   exact for a quadratic, so they are constant inside a segment. A change of $D$
   larger than `20 ×` its 90th-percentile change (round-off) plus `1e-9 (1 + max|D|)` is a
   break; runs of at least 3 equal values are segments, shorter runs are the samples
   that straddle a jump.
2. **Jump times.** A jump from $a_1$ to $a_2$ at $t_m + \alpha h$, $0 \le \alpha < 1$,
   gives $D_m = a_1 + \Delta a\,(1-\alpha)^2/2$ and
   $D_{m+1} = a_2 - \Delta a\,\alpha^2/2$: solved for $\alpha$ from the better
   conditioned of the two (with only one straddling sample, from the branch that gives
   $\alpha \in [0, 1)$). Jumps within `1e-6 h` of a sample are put on it.
3. **Fit.** Given the jump times, the initial position, the initial velocity and the
   segment accelerations are a linear least-squares fit to all samples.
4. **Check.** The fitted path must reproduce every sample within `tolerance` (default
   1e-6 cm); otherwise the path is not a piecewise-constant-acceleration push (noisy
   positions, or a smooth acceleration profile) and a `RecordingError` says so.

The last segment is extended by one sample step past the end, so the acceleration in
force at the last sample is the one just before it (a `Push` is right-continuous and
zero after its segments). `canonical_push` puts a scenario's push in the same form, so
a synthetic recording and the push inferred from it agree at every sample.
"""

from __future__ import annotations

import numpy as np

from .._model._push import Push
from ._recording import RecordingError

__all__ = ["canonical_push", "pad_push", "push_from_positions"]

#: Largest number of constant-acceleration segments a recording may have.
MAX_SEGMENTS = 16

_MIN_RUN = 3


def _basis(t: np.ndarray, starts: np.ndarray, durations: np.ndarray) -> np.ndarray:
    """`(N, m)` position responses to unit accelerations on each segment (from rest)."""
    tau = np.clip(t[:, None] - starts[None, :], 0.0, durations[None, :])
    after = np.maximum(t[:, None] - starts[None, :] - durations[None, :], 0.0)
    return 0.5 * tau**2 + durations[None, :] * after


def _jump_offset(c_first: float, c_second: float | None) -> float:
    """Offset of a jump from the first straddling sample, in steps (step 2 of the docs)."""
    if c_second is not None:
        if c_first >= c_second:
            return 1.0 - np.sqrt(2.0 * np.clip(c_first, 0.0, 0.5))
        return np.sqrt(2.0 * np.clip(c_second, 0.0, 0.5))
    c = float(np.clip(c_first, 0.0, 1.0))
    if c <= 0.5:
        return 1.0 - np.sqrt(2.0 * c)
    return -(1.0 - np.sqrt(2.0 * (1.0 - c)))


def push_from_positions(
    t,
    positions,
    *,
    tolerance: float = 1e-6,
    max_segments: int = MAX_SEGMENTS,
    source: str = "<recording>",
) -> tuple[Push, float]:
    """The piecewise-constant-acceleration `Push` through sampled finger positions.

    **Arguments**

    - `t`: `(N,)` uniformly spaced times from 0, s (a validated `Recording.t`).
    - `positions`: `(N, 2)` finger-centre positions, cm.
    - `tolerance`: largest allowed distance between the fitted and the recorded path, cm.
    - `max_segments`: largest number of constant-acceleration segments.
    - `source`: the name used in error messages (a file name).

    **Returns** `(push, max_error)`: the `Push` (its segments cover `[0, t[-1] + h]`)
    and the largest distance of its path from the samples (cm). Raises
    `RecordingError` (one line) when the path cannot be represented. The method is in
    the module docstring.
    """
    t = np.asarray(t, dtype=np.float64)
    p = np.asarray(positions, dtype=np.float64)
    n = t.shape[0]
    h = (t[-1] - t[0]) / (n - 1)
    second = (p[2:] - 2.0 * p[1:-1] + p[:-2]) / h**2  # D at samples 1 .. n-2
    change = np.linalg.norm(np.diff(second, axis=0), axis=1)  # between D[k] and D[k+1]
    threshold = 20.0 * np.quantile(change, 0.9) + 1e-9 * (1.0 + np.abs(second).max())
    breaks = np.flatnonzero(change > threshold)
    bounds = np.concatenate([[0], breaks + 1, [second.shape[0]]])
    runs = [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True) if b > a]
    long_runs = [r for r in runs if r[1] - r[0] >= _MIN_RUN]
    where = f"{source}: finger path"
    if not long_runs or long_runs[0][0] != 0 or long_runs[-1][1] != second.shape[0]:
        raise RecordingError(
            f"{where}: the finger acceleration changes within {_MIN_RUN} samples of the start "
            "or the end, or never stays constant; pushjax needs a push with "
            "piecewise-constant acceleration, each piece at least 3 samples long"
        )
    if len(long_runs) > max_segments:
        raise RecordingError(
            f"{where}: {len(long_runs)} constant-acceleration segments, more than "
            f"{max_segments}; is the finger path smooth or noisy? pushjax needs a push "
            "with piecewise-constant acceleration"
        )
    accel = [np.median(second[a:b], axis=0) for a, b in long_runs]
    jumps = []
    for (a1, b1), (a2, b2), acc1, acc2 in zip(
        long_runs[:-1], long_runs[1:], accel[:-1], accel[1:], strict=True
    ):
        straddle = list(range(b1, a2))  # D indices between the two runs
        if len(straddle) > 2:
            raise RecordingError(
                f"{where}: the acceleration changes more than once between t = "
                f"{t[b1]:.6g} and {t[a2 + 1]:.6g} s (segments must be >= 3 samples long)"
            )
        delta = acc2 - acc1
        scale = float(delta @ delta)
        if not straddle:  # a jump too small to leave a straddling sample: midway
            jumps.append(t[b1] + 0.5 * h)  # D[b1 - 1] is at sample b1
            continue
        m = straddle[0] + 1  # sample index of the first straddling D
        c_first = float((second[m - 1] - acc1) @ delta) / scale
        c_second = float((acc2 - second[m]) @ delta) / scale if len(straddle) == 2 else None
        offset = _jump_offset(c_first, c_second)
        nearest = round(offset)
        if abs(offset - nearest) < 1e-6:
            offset = float(nearest)
        jumps.append(t[m] + offset * h)
    end = t[-1] + h
    edges = np.concatenate([[0.0], jumps, [end]])
    starts, durations = edges[:-1], np.diff(edges)
    if (durations <= 0).any():
        raise RecordingError(f"{where}: could not order the acceleration jumps")
    design = np.concatenate([np.ones((n, 1)), t[:, None], _basis(t, starts, durations)], axis=1)
    coef, *_ = np.linalg.lstsq(design, p, rcond=None)
    error = np.linalg.norm(design @ coef - p, axis=1)
    worst = int(np.argmax(error))
    if error[worst] > tolerance:
        raise RecordingError(
            f"{where}: no push with piecewise-constant acceleration fits it: the best has "
            f"its largest error {error[worst]:.3g} cm at t = {t[worst]:.6g} s (tolerance "
            f"{tolerance:g} cm); finger positions must be exact, e.g. from the controller"
        )
    segments = np.concatenate([durations[:, None], coef[2:]], axis=1)
    push = Push(coef[1], segments, position=coef[0], where=where)
    return push, float(error[worst])


def canonical_push(push: Push, t) -> Push:
    """`push` in the form `push_from_positions` returns, for samples at times `t`.

    `t` is the uniform sample grid `(N,)` from 0. The segments are cut to cover
    `[0, t[-1] + h]`: the acceleration at the last sample becomes the one just before
    it, and a profile that ends early gets an explicit zero-acceleration segment.
    Breakpoints within `1e-9 h` of a sample are put on it, as `push_from_positions`
    does. Positions and velocities before `t[-1] + h` are unchanged (up to that snap).

    **Arguments**

    - `push`: the `pushjax.Push` (e.g. a scenario's).
    - `t`: `(N,)` uniform sample times from 0, s.

    **Returns** the equivalent `Push`, whose segments end at `t[-1] + h`.
    """
    t = np.asarray(t, dtype=np.float64)
    duration = float(t[-1])
    h = duration / (t.shape[0] - 1)
    end = duration + h
    rows, start = [], 0.0
    for d, (ax, ay) in zip(np.asarray(push.durations), np.asarray(push.accelerations), strict=True):
        stop = min(start + float(d), end)
        k = int(np.clip(np.rint(stop / h), 0, t.shape[0] - 1))
        if abs(stop - t[k]) <= 1e-9 * h:
            stop = float(t[k])
        if stop > start:
            rows.append([stop, ax, ay])  # segment end times for now
            start = stop
    if start < duration or not rows:  # the profile ends before the push: zero after
        rows.append([end, 0.0, 0.0])
    else:  # make the last segment reach past the end
        rows[-1][0] = end
    # A switch exactly at the last sample would change its acceleration; drop it so
    # that sample keeps the acceleration before it.
    if len(rows) > 1 and rows[-2][0] >= duration:
        rows[-2][0] = end
        rows.pop()
    ends = np.array([r[0] for r in rows])
    segments = np.concatenate(
        [np.diff(np.concatenate([[0.0], ends]))[:, None], np.array([r[1:] for r in rows])], axis=1
    )
    return Push(np.asarray(push.velocity), segments, position=np.asarray(push.position))


def pad_push(push: Push, num_segments: int) -> Push:
    """`push` with zero-duration, zero-acceleration segments appended up to `num_segments`.

    Pushes with equal segment counts have equal shapes, so one compiled simulation
    serves them all (a zero-duration segment changes nothing).
    """
    m = int(push.durations.shape[0])
    if m > num_segments:
        raise ValueError(f"push has {m} segments, more than {num_segments}")
    rows = np.concatenate(
        [
            np.concatenate(
                [np.asarray(push.durations)[:, None], np.asarray(push.accelerations)], axis=1
            ),
            np.zeros((num_segments - m, 3)),
        ]
    )
    return Push(np.asarray(push.velocity), rows, position=np.asarray(push.position))
