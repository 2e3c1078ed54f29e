r"""The contact-angle sensor: the finger reports the contact's polar angle, sampled.

The paper's tactile finger (Section 6) reads the contact as a polar angle $\varphi$ on
the disk at over 2000 Hz; after calibration, static readings had a mean within 1° of
the truth and a standard deviation under 0.5°. The model here:

$$\tilde\varphi_k = \varphi(t_k) + \varphi_{\text{off}} + \sigma\,\xi_k,\qquad
  t_k = k / f_s,\quad \xi_k \sim \mathcal N(0, 1)\ \text{i.i.d.},$$

and the observer receives $\tilde s_k = r\,\tilde\varphi_k$ (cm). Defaults: $f_s =$ 2000 Hz,
$\sigma = 0.5°$, offset $0°$ (the paper bounds it by 1°).

**Hold.** Between samples an observer sees the last sample: a zero-order hold,
$\tilde s(t) = \tilde s_k$ for $t_k \le t < t_{k+1}$ (right-continuous, as a
sample-and-hold converter). `held_sample` is exact at the sample times (it compares
against the very floats in `sample_times`), so an ODE solver told to step onto the
sample times (`jump_ts`) sees each value on its own interval.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._errors import InputError
from .._types import Array

__all__ = ["AngleSensor", "measure_angles", "sample_times"]


class AngleSensor(eqx.Module):
    """The sampled, noisy contact-angle sensor (immutable pytree).

    **Arguments**

    - `rate`: sampling rate `f_s` in Hz (default 2000).
    - `noise`: standard deviation σ of each reading, degrees (default 0.5).
    - `offset`: constant bias of the readings, degrees (default 0).

    Validated here, outside `jit` (`pushjax.InputError`). `sensor.num_samples(T)` is
    the number of samples in `[0, T]`.
    """

    noise: Array
    offset: Array
    rate: float = eqx.field(static=True)

    def __init__(self, rate=2000.0, noise=0.5, offset=0.0):
        rate = float(rate)
        if not (math.isfinite(rate) and rate > 0):
            raise InputError(f"sensor.rate: must be a finite number > 0 Hz, got {rate!r}")
        noise = float(noise)
        if not (math.isfinite(noise) and noise >= 0):
            raise InputError(f"sensor.noise: must be a finite number >= 0 degrees, got {noise!r}")
        offset = float(offset)
        if not math.isfinite(offset):
            raise InputError(f"sensor.offset: must be a finite number of degrees, got {offset!r}")
        self.rate = rate
        self.noise = jnp.asarray(noise)
        self.offset = jnp.asarray(offset)

    def num_samples(self, duration: float) -> int:
        """Samples in `[0, duration]`: `floor(duration · f_s) + 1` (t₀ = 0 included)."""
        return int(math.floor(float(duration) * self.rate + 1e-9)) + 1


def sample_times(sensor: AngleSensor, duration: float) -> Array:
    """The sample times `t_k = k / f_s`, `k = 0 … K`, in `[0, duration]` (s).

    **Arguments**

    - `sensor`: the `AngleSensor` (its `rate` $f_s$, Hz).
    - `duration`: the length of the recording, s (a Python number: the count is static).

    **Returns** `(K + 1,)` times, s, with $K = \\lfloor T f_s \\rfloor$; `t_0 = 0`.
    """
    k = np.arange(sensor.num_samples(duration), dtype=np.float64)
    return jnp.asarray(k / sensor.rate)


def measure_angles(sensor: AngleSensor, finger_radius, s_true, key) -> Array:
    r"""Readings $\tilde s_k = s_k + r\,(\varphi_{\text{off}} + \sigma\xi_k)$, cm.

    **Arguments**

    - `sensor`: the `AngleSensor` (noise σ and offset, degrees).
    - `finger_radius`: $r$, cm.
    - `s_true`: `(K,)` the true contact arc length at the sample times, cm.
    - `key`: a JAX PRNG key (one per trial: vmap over keys).

    **Returns** `(K,)` readings $\tilde s_k$, cm (angles are converted from degrees).
    """
    s_true = jnp.asarray(s_true, dtype=float)
    xi = jax.random.normal(key, s_true.shape, dtype=float)
    angle = jnp.deg2rad(sensor.offset + sensor.noise * xi)
    return s_true + finger_radius * angle
