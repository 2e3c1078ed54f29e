r"""Calibration of the force sensor from ordinary pushes, through the simulation.

The paper calibrated its sensor on a rig of known static contacts. Here the sensor
parameters are estimated from recorded pushes of a known object instead, by output
error through the differentiable simulation.

**Problem.** Recordings $j = 1..R$ of a known object (scenario: polygon, mass,
friction, finger radius) give raw readings $y_{ji}$ at times $t_i$ and the finger path.
The push is inferred from the path (`pushjax.push_from_positions`); the initial
contact normal is the scenario's `[initial] normal_angle`, the object starts moving
with the finger at the scenario's `omega`, and each recording's initial contact
$u_{0j}$ is unknown. The model reading is
$m_{ji} = \operatorname{diag}(k)\,R(\delta)^\top f_{ji}(u_{0j}) + b$ with $f$ the
simulated force on the finger (`pushjax.sensor_reading`; zero after a simulated push
ends early, which penalises contacts that would lose the edge). The estimate minimises

$$L = \tfrac12 \sum_{j,i} \lVert m_{ji} - y_{ji} \rVert^2 / F^2$$

over $(b, \delta, [k])$, shared, and $u_{01..0R}$. Raw-reading residuals (not angles)
make this the maximum-likelihood estimate for white Gaussian bridge noise, and they
keep the force magnitude, without which $b$ along the force and $k$ are not
identifiable. $F$ is the median $|y|$, so residuals are O(1).

**Parameters** (scaled to O(1)): $b/F$; $\delta$ (rad); $k - 1$; and
$u_{0j} = \bar u + 0.999\,\ell \tanh\vartheta_j$ ($\bar u$, $\ell$ the edge's middle and
half length), which keeps every contact inside the edge.

**Gradients.** Only $u_{0j}$ enters the simulation, so one forward-mode tangent per
recording (`jax.jvp` through `pushjax.simulate` with `diffrax.ForwardMode()`) gives
$\partial f_{ji}/\partial u_{0j}$; the sensor part is differentiated with `jax.jacfwd`.
Together they are the exact Jacobian $J$ of the residuals, hence $\nabla L = J^\top r$.

**Minimiser.** `levenberg_marquardt`, an optax `GradientTransformationExtraArgs`
taking the Gauss–Newton curvature $J^\top J$: each update solves
$(J^\top J + \lambda\,\operatorname{diag} J^\top J)\,\Delta = -J^\top r$ from the
best point so far (with a floor on the diagonal), shrinking $\lambda$ after a decrease
and growing it after an increase (Levenberg 1944, Marquardt 1963). The step is the one
the Newton estimator takes (`pushjax._estimators._least_squares`), with its constants.
Any optax optimiser can be passed instead,
but first-order ones need hundreds of simulations where this needs about ten.
Initial contacts come from a grid over the edge (the best of `grid` per recording).

**Standard errors** from the Gauss–Newton curvature at the optimum:
$\operatorname{cov} = \hat\sigma^2 (J^\top J)^{-1}$ with
$\hat\sigma^2 = \sum r^2 / (n - p)$, mapped to physical units.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from .._errors import InputError
from .._estimators._least_squares import MAX_DAMPING
from .._model._push import Push, finger_motion
from .._model._system import PushSystem
from .._sensing._finger_path import canonical_push, pad_push, push_from_positions
from .._sensing._force_sensor import ForceSensor, finger_force, sensor_from_arrays, sensor_reading
from .._sensing._recording import Recording, RecordingError, check_recording
from .._simulation._simulate import Outcome, simulate
from .._types import Array
from ._levenberg_marquardt import LevenbergMarquardtState, levenberg_marquardt

__all__ = [
    "CALIBRATION_PARAMETERS",
    "CalibrationResult",
    "calibrate",
    "synthetic_recording",
]

#: Sensor parameters `calibrate` can fit, in the order of the parameter vector.
CALIBRATION_PARAMETERS = ("offset", "rotation", "gain")

#: A recording whose `|raw|` stays below this fraction of the force a push needs
#: (`mass · (μ g + max |a_F|)`) for 95% of its samples is one where the finger never
#: touches the object.
TOUCH_FRACTION = 0.1

_SEGMENT_MULTIPLE = 4  # pushes are padded to a multiple of this many segments
_CONTACT_MARGIN = 0.999  # u0 stays inside this fraction of the edge


# --------------------------------------------------------------------------------------
# The model: simulated finger force and its derivative in u0, for a batch of pushes.


class _ModelForces(NamedTuple):
    force: Array  # (B, N, 2) force on the finger, world frame, dyn (0 after an early end)
    tangent: Array  # (B, N, 2) its derivative in u0, dyn/cm
    outcome: Array  # (B,) `Outcome`
    end_time: Array  # (B,)
    state: Array  # (B, N, 4) simulated state (s, u, omega, v_T)


@eqx.filter_jit
def _model_forces(
    system: PushSystem,
    pushes: Push,
    heads: Array,
    contacts: Array,
    durations: Array,
    num_samples: int,
    rtol: float,
    atol: float,
) -> _ModelForces:
    """Finger force and `∂/∂u0` for a batch (leading axis) of pushes, in one jit.

    `heads` `(B, 3)` holds `(s0, omega0, v_T0)` of each initial state; `contacts` `(B,)`
    the `u0`. The derivative is one forward-mode tangent through diffrax.
    """

    def one(push, head, u0, duration):
        def forces(u):
            state0 = jnp.stack([head[0], u, head[1], head[2]])
            traj = simulate(
                system,
                push,
                state0,
                duration,
                num_samples=num_samples,
                rtol=rtol,
                atol=atol,
                adjoint=diffrax.ForwardMode(),
            )
            f = jax.vmap(finger_force, in_axes=(None, 0, 0, 0))(system, traj.s, traj.f_n, traj.f_t)
            # After an early end the model has no contact: zero force. The extra
            # sample at `end_time` is not on the recording's grid, so it gets zero too.
            keep = traj.valid & ((traj.t < traj.end_time) | (traj.outcome == Outcome.COMPLETED))
            f = jnp.where(keep[:, None], f, 0.0)
            state = jnp.stack([traj.s, traj.u, traj.omega, traj.v_T], axis=-1)
            return f, (traj.outcome, traj.end_time, state)

        f, df, aux = jax.jvp(forces, (u0,), (jnp.ones_like(u0),), has_aux=True)
        return _ModelForces(f, df, *aux)

    return jax.vmap(one)(pushes, heads, contacts, durations)


@dataclass(frozen=True)
class _Item:
    """One push to simulate: padded push, `(s0, omega0, v_T0)`, duration, samples."""

    push: Push
    head: np.ndarray
    duration: float
    num_samples: int


def _default_batch_size(count: int) -> int:
    # On CPU a vmapped batch is no faster than a loop (measured: 20 pushes of 3001
    # samples, 15 s vmapped vs 17 s looped), and every new batch size recompiles
    # (~2 min); on an accelerator batching is what makes it fast.
    return 1 if jax.default_backend() == "cpu" else count


def _simulate_items(
    system: PushSystem,
    items: Sequence[_Item],
    contacts: np.ndarray,
    batch_size: int | None,
    rtol: float,
    atol: float,
) -> list[_ModelForces]:
    """`_model_forces` for each item, in batches of equal sample count; NumPy results."""
    out: list[_ModelForces | None] = [None] * len(items)
    by_samples: dict[int, list[int]] = {}
    for i, item in enumerate(items):
        by_samples.setdefault(item.num_samples, []).append(i)
    for num_samples, idx in by_samples.items():
        size = batch_size or _default_batch_size(len(idx))
        for start in range(0, len(idx), size):
            chunk = idx[start : start + size]
            padded = chunk + [chunk[-1]] * (size - len(chunk))  # repeat: same shapes
            pushes = jax.tree.map(lambda *xs: jnp.stack(xs), *[items[i].push for i in padded])
            res = _model_forces(
                system,
                pushes,
                jnp.asarray(np.stack([items[i].head for i in padded])),
                jnp.asarray(np.asarray(contacts, dtype=float)[padded]),
                jnp.asarray([items[i].duration for i in padded]),
                num_samples,
                rtol,
                atol,
            )
            res = jax.tree.map(np.asarray, res)
            for k, i in enumerate(chunk):
                out[i] = jax.tree.map(lambda x, k=k: x[k], res)
    return out  # type: ignore[return-value]


def _initial_head(system: PushSystem, push: Push, normal_angle: float, omega: float):
    """`(s0, omega0, v_T0)`: contact normal at `normal_angle`, moving with the finger.

    With $v = v_F + \\omega(dT - u n)$ (`pushjax.initial_state`'s default),
    $v_T = v_F\\cdot T + d\\omega$ does not depend on $u_0$.
    """
    r, d = float(system.finger_radius), float(system.d)
    tangent = np.array([-math.sin(normal_angle), math.cos(normal_angle)])
    v_T = float(np.asarray(push.velocity) @ tangent) + d * omega
    return np.array([r * normal_angle, omega, v_T])


def _segment_count(pushes: Sequence[Push]) -> int:
    m = max(int(p.durations.shape[0]) for p in pushes)
    return _SEGMENT_MULTIPLE * math.ceil(m / _SEGMENT_MULTIPLE)


# --------------------------------------------------------------------------------------
# Synthetic recordings.


def synthetic_recording(
    system: PushSystem,
    push: Push,
    state0,
    duration: float,
    sensor: ForceSensor,
    noise: float,
    key,
    *,
    rate: float = 2000.0,
    rtol: float = 1e-10,
    atol: float = 1e-10,
) -> Recording:
    """Simulate a recording: finger path and noisy raw readings of one push.

    Samples at `rate` Hz on `[0, duration]` (`round(duration · rate) + 1` samples).
    The readings are `sensor_reading(sensor, f) + noise · ε` with `ε` standard normal
    from `jax.random.normal(key, (N, 2))` and `f` the simulated force on the finger.
    `state0 = (s, u, omega, v_T)` is `pushjax.initial_state`'s; the push is used in the
    form `push_from_positions` infers back from the path (`canonical_push`).

    Raises `ValueError` if the simulated push ends early (the contact leaves the
    edge, separates, ...): a recording must keep contact for the whole push.
    """
    if not (math.isfinite(noise) and noise >= 0):
        raise InputError(f"noise: must be finite and >= 0 dyn, got {noise}")
    if not (math.isfinite(rate) and rate > 0):
        raise InputError(f"rate: must be finite and > 0 Hz, got {rate}")
    num_samples = int(round(duration * rate)) + 1
    if num_samples < 2:
        raise InputError(f"rate: {rate} Hz gives fewer than 2 samples in {duration} s")
    t = np.asarray(jnp.linspace(0.0, duration, num_samples))
    push = canonical_push(push, t)
    push = pad_push(push, _segment_count([push]))
    state0 = np.asarray(state0, dtype=float)
    item = _Item(push, state0[[0, 2, 3]], float(duration), num_samples)
    (res,) = _simulate_items(system, [item], np.array([state0[1]]), 1, rtol, atol)
    if int(res.outcome) != Outcome.COMPLETED:
        raise InputError(
            f"the simulated push ended early ({Outcome(int(res.outcome)).label} at t = "
            f"{float(res.end_time):.4g} s); a recording must keep contact for the whole "
            "push: shorten the push or change the initial contact"
        )
    raw = jax.vmap(sensor_reading, in_axes=(None, 0))(sensor, jnp.asarray(res.force))
    raw = np.asarray(raw) + noise * np.asarray(jax.random.normal(key, (num_samples, 2)))
    finger = np.asarray(jax.vmap(finger_motion, in_axes=(None, 0))(push, jnp.asarray(t))[0])
    return check_recording(t, finger, raw, "<synthetic>")


# --------------------------------------------------------------------------------------
# The calibration problem.


class CalibrationResult(NamedTuple):
    r"""What `calibrate` returns (NumPy values, physical units).

    - `sensor`: the estimated `ForceSensor` (parameters not fitted keep their initial
      values).
    - `stderr`: standard errors of the fitted parameters: `"offset"` `(2,)` dyn,
      `"rotation"` rad, `"gain"` `(2,)`, `"contacts"` `(R,)` cm (`None` if not fitted).
    - `contacts`: `(R,)` estimated initial contacts `u0`, cm.
    - `loss`: mean squared residual per reading component at the optimum, dyn².
    - `initial_loss`: the same at the start (initial sensor, grid-initialised `u0`).
    - `noise`: residual standard deviation $\hat\sigma$, dyn (degrees of freedom
      corrected).
    - `iterations`: optimiser updates; `evaluations`: simulations of the whole set.
    - `converged`: whether a convergence test (not the iteration limit) stopped it.
    - `fit`: the names of the fitted sensor parameters.
    - `outcomes`: per recording, how its simulated push ended at the optimum.
    - `residuals`, `initial_residuals`: per recording `(N, 2)` model minus raw, dyn.
    - `covariance`: covariance of the scaled parameter vector (fitted sensor
      parameters, then one per recording).
    """

    sensor: ForceSensor
    stderr: dict
    contacts: np.ndarray
    loss: float
    initial_loss: float
    noise: float
    iterations: int
    evaluations: int
    converged: bool
    fit: tuple[str, ...]
    outcomes: list[str]
    residuals: list[np.ndarray]
    initial_residuals: list[np.ndarray]
    covariance: np.ndarray


@jax.jit
def _readings_and_jacobian(sensor_vector, force, tangent):
    """Model readings `(N, 2)`, their Jacobian in `(b, δ, k)` `(N, 2, 5)` and in `u0`."""

    def read(vector, du):
        sensor = sensor_from_arrays(vector[:2], vector[2], vector[3:])
        return jax.vmap(sensor_reading, in_axes=(None, 0))(sensor, force + du * tangent)

    zero = jnp.zeros(())
    return read(sensor_vector, zero), *jax.jacfwd(read, argnums=(0, 1))(sensor_vector, zero)


class _Problem:
    """The prepared calibration problem: pushes, readings and the parameter map."""

    def __init__(self, system, recordings, normal_angle, omega, fit, initial, tolerance):
        self.system = system
        self.recordings = list(recordings)
        pushes = []
        for rec in self.recordings:
            push, _ = push_from_positions(rec.t, rec.finger, tolerance=tolerance, source=rec.source)
            _check_touches(system, push, rec)
            pushes.append(push)
        m = _segment_count(pushes)
        self.items = [
            _Item(
                pad_push(push, m),
                _initial_head(system, push, normal_angle, omega),
                rec.duration,
                rec.num_samples,
            )
            for push, rec in zip(pushes, self.recordings, strict=True)
        ]
        self.raw = [rec.raw for rec in self.recordings]
        self.force_scale = float(np.median(np.linalg.norm(np.concatenate(self.raw), axis=1)))
        if not self.force_scale > 0:
            raise RecordingError("recordings: every raw reading is zero")
        self.initial = np.concatenate(
            [np.asarray(initial.offset), [float(initial.rotation)], np.asarray(initial.gain)]
        )
        # Positions of the fitted sensor parameters in (bx, by, δ, kx, ky), and the
        # physical change per unit of the scaled parameter.
        self.fit = tuple(name for name in CALIBRATION_PARAMETERS if name in fit)
        index = {"offset": [0, 1], "rotation": [2], "gain": [3, 4]}
        scale = {"offset": [self.force_scale] * 2, "rotation": [1.0], "gain": [1.0, 1.0]}
        self.sensor_index = np.array([i for name in self.fit for i in index[name]], dtype=int)
        self.sensor_scale = np.array([s for name in self.fit for s in scale[name]])
        self.u_mid = 0.5 * float(system.u_lo + system.u_hi)
        self.u_half = _CONTACT_MARGIN * 0.5 * float(system.u_hi - system.u_lo)
        self.num_sensor = self.sensor_index.size
        self.num_residuals = sum(2 * rec.num_samples for rec in self.recordings)

    # Parameter map: theta = (scaled sensor parameters, tanh-scaled contacts).
    def sensor_vector(self, theta):
        vector = self.initial.copy()
        vector[self.sensor_index] += self.sensor_scale * theta[: self.num_sensor]
        return vector

    def contacts(self, theta):
        return self.u_mid + self.u_half * np.tanh(theta[self.num_sensor :])

    def contact_parameters(self, contacts):
        x = (np.asarray(contacts, dtype=float) - self.u_mid) / self.u_half
        return np.arctanh(np.clip(x, -1 + 1e-12, 1 - 1e-12))

    def evaluate(self, theta, batch_size, rtol, atol, jacobian=True):
        """Residuals (scaled), and optionally `J`, `Jᵀr`, `JᵀJ`, at `theta`."""
        theta = np.asarray(theta, dtype=float)
        contacts = self.contacts(theta)
        model = _simulate_items(self.system, self.items, contacts, batch_size, rtol, atol)
        vector = jnp.asarray(self.sensor_vector(theta))
        du = self.u_half * (1.0 - np.tanh(theta[self.num_sensor :]) ** 2)
        residuals, grad = [], np.zeros(theta.size)
        curvature = np.zeros((theta.size, theta.size))
        for j, (res, raw) in enumerate(zip(model, self.raw, strict=True)):
            reading, d_sensor, d_contact = jax.tree.map(
                np.asarray, _readings_and_jacobian(vector, res.force, res.tangent)
            )
            r = ((reading - raw) / self.force_scale).reshape(-1)
            residuals.append(r)
            if not jacobian:
                continue
            cols = [
                d_sensor.reshape(-1, 5)[:, self.sensor_index] * self.sensor_scale,
                (d_contact.reshape(-1) * du[j])[:, None],
            ]
            jac = np.concatenate(cols, axis=1) / self.force_scale
            idx = np.concatenate([np.arange(self.num_sensor), [self.num_sensor + j]])
            grad[idx] += jac.T @ r
            curvature[np.ix_(idx, idx)] += jac.T @ jac
        outcomes = [Outcome(int(res.outcome)).label for res in model]
        return residuals, grad, curvature, outcomes

    def loss(self, residuals) -> float:
        return 0.5 * float(sum(r @ r for r in residuals))


def _check_touches(system: PushSystem, push: Push, rec: Recording) -> None:
    """Raise if the readings stay far below the force any push of this object needs."""
    a_max = float(np.max(np.linalg.norm(np.asarray(push.accelerations), axis=1), initial=0.0))
    needed = float(system.mass) * (float(system.support_mu) * float(system.gravity) + a_max)
    level = float(np.quantile(np.linalg.norm(rec.raw, axis=1), 0.95))
    if needed > 0 and level < TOUCH_FRACTION * needed:
        raise RecordingError(
            f"{rec.source}: the finger never touches the object: |raw| stays below "
            f"{level:.4g} dyn, under {TOUCH_FRACTION:.0%} of the {needed:.4g} dyn "
            "(mass · (μ g + |a_F|)) that pushing it takes"
        )


def calibrate(
    system: PushSystem,
    recordings: Sequence[Recording],
    *,
    normal_angle: float,
    omega: float = 0.0,
    fit: Sequence[str] = ("offset", "rotation"),
    initial: ForceSensor | None = None,
    initial_contacts=None,
    grid: int = 5,
    optimizer: optax.GradientTransformation | None = None,
    max_iterations: int = 40,
    tolerance: float = 1e-10,
    path_tolerance: float = 1e-6,
    batch_size: int | None = None,
    rtol: float = 1e-10,
    atol: float = 1e-10,
) -> CalibrationResult:
    """Estimate the force sensor's offset, rotation and (optionally) gain from pushes.

    **Arguments**

    - `system`: the known object, friction and finger (from the scenario).
    - `recordings`: `Recording`s of pushes of that object (`pushjax.read_recording`).
    - `normal_angle`: initial direction of the contact normal `n`, rad (the
      scenario's `[initial] normal_angle`), the same for every recording.
    - `omega`: initial angular velocity, rad/s; the object starts moving with the finger.
    - `fit`: which of `CALIBRATION_PARAMETERS` to estimate; the others stay at
      `initial`'s values (default `ForceSensor()`: no offset, no rotation, unit gain).
    - `initial_contacts`: `(R,)` starting `u0`; by default the best of `grid` points
      spread over the edge, per recording.
    - `optimizer`: an optax transformation on the flat parameter vector (default
      `levenberg_marquardt()`); it gets `value` and `curvature` as extra arguments.
    - `max_iterations`, `tolerance`: stop after this many updates, or once an accepted
      update lowers the loss by less than `tolerance` (relative), or once the loss is
      at round-off (`ROUND_OFF_LOSS` of the starting loss: an exact fit), or (the
      default optimiser) once the damping is at its cap and a step still does not
      lower it.
    - `path_tolerance`: for `push_from_positions`, cm.
    - `batch_size`: pushes simulated per vmapped call (default 1 on CPU, all on an
      accelerator).
    - `rtol`, `atol`: simulation tolerances.

    Raises `RecordingError` for a recording that cannot be used (a finger path that is
    no piecewise-constant-acceleration push, or a finger that never touches). The
    method is in the module docstring. Returns a `CalibrationResult`.

    The steps: check the arguments, build the problem (`_Problem`), find the initial
    contacts (`_initial_parameters`), minimise (`_minimise`), then the standard errors
    and the result (`_result`).
    """
    recordings, fit = _checked_arguments(recordings, fit, grid)
    initial = ForceSensor() if initial is None else initial
    problem = _Problem(
        system, recordings, float(normal_angle), float(omega), fit, initial, path_tolerance
    )
    settings = _Settings(batch_size, rtol, atol)
    theta = _initial_parameters(problem, initial_contacts, grid, settings)
    optimizer = levenberg_marquardt() if optimizer is None else optimizer
    found = _minimise(problem, theta, optimizer, max_iterations, tolerance, settings)
    return _result(problem, found)


class _Settings(NamedTuple):
    """How each evaluation simulates: pushes per vmapped call, simulation tolerances."""

    batch_size: int | None
    rtol: float
    atol: float


def _checked_arguments(recordings, fit, grid: int) -> tuple[list[Recording], tuple[str, ...]]:
    """The recordings as a list and `fit` as a tuple; `ValueError` for bad ones."""
    recordings = list(recordings)
    if not recordings:
        raise InputError("calibrate: no recordings")
    fit = tuple(fit)
    unknown = [name for name in fit if name not in CALIBRATION_PARAMETERS]
    if unknown or not fit:
        raise InputError(
            f"fit: must name some of {', '.join(CALIBRATION_PARAMETERS)}, got "
            f"{', '.join(fit) or 'nothing'}"
        )
    if grid < 1:
        raise InputError(f"grid: must be >= 1, got {grid}")
    return recordings, fit


def _initial_parameters(problem: _Problem, initial_contacts, grid: int, settings: _Settings):
    """The starting parameter vector: the initial sensor, and a `u0` per recording.

    The contacts are `initial_contacts`, or the best of `grid` points spread over the
    edge (by each recording's own squared residual, with the initial sensor).
    """
    ns, nr = problem.num_sensor, len(problem.recordings)
    theta = np.zeros(ns + nr)
    if initial_contacts is None:
        lo, hi = float(problem.system.u_lo), float(problem.system.u_hi)
        candidates = lo + (hi - lo) * (np.arange(grid) + 0.5) / grid
        best = np.full(nr, np.inf)
        contacts = np.full(nr, candidates[0])
        for u in candidates:
            theta[ns:] = problem.contact_parameters(np.full(nr, u))
            residuals, *_ = problem.evaluate(theta, *settings, jacobian=False)
            for j, r in enumerate(residuals):
                if r @ r < best[j]:
                    best[j], contacts[j] = r @ r, u
    else:
        contacts = np.asarray(initial_contacts, dtype=float)
        if contacts.shape != (nr,):
            raise InputError(f"initial_contacts: must have shape ({nr},), got {contacts.shape}")
    theta[ns:] = problem.contact_parameters(contacts)
    return theta


class _Minimum(NamedTuple):
    """What `_minimise` found: the best point and how the search went."""

    theta: np.ndarray  # the scaled parameter vector
    value: float  # the loss ½ Σ r² (scaled residuals)
    curvature: np.ndarray  # JᵀJ there
    residuals: list  # per recording, scaled
    outcomes: list  # per recording, how the simulated push ended
    initial_residuals: list  # at the starting point
    iterations: int
    evaluations: int
    converged: bool


#: The loss, relative to the starting loss, below which a fit is exact to round-off:
#: the misfit's RMS is 1e3 ε of its starting size. On noise-free recordings the
#: loss falls from O(1) to ~1e-27 and then only wanders at that floor, so the relative
#: decrease test alone may never fire; noisy data never get near it.
ROUND_OFF_LOSS = (1e3 * float(np.finfo(float).eps)) ** 2


def _minimise(
    problem: _Problem,
    theta: np.ndarray,
    optimizer: optax.GradientTransformation,
    max_iterations: int,
    tolerance: float,
    settings: _Settings,
) -> _Minimum:
    """Run `optimizer` from `theta`, keeping the best point evaluated.

    Stops once an accepted update lowers the loss by less than `tolerance` (relative),
    once the loss is at round-off (`ROUND_OFF_LOSS` times the starting loss: an exact
    fit, where further steps only trade round-off), after `max_iterations` updates,
    or (Levenberg–Marquardt) when the damping has reached its cap and the last step
    still did not lower the loss. All but the iteration limit are convergence.
    """
    if not isinstance(optimizer, optax.GradientTransformationExtraArgs):
        optimizer = optax.with_extra_args_support(optimizer)
    state = optimizer.init(jnp.asarray(theta))
    best = None
    initial_residuals = None
    converged = False
    evaluations = 0
    iterations = 0
    while True:
        residuals, grad, curvature, outcomes = problem.evaluate(theta, *settings)
        evaluations += 1
        value = problem.loss(residuals)
        if initial_residuals is None:
            initial_residuals, initial_value = residuals, value
        improved = best is None or value <= best[1]
        if improved:
            previous = None if best is None else best[1]
            best = (theta.copy(), value, curvature, residuals, outcomes)
            if previous is not None and previous - value <= tolerance * previous:
                converged = True
                break
            if value <= ROUND_OFF_LOSS * initial_value:
                converged = True
                break
        if iterations >= max_iterations:
            break
        if (
            isinstance(state, LevenbergMarquardtState)
            and float(state.damping) >= MAX_DAMPING
            and not improved
        ):
            converged = True  # no step from the best point lowers the loss any more
            break
        updates, state = optimizer.update(
            jnp.asarray(grad),
            state,
            jnp.asarray(theta),
            value=jnp.asarray(value),
            curvature=jnp.asarray(curvature),
        )
        theta = np.asarray(optax.apply_updates(jnp.asarray(theta), updates))
        iterations += 1
    return _Minimum(*best, initial_residuals, iterations, evaluations, converged)


class _StandardErrors(NamedTuple):
    covariance: np.ndarray  # of the scaled parameter vector
    stderr: dict  # physical units, as `CalibrationResult.stderr`
    sigma2: float  # the residual variance σ̂², in scaled units


def _standard_errors(problem: _Problem, found: _Minimum) -> _StandardErrors:
    r"""$\operatorname{cov} = \hat\sigma^2 (J^\top J)^{+}$, $\hat\sigma^2 = \sum r^2/(n - p)$.

    The standard errors of the scaled parameters are mapped to physical units: the
    sensor scale for the offsets, $\ell\,(1 - \tanh^2\vartheta_j)$ for the contacts.
    """
    theta = found.theta
    dof = max(problem.num_residuals - theta.size, 1)
    sigma2 = 2.0 * found.value / dof
    covariance = sigma2 * np.linalg.pinv(found.curvature)
    se = np.sqrt(np.clip(np.diag(covariance), 0.0, None))
    stderr: dict = {name: None for name in CALIBRATION_PARAMETERS}
    k = 0
    for name in problem.fit:
        width = 1 if name == "rotation" else 2
        values = se[k : k + width] * problem.sensor_scale[k : k + width]
        stderr[name] = float(values[0]) if name == "rotation" else values
        k += width
    ns = problem.num_sensor
    du = problem.u_half * (1.0 - np.tanh(theta[ns:]) ** 2)
    stderr["contacts"] = se[ns:] * du
    return _StandardErrors(covariance, stderr, sigma2)


def _result(problem: _Problem, found: _Minimum) -> CalibrationResult:
    """The `CalibrationResult` of the minimum `found`, in physical units."""
    errors = _standard_errors(problem, found)
    vector = problem.sensor_vector(found.theta)
    scale = problem.force_scale
    n = problem.num_residuals
    return CalibrationResult(
        sensor=ForceSensor(vector[:2], vector[2], vector[3:]),
        stderr=errors.stderr,
        contacts=problem.contacts(found.theta),
        loss=float(2.0 * found.value * scale**2 / n),
        initial_loss=float(sum(r @ r for r in found.initial_residuals) * scale**2 / n),
        noise=float(math.sqrt(errors.sigma2) * scale),
        iterations=found.iterations,
        evaluations=found.evaluations,
        converged=found.converged,
        fit=problem.fit,
        outcomes=found.outcomes,
        residuals=[scale * r.reshape(-1, 2) for r in found.residuals],
        initial_residuals=[scale * r.reshape(-1, 2) for r in found.initial_residuals],
        covariance=errors.covariance,
    )
