r"""Synthetic pushes in the MIT Push dataset's format, with their truth.

`synthetic_mitpush` simulates a push with `pushjax.simulate` and records it as the
MIT Push dataset would (`pushjax.MITPush`): the probe path, the force-torque sensor's
wrench and the motion-capture pose of the object, each on its own clock, in SI units
and the robot's base frame, with the sensor's bias, noise and vibration, timing
jitter and motion-capture dropouts. The truth it returns lets a test or a benchmark
score what an estimator reads back from the file.

**Timeline** (push time $\tau$, s; $\tau = 0$ where the push starts):

- $\tau \in [-\text{rest\_before}, 0)$: finger and object at rest, the finger at
  `push.position`, the object at the pose of `state0`; the force is bias and noise.
- $\tau \in [0, \tau_e]$: the simulated push, $\tau_e$ its end (`duration`, or an
  event's time: the contact left the edge, separated, the object came to rest...).
  `pushjax.simulate` cannot start from complete rest (it would end at once as
  `at_rest`), so `push` should start at a small speed and ramp up from there.
- $\tau \in (\tau_e, \tau_e + \text{rest\_after}]$: the finger and the object hold
  their poses at $\tau_e$; the contact force is zero (bias and noise only).

The streams are sampled every $h$ = `duration / round(duration · rate)` (the nearest
period to `1 / rate` that puts every simulated sample on the grid), on
$\tau_k = k h$; the tip samples are jittered by up to `jitter` s (their positions are
exact at the jittered instants: the finger path is a closed form). A stream's stamp
is $t_\text{unix} = \text{start\_unix} + \text{rest\_before} + \tau + \Delta$ with
$\Delta = 0$ for the tip and `clock_offsets` for the wrench and the pose (the
convention of `pushjax.align_mitpush`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from .._errors import InputError
from .._model._push import Push, finger_motion
from .._model._system import PushSystem
from .._sensing._force_sensor import finger_force
from .._sensing._mitpush import MITPush, check_mitpush
from .._simulation._simulate import simulate
from .._simulation._trajectory import Outcome, Trajectory

__all__ = ["MITPushTruth", "synthetic_mitpush"]


@dataclass(frozen=True, eq=False)
class MITPushTruth:
    """The truth behind a `synthetic_mitpush` file (pushjax units: cm, s, dyn, rad).

    - `trajectory`: the simulated `pushjax.Trajectory` (push time, world frame).
    - `push`, `state0`, `u0`: the push, the initial state and its contact `u0` (cm).
    - `outcome`: how the simulated push ended (`pushjax.Outcome` label); `end_time`
      its end $\\tau_e$, s.
    - `t0_unix`: Unix time (tip clock) of the push's $\\tau = 0$.
    - `period`: the streams' sample period $h$, s.
    - `force_bias`: `(2,)` the wrench's bias, dyn (base frame); `oscillation_phase`
      the vibration's phase, rad.
    - `clock_offsets`: `(force, pose)` offsets of the wrench and pose clocks, s.
    - `dropouts`: the `(start, length)` pose dropouts, s of push time.
    - `frame`: `(x0, y0, yaw0)`, the pushjax world frame in the base frame (cm, rad).
    - `tip_time`, `force_time`, `pose_time`: push times of the samples written.
    - `tip`: `(N, 2)` true finger centre, cm, world frame.
    - `force`: `(M, 2)` true contact force on the finger, dyn, world frame (no bias,
      noise or vibration).
    - `pose`: `(K, 3)` true pose of the object's frame (the frame the polygon's
      vertices are given in), world frame: `x, y` cm and yaw rad (continuous).
    """

    trajectory: Trajectory
    push: Push
    state0: np.ndarray
    u0: float
    outcome: str
    end_time: float
    t0_unix: float
    period: float
    force_bias: np.ndarray
    oscillation_phase: float
    clock_offsets: tuple[float, float]
    dropouts: tuple[tuple[float, float], ...]
    frame: tuple[float, float, float]
    tip_time: np.ndarray
    force_time: np.ndarray
    pose_time: np.ndarray
    tip: np.ndarray
    force: np.ndarray
    pose: np.ndarray


def _finite(value, name: str, *, nonnegative=False, positive=False) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: must be a number, got {value!r}") from None
    if not math.isfinite(x) or (nonnegative and x < 0) or (positive and x <= 0):
        need = "> 0" if positive else ">= 0" if nonnegative else "finite"
        raise InputError(f"{name}: must be finite and {need}, got {value!r}")
    return x


def _pair(value, name: str, **kw) -> tuple[float, float]:
    try:
        a, b = value
    except (TypeError, ValueError):
        raise InputError(f"{name}: must be a pair of numbers, got {value!r}") from None
    return _finite(a, f"{name}[0]", **kw), _finite(b, f"{name}[1]", **kw)


def _rotation(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def synthetic_mitpush(
    system: PushSystem,
    push: Push,
    state0,
    duration: float,
    *,
    key,
    rate: float = 250.0,
    start_unix: float = 1.47e9,
    rest_before: float = 0.2,
    rest_after: float = 0.2,
    force_bias=(0.0, 0.0),
    force_noise: float = 0.0,
    oscillation=(0.0, 14.0),
    clock_offsets=(0.0, 0.0),
    jitter: float = 0.0,
    dropouts=(),
    pose_noise=(0.0, 0.0),
    tip_noise: float = 0.0,
    frame=(0.0, 0.0, 0.0),
    rtol: float = 1e-10,
    atol: float = 1e-10,
    source: str = "<synthetic mitpush>",
) -> tuple[MITPush, MITPushTruth]:
    r"""Simulate a push and record it as an MIT Push file would (see the module docs).

    **Arguments**

    - `system`, `push`, `state0`, `duration`: as for `pushjax.simulate` (cm, s). A
      finite `system.contact_mu` (e.g. 0.2) lets the contact slide and stick.
    - `key`: a `jax.random` key for the noise, jitter and vibration phase.
    - `rate`: the sample rate of each stream, Hz (see the module docs for the exact
      period).
    - `start_unix`: Unix time of the recording's start; the push starts at
      `start_unix + rest_before` on the tip clock.
    - `rest_before`, `rest_after`: still time before the push and after its end, s.
    - `force_bias`: `(2,)` constant bias of the wrench's force, dyn (base frame).
    - `force_noise`: standard deviation of the force noise per component, dyn.
    - `oscillation`: `(amplitude, frequency)`: the contact force is scaled by
      $1 + A\sin(2\pi f\tau + \phi)$ (the arm's vibration), $\phi$ random; Hz.
    - `clock_offsets`: `(force, pose)` offsets of the wrench and pose clocks from the
      tip clock, s.
    - `jitter`: the tip samples' times are $kh + U(-j, j)$, $j$ = `jitter` < h/2, s.
    - `dropouts`: `(start, length)` pairs, s of push time: pose samples inside
      `[start, start + length)` are left out.
    - `pose_noise`: `(cm, rad)` standard deviations of the pose's position and yaw.
    - `tip_noise`: standard deviation of the tip position per coordinate, cm.
    - `frame`: `(x0, y0, yaw0)`: the pushjax world frame in the robot's base frame
      (cm, rad); a world point $p$ is at $(x_0, y_0) + R(\text{yaw}_0)\,p$ there.
    - `rtol`, `atol`: the simulation's tolerances.
    - `source`: the `MITPush`'s source name.

    **Returns** `(mitpush, truth)`: the `pushjax.MITPush` (SI units, base frame,
    Unix s) and the `MITPushTruth`. The wrench is the force the object exerts on the
    probe, `pushjax.finger_force` (N); its moment is about the probe centre,
    $M_z = r\,n \times f$ (N·m, no noise). The pose is the object frame's origin,
    $p_c - R(\theta)\,o$ with $o$ = `system.polygon.origin`. Raises
    `pushjax.InputError` for a bad argument.
    """
    duration = _finite(duration, "duration", positive=True)
    rate = _finite(rate, "rate", positive=True)
    start_unix = _finite(start_unix, "start_unix")
    rest_before = _finite(rest_before, "rest_before", nonnegative=True)
    rest_after = _finite(rest_after, "rest_after", nonnegative=True)
    bias = np.array(_pair(force_bias, "force_bias"))
    force_noise = _finite(force_noise, "force_noise", nonnegative=True)
    amplitude, frequency = _pair(oscillation, "oscillation", nonnegative=True)
    offsets = _pair(clock_offsets, "clock_offsets")
    jitter = _finite(jitter, "jitter", nonnegative=True)
    position_noise, yaw_noise = _pair(pose_noise, "pose_noise", nonnegative=True)
    tip_noise = _finite(tip_noise, "tip_noise", nonnegative=True)
    try:
        x0, y0, yaw0 = (float(v) for v in frame)
    except (TypeError, ValueError):
        raise InputError(f"frame: must be (x0, y0, yaw0), got {frame!r}") from None
    if not all(math.isfinite(v) for v in (x0, y0, yaw0)):
        raise InputError(f"frame: must be finite, got {frame!r}")
    gaps = tuple(_pair(d, f"dropouts[{i}]") for i, d in enumerate(dropouts))
    state0 = np.asarray(state0, dtype=np.float64)
    if state0.shape != (4,) or not np.isfinite(state0).all():
        raise InputError(f"state0: must be 4 finite numbers (s, u, omega, v_T), got {state0}")
    num = int(round(duration * rate)) + 1
    if num < 2:
        raise InputError(f"rate: {rate} Hz gives fewer than 2 samples in {duration} s")
    h = duration / (num - 1)
    if jitter >= 0.5 * h:
        raise InputError(f"jitter: must be < half the sample period ({0.5 * h:.4g} s)")

    traj = simulate(system, push, state0, duration, num_samples=num, rtol=rtol, atol=atol)
    end_time = float(traj.end_time)
    # Grid indices: before the push, the push, and the rest after its end.
    k = np.arange(-int(round(rest_before / h)), int(math.floor((end_time + rest_after) / h)) + 1)
    tau = k * h
    index = np.clip(k, 0, num - 1)  # samples past the end hold the final values
    keys = jax.random.split(key, 6)

    # Object pose: the frame origin p_c - R(theta) o, world frame.
    centroid = np.stack([np.asarray(traj.x), np.asarray(traj.y)], axis=1)[index]
    theta = np.asarray(traj.theta)[index]
    origin = np.asarray(system.polygon.origin)
    cos, sin = np.cos(theta), np.sin(theta)
    frame_origin = centroid - np.stack(
        [cos * origin[0] - sin * origin[1], sin * origin[0] + cos * origin[1]], axis=1
    )
    pose_world = np.concatenate([frame_origin, theta[:, None]], axis=1)

    # Contact force on the finger (dyn, world), zero at rest before and after the push.
    on_finger = np.asarray(
        jax.vmap(finger_force, in_axes=(None, 0, 0, 0))(system, traj.s, traj.f_n, traj.f_t)
    )[index]
    pushing = (k >= 0) & (tau <= end_time + 1e-9 * h)
    on_finger = np.where(pushing[:, None], on_finger, 0.0)
    phi = np.asarray(traj.s)[index] / float(system.finger_radius)
    normal = np.stack([np.cos(phi), np.sin(phi)], axis=1)
    radius_m = float(system.finger_radius) / 100.0
    moment = radius_m * (normal[:, 0] * on_finger[:, 1] - normal[:, 1] * on_finger[:, 0]) / 1e5

    # Tip: exact finger positions at jittered instants.
    tip_tau = tau + jitter * np.asarray(jax.random.uniform(keys[0], tau.shape, minval=-1, maxval=1))
    tip_world = np.asarray(
        jax.vmap(finger_motion, in_axes=(None, 0))(push, jnp.clip(tip_tau, 0.0, end_time))[0]
    )

    # To the base frame, with the sensors' errors.
    rot = _rotation(yaw0)
    shift = np.array([x0, y0])
    tip_base = shift + (tip_world + tip_noise * _normal(keys[1], tip_world.shape)) @ rot.T
    phase = float(jax.random.uniform(keys[2], (), minval=0.0, maxval=2 * math.pi))
    vibration = 1.0 + amplitude * np.sin(2 * math.pi * frequency * tau + phase)
    force_base = (
        (on_finger @ rot.T) * vibration[:, None]
        + force_noise * _normal(keys[3], on_finger.shape)
        + bias
    )
    pose_base = np.concatenate(
        [
            shift + (pose_world[:, :2] + position_noise * _normal(keys[4], (tau.size, 2))) @ rot.T,
            (pose_world[:, 2] + yaw0 + yaw_noise * _normal(keys[5], (tau.size,)))[:, None],
        ],
        axis=1,
    )
    yaw_wrapped = np.arctan2(np.sin(pose_base[:, 2]), np.cos(pose_base[:, 2]))
    keep = np.ones(tau.size, dtype=bool)
    for start, length in gaps:
        keep &= ~((tau >= start) & (tau < start + length))

    t0_unix = start_unix + rest_before
    tip_rows = np.column_stack([t0_unix + tip_tau, tip_base / 100.0, np.zeros(tau.size)])
    wrench_rows = np.column_stack(
        [t0_unix + tau + offsets[0], force_base / 1e5, moment * vibration]
    )
    pose_rows = np.column_stack(
        [t0_unix + tau + offsets[1], pose_base[:, :2] / 100.0, yaw_wrapped]
    )[keep]
    recording = check_mitpush(tip_rows, wrench_rows, pose_rows, source)
    truth = MITPushTruth(
        trajectory=traj,
        push=push,
        state0=state0,
        u0=float(state0[1]),
        outcome=Outcome(int(traj.outcome)).label,
        end_time=end_time,
        t0_unix=t0_unix,
        period=h,
        force_bias=bias,
        oscillation_phase=phase,
        clock_offsets=offsets,
        dropouts=gaps,
        frame=(x0, y0, yaw0),
        tip_time=tip_tau,
        force_time=tau,
        pose_time=tau[keep],
        tip=tip_world,
        force=on_finger,
        pose=pose_world[keep],
    )
    return recording, truth


def _normal(key, shape) -> np.ndarray:
    return np.asarray(jax.random.normal(key, shape, dtype=jnp.float64))
