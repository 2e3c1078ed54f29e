"""Finger motion: piecewise-constant acceleration profiles (the push).

A `Push` starts at `position` with `velocity` (world frame, cm and cm/s) and then
follows contiguous segments of constant acceleration: segment `k` lasts
`durations[k]` seconds with acceleration `accelerations[k]` (cm/s²). After the last
segment the acceleration is zero. Position, velocity and acceleration are exact
closed forms of time, so the simulation can step exactly onto the jumps.

`Push` is an immutable pytree; pushes with the same number of segments can be
stacked with `pushjax.stack` and vmapped.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .._errors import InputError
from .._types import Array, ScalarLike

__all__ = ["Push", "finger_motion", "jump_times"]


class Push(eqx.Module):
    """A finger motion with piecewise-constant acceleration.

    **Arguments**

    - `velocity`: `(2,)` finger velocity at t = 0, cm/s, world frame.
    - `accelerations`: `(m, 3)` rows `[duration, a_x, a_y]` (s, cm/s²), applied one
      after the other from t = 0; zero afterwards. May be empty.
    - `position`: `(2,)` finger centre at t = 0, cm (default the origin).
    - `where`: the prefix of error messages (default `"push"`, the scenario section).

    Validated here, outside `jit` (`pushjax.InputError` on bad input). Stored fields:
    `position`, `velocity`, `durations` `(m,)` (s) and `accelerations` `(m, 2)`
    (cm/s²). Pushes with the same number of segments stack (`pushjax.stack`) and vmap.
    """

    position: Array
    velocity: Array
    durations: Array
    accelerations: Array

    def __init__(self, velocity, accelerations=(), position=(0.0, 0.0), *, where: str = "push"):
        vel = _vector(velocity, f"{where}.velocity")
        pos = _vector(position, f"{where}.position")
        try:
            seg = np.asarray(accelerations, dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError(
                f"{where}.acceleration: must be a list of [duration, ax, ay] rows of numbers, "
                f"got {accelerations!r}"
            ) from None
        if seg.size == 0:
            seg = np.zeros((0, 3))
        if seg.ndim != 2 or seg.shape[1] != 3:
            raise InputError(
                f"{where}.acceleration: must be a list of [duration, ax, ay] rows, "
                f"got shape {seg.shape}"
            )
        for k, row in enumerate(seg):
            if not np.isfinite(row).all():
                raise InputError(
                    f"{where}.acceleration[{k}]: values must be finite, got {row.tolist()}"
                )
            if row[0] < 0:
                raise InputError(f"{where}.acceleration[{k}]: duration must be >= 0, got {row[0]}")
        self.position = jnp.asarray(pos)
        self.velocity = jnp.asarray(vel)
        self.durations = jnp.asarray(seg[:, 0])
        self.accelerations = jnp.asarray(seg[:, 1:])


def _vector(value, where: str) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{where}: must be a pair of numbers [x, y], got {value!r}") from None
    if v.shape != (2,):
        raise InputError(f"{where}: must be a pair of numbers [x, y], got shape {v.shape}")
    if not np.isfinite(v).all():
        raise InputError(f"{where}: values must be finite, got {v.tolist()}")
    return v


def jump_times(push: Push) -> Array:
    """The times at which the push's segments end: the acceleration may jump there.

    **Arguments**

    - `push`: the `pushjax.Push`.

    **Returns** `(m,)` cumulative segment end times, s (`cumsum(push.durations)`);
    the simulator and observers make their solver steps land on them.
    """
    return jnp.cumsum(push.durations)


def finger_motion(push: Push, t: ScalarLike) -> tuple[Array, Array, Array]:
    r"""Finger position, velocity and acceleration at time `t` (world frame).

    **Arguments**

    - `push`: the `pushjax.Push`.
    - `t`: time, s (scalar; `jax.vmap` over times).

    **Returns** `(position, velocity, acceleration)`, each `(2,)`: cm, cm/s, cm/s².

    With segment `k` starting at $t_k$ and lasting $D_k$, and $\tau_k =
    \operatorname{clip}(t - t_k, 0, D_k)$:
    $v(t) = v_0 + \sum_k a_k\tau_k$,
    $p(t) = p_0 + v_0 t + \sum_k a_k\,(\tau_k^2/2 + D_k \max(t - t_k - D_k, 0))$.
    The acceleration is right-continuous: at a jump it is the new segment's.
    """
    t = jnp.asarray(t, dtype=float)
    ends = jump_times(push)
    # Not `ends - durations`: that rounds (0.2 + 0.4 - 0.4 != 0.2) and would break
    # right-continuity at the jumps.
    starts = jnp.concatenate([jnp.zeros((1,)), ends[:-1]])
    tau = jnp.clip(t - starts, 0.0, push.durations)
    after = jnp.maximum(t - ends, 0.0)
    vel = push.velocity + jnp.sum(push.accelerations * tau[:, None], axis=0)
    pos = (
        push.position
        + push.velocity * t
        + jnp.sum(push.accelerations * (0.5 * tau**2 + push.durations * after)[:, None], axis=0)
    )
    active = (t >= starts) & (t < ends)
    acc = jnp.sum(jnp.where(active[:, None], push.accelerations, 0.0), axis=0)
    return pos, vel, acc
