r"""The strain-gauge force sensor in the finger, and the contact angle it reads.

The paper's finger was a disk carrying strain gauges in two half bridges. They measure
the components of the contact force along the disk's own `x` and `y` axes, and the
contact angle is read off the direction of the force (Jia & Erdmann 1998, Section 6;
its static readings were within about 1° of the truth, with a standard deviation
under 0.5°).

**Model.** With $f$ the contact force *on the finger* in the world frame (dyn), the raw
reading of the two bridges is

$$\mathrm{raw} = \operatorname{diag}(k)\,R(\delta)^\top f + b + \varepsilon,$$

- $b$ `(2,)`: offsets of the two bridges (dyn);
- $k$ `(2,)`: their gains (dimensionless, nominally 1);
- $\delta$: the mounting rotation of the gauge axes. The finger never rotates, so the
  disk frame is the world frame turned by $\delta$ and $R(\delta)^\top f$ are the
  force's components along the gauge axes;
- $\varepsilon$: noise (added by the caller, e.g. `pushjax.synthetic_recording`).

The force on the finger is the reaction to the force on the object,
$f = -(f_n\,n + f_t\,T)$ with $n = (\cos\varphi, \sin\varphi)$, $T = Jn$ and
$\varphi = s/r$ (docs: Model, "Forces"; `Trajectory.f_n`, `Trajectory.f_t` are in dyn).

**Contact angle.** Undoing the sensor, $\hat f = R(\delta)\operatorname{diag}(k)^{-1}
(\mathrm{raw} - b)$, and the contact angle is the direction of $-\hat f$:
$\hat\varphi = \operatorname{atan2}(-\hat f_y, -\hat f_x)$. Since
$-f = |f|(\cos\beta\,n + \sin\beta\,T)$ with $\beta = \operatorname{atan2}(f_t, f_n)$,
the reading is $\varphi + \beta$: exactly the contact angle for frictionless contact,
and off by the friction angle $\beta$ (at most $\arctan\mu_c$) otherwise.

Every function here is pure and single-sample; `jax.vmap` it over samples.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax.numpy as jnp

from .._errors import InputError
from .._model._push import _vector
from .._model._system import PushSystem
from .._types import Array, ScalarLike, Vector2

__all__ = [
    "ForceSensor",
    "contact_angle",
    "finger_force",
    "sensor_force",
    "sensor_from_arrays",
    "sensor_reading",
]


class ForceSensor(eqx.Module):
    """Calibration parameters of the two-bridge force sensor (an immutable pytree).

    **Arguments**

    - `offset`: `b`, `(2,)` bridge offsets, dyn (default zero).
    - `rotation`: `δ`, mounting rotation of the gauge axes from the world axes, rad,
      counter-clockwise positive (default 0).
    - `gain`: `k`, `(2,)` bridge gains, > 0 (default 1).

    Validated here, outside `jit`; the fields are float64 arrays, so a `ForceSensor`
    can be traced, differentiated and vmapped. Inside traced code build one with
    `sensor_from_arrays`, which skips the checks.
    """

    offset: Array
    rotation: Array
    gain: Array

    def __init__(self, offset=(0.0, 0.0), rotation=0.0, gain=(1.0, 1.0)):
        b = _vector(offset, "sensor.offset")
        k = _vector(gain, "sensor.gain")
        if not (k > 0).all():
            raise InputError(f"sensor.gain: both gains must be > 0, got {k.tolist()}")
        try:
            delta = float(rotation)
        except (TypeError, ValueError):
            raise InputError(f"sensor.rotation: must be a number, got {rotation!r}") from None
        if not math.isfinite(delta):
            raise InputError(f"sensor.rotation: must be finite, got {delta}")
        self.offset = jnp.asarray(b)
        self.rotation = jnp.asarray(delta)
        self.gain = jnp.asarray(k)


def sensor_from_arrays(offset, rotation, gain) -> ForceSensor:
    """A `ForceSensor` holding the given (possibly traced) arrays, without validation.

    For use inside traced code (e.g. a calibration's parameters), where the
    constructor's checks cannot run.

    **Arguments**

    - `offset`: `(2,)` bridge offsets $b$, dyn.
    - `rotation`: mounting rotation $\\delta$, rad.
    - `gain`: `(2,)` bridge gains $k$ (dimensionless, > 0 is not checked).

    **Returns** the `ForceSensor` (float64 fields).
    """
    return eqx.tree_at(
        lambda sensor: (sensor.offset, sensor.rotation, sensor.gain),
        ForceSensor(),
        tuple(jnp.asarray(x, dtype=float) for x in (offset, rotation, gain)),
    )


def _rotation_matrix(angle) -> Array:
    c, s = jnp.cos(angle), jnp.sin(angle)
    return jnp.array([[c, -s], [s, c]])


def finger_force(system: PushSystem, s: ScalarLike, f_n: ScalarLike, f_t: ScalarLike) -> Vector2:
    r"""Contact force on the finger in the world frame, dyn: $f = -(f_n\,n + f_t\,T)$.

    **Arguments**

    - `system`: the `pushjax.PushSystem` (its finger radius $r$).
    - `s`: the finger arc length, cm ($\varphi = s/r$).
    - `f_n`, `f_t`: the contact force on the object along $n$ and $T$, dyn, as in
      `pushjax.Trajectory`.

    **Returns** `(2,)` the force on the finger, dyn, world frame.
    """
    phi = jnp.asarray(s, dtype=float) / system.finger_radius
    n = jnp.stack([jnp.cos(phi), jnp.sin(phi)])
    tangent = jnp.stack([-n[1], n[0]])
    return -(f_n * n + f_t * tangent)


def sensor_reading(sensor: ForceSensor, force: Vector2) -> Vector2:
    r"""Noise-free raw reading, dyn: $\operatorname{diag}(k)\,R(\delta)^\top f + b$.

    **Arguments**

    - `sensor`: the `ForceSensor` ($b$, $\delta$, $k$).
    - `force`: `(2,)` the contact force on the finger in the world frame, dyn (see
      `finger_force`).

    **Returns** `(2,)` the raw bridge readings, dyn.
    """
    body = _rotation_matrix(sensor.rotation).T @ jnp.asarray(force, dtype=float)
    return sensor.gain * body + sensor.offset


def sensor_force(sensor: ForceSensor, raw: Vector2) -> Vector2:
    r"""The world-frame force on the finger that a raw reading stands for, dyn.

    $\hat f = R(\delta)\operatorname{diag}(k)^{-1}(\mathrm{raw} - b)$, the inverse of
    `sensor_reading`.

    **Arguments**

    - `sensor`: the `ForceSensor`.
    - `raw`: `(2,)` raw bridge readings, dyn.

    **Returns** `(2,)` the force on the finger, dyn, world frame.
    """
    body = (jnp.asarray(raw, dtype=float) - sensor.offset) / sensor.gain
    return _rotation_matrix(sensor.rotation) @ body


def contact_angle(sensor: ForceSensor, raw: Vector2, reference: ScalarLike = 0.0) -> Array:
    r"""Contact angle $\hat\varphi$ (rad, world frame) read from a raw force reading.

    $\hat\varphi = \operatorname{atan2}(-\hat f_y, -\hat f_x)$ with $\hat f$ =
    `sensor_force(sensor, raw)`, the offset- and gain-corrected force on the finger in
    the world frame: the contact lies where the object pushes back from. The branch is
    the one within π of `reference` (rad), so a sequence stays continuous when each
    sample passes the previous estimate; the arc length is `finger_radius * angle`.
    For frictionless contact it is exactly `s / r`; with friction it is off by
    `atan2(f_t, f_n)` (module docstring).

    With no force ($\hat f = 0$) the direction is undefined: the angle is then
    `reference`, with zero derivatives.

    **Arguments**

    - `sensor`: the `ForceSensor`.
    - `raw`: `(2,)` raw bridge readings, dyn.
    - `reference`: an angle near the expected one, rad (default 0).

    **Returns** the contact angle, rad (a scalar).
    """
    f = sensor_force(sensor, raw)
    reference = jnp.asarray(reference, dtype=float)
    zero = jnp.sum(f**2) == 0.0
    # atan2(0, 0) has NaN derivatives: give the unselected branch a harmless direction.
    f_safe = jnp.where(zero, jnp.array([-1.0, 0.0]), f)
    raw_angle = jnp.arctan2(-f_safe[1], -f_safe[0])
    wrapped = reference + jnp.remainder(raw_angle - reference + jnp.pi, 2.0 * jnp.pi) - jnp.pi
    return jnp.where(zero, reference, wrapped)
