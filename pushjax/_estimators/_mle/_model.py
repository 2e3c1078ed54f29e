r"""The model of the readings, the whitened and robust residuals $r(\theta)$ of the
maximum-likelihood estimator, and the projection of θ into its box (package docs)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import diffrax
import jax
import jax.numpy as jnp

from ..._model._dynamics import contact_frame, frictionless_vector_field, rolling_vector_field
from ..._model._push import finger_motion, jump_times
from ..._model._system import PushSystem
from ..._sensing._force_sensor import ForceSensor, finger_force, sensor_from_arrays, sensor_reading
from ..._simulation._grid import simulate_grid
from ..._simulation._simulate import simulate
from ..._simulation._solve import solve_fixed_mode
from ..._simulation._trajectory import Outcome
from ..._types import Array
from .._base import full_state
from ._parameters import MIN_GAIN, PARAMETERS, MLEData, _as_data, _initial_state, _system, _unpack

if TYPE_CHECKING:
    from ._estimator import MLEEstimator

__all__ = ["fitted_sensor", "predicted_readings"]


def _model(est: MLEEstimator, theta: Array, times: Array, t1):
    """The model's states `(K, 4)` (`(s, u, ω, v_T)`) at `times`, solved on `[0, t1]`.

    Times past `t1` get the state at `t1`. Returns `(states, forces, system, parts,
    ok)`, `forces` `(K, 2)` the contact force on the object `(f_n, f_t)`, dyn.
    """
    parts = _unpack(est, theta)
    system = _system(est, parts)
    if est.contact == "coulomb":
        return _coulomb_model(est, system, parts, times, t1)
    field_fn = frictionless_vector_field if est.contact == "frictionless" else rolling_vector_field

    def field(t, y, args):
        _, v_F, a_F = finger_motion(est.push, t)
        return field_fn(system, y, v_F, a_F)[0]

    sol = solve_fixed_mode(
        diffrax.ODETerm(field),
        _initial_state(est, parts["state"]),
        0.0,
        t1,
        rtol=est.rtol,
        atol=est.atol,
        max_steps=est.max_steps,
        jumps=jump_times(est.push),
        dense=True,
        # Forward sensitivities: θ has a few entries, the outputs are thousands.
        adjoint=diffrax.ForwardMode(),
    )
    ys = jax.vmap(sol.evaluate)(jnp.clip(times, 0.0, t1))
    ok = (sol.result == diffrax.RESULTS.successful) & jnp.all(jnp.isfinite(ys))
    ys = jnp.where(ok, ys, 0.0)

    def force(t, y):
        _, v_F, a_F = finger_motion(est.push, jnp.minimum(t, t1))
        f = field_fn(system, y, v_F, a_F)[1]
        return system.mass * jnp.stack([f.normal, f.tangential])

    forces = jax.vmap(force)(times, ys)
    states = jax.vmap(lambda t, x: full_state(system, est.push, t, x))(times, ys)
    return states, forces, system, parts, ok


def _coulomb_model(est: MLEEstimator, system: PushSystem, parts, times: Array, t1):
    """`_model` for Coulomb contact: `pushjax.simulate` (`forward="events"`) or
    `pushjax.simulate_grid` (`"grid"`) on `linspace(0, t1, K)`.

    The data's `times` must be that grid (the caller's promise; `MLEEstimator`). After
    an early end (an event) the samples hold the final state and force.
    """
    x0 = _initial_state(est, parts["state"])
    if est.forward == "grid":
        traj = simulate_grid(
            system,
            est.push,
            x0,
            t1,
            num_samples=times.shape[0],
            substeps=est.grid_substeps,
        )
    else:
        traj = simulate(
            system,
            est.push,
            x0,
            t1,
            num_samples=times.shape[0],
            rtol=est.rtol,
            atol=est.atol,
            max_steps=est.max_steps,
            adjoint=diffrax.ForwardMode(),
        )
    states = jnp.stack([traj.s, traj.u, traj.omega, traj.v_T], axis=-1)
    forces = jnp.stack([traj.f_n, traj.f_t], axis=-1)
    failed = (traj.outcome == Outcome.SOLVER_FAILED) | (traj.outcome == Outcome.INVALID_INITIAL)
    ok = ~failed & jnp.all(jnp.isfinite(states)) & jnp.all(jnp.isfinite(forces))
    return jnp.where(ok, states, 0.0), jnp.where(ok, forces, 0.0), system, parts, ok


def _robust(est: MLEEstimator, r: Array) -> Array:
    r"""The residuals $\operatorname{sign}(r)\sqrt{2\rho(r)}$ of the loss (package docs).

    Exact and smooth at r = 0 (double-`where`: the square root only sees values away
    from 0, where its derivative is finite).
    """
    if est.loss == "gaussian":
        return r
    k = est.loss_scale
    a = jnp.abs(r)
    if est.loss == "huber":
        outer = a > k
        a_out = jnp.where(outer, a, 2.0 * k)
        return jnp.where(outer, jnp.sign(r) * jnp.sqrt(2.0 * k * a_out - k * k), r)
    # Cauchy: k sqrt(log(1 + x²)), x = r/k; near 0 its series x(1 - x²/4) keeps the
    # derivative finite.
    x = r / k
    small = jnp.abs(x) < 1e-4
    x_big = jnp.where(small, 1.0, x)
    big = jnp.sign(x_big) * jnp.sqrt(jnp.log1p(x_big * x_big))
    return k * jnp.where(small, x * (1.0 - 0.25 * x * x), big)


def fitted_sensor(est: MLEEstimator, parts) -> ForceSensor:
    """The force sensor with the fitted offsets, rotation and gains of `parts` (the
    unpacked θ) in place, the estimator's known values elsewhere."""
    return sensor_from_arrays(
        parts.get("force_offset", est.force_sensor.offset),
        parts.get("force_rotation", est.force_sensor.rotation),
        parts.get("force_gain", est.force_sensor.gain),
    )


def _raw_readings(est: MLEEstimator, system: PushSystem, parts, states, forces) -> Array:
    """The noise-free raw force readings `(K, 2)` (dyn) of states `(K, 4)` and contact
    forces `(K, 2)` `(f_n, f_t)` (dyn)."""
    sensor = fitted_sensor(est, parts)
    return jax.vmap(lambda x, f: sensor_reading(sensor, finger_force(system, x[0], f[0], f[1])))(
        states, forces
    )


def _residual(est: MLEEstimator, theta: Array, data: MLEData, mask: Array, t1):
    """Whitened residuals `r` (package docs) of the samples where `mask`, and the states.

    Returns `(r, (states (K, 4), ok))`.
    """
    states, forces, system, parts, ok = _model(est, theta, data.times, t1)
    r = []
    if est.measurement in ("angle", "both"):
        sigma = system.finger_radius * jnp.deg2rad(est.noise)
        offset = system.finger_radius * jnp.deg2rad(parts.get("offset", 0.0))
        use = mask & data.valid
        s_safe = jnp.where(use, data.s, 0.0)
        r.append(jnp.where(use, _robust(est, (states[:, 0] + offset - s_safe) / sigma), 0.0))
    if est.measurement in ("force", "both"):
        predicted = _raw_readings(est, system, parts, states, forces)
        raw_valid = data.valid if data.raw_valid is None else data.raw_valid
        use = (mask & raw_valid)[:, None]
        raw_safe = jnp.where(use, data.raw, 0.0)
        error = predicted - raw_safe
        if est.force_vibration is None:
            whitened = _robust(est, error / est.force_noise)
            r.append(jnp.where(use, whitened, 0.0).reshape(-1))
        else:
            whitened, log_scale = _vibrating(est, fitted_sensor(est, parts), predicted, error)
            r.append(jnp.where(use, _robust(est, whitened), 0.0).reshape(-1))
            r.append(jnp.where(use[:, 0], log_scale, 0.0))
    if est.offset_prior is not None:
        r.append((parts["force_offset"] - est.offset_prior[0]) / est.offset_prior[1])
    if est.s0_prior is not None:
        r.append(((theta[0] - est.s0_prior[0]) / est.s0_prior[1])[None])
    return jnp.concatenate(r), (states, ok)


def _vibrating(est: MLEEstimator, sensor: ForceSensor, predicted: Array, error: Array):
    r"""Whitened force residuals under vibration (package docs, "Vibration").

    The reading's error `error` `(K, 2)` splits into its parts along and across the
    predicted force $g$ (the predicted reading `predicted` less the offset $b$): along
    $g$ its standard deviation is $\sigma_\parallel = \sqrt{\sigma_f^2 + \kappa^2
    \lVert g\rVert^2}$, across it $\sigma_f$. Returns the whitened parts `(K, 2)` and
    the scale terms `(K,)` $\sqrt{\log(\sigma_\parallel^2/\sigma_f^2)}$, whose squares
    are the log-determinant $2\log(\sigma_\parallel/\sigma_f)$ of the Gaussian
    likelihood (without them the fit would favour a larger force, of larger variance).
    Smooth at $g = 0$ (double-`where`).
    """
    sigma, kappa = est.force_noise, est.force_vibration
    g = predicted - sensor.offset
    g2 = jnp.sum(g * g, axis=-1)
    ratio = kappa * kappa * g2 / (sigma * sigma)
    # Where the predicted force (or κ) vanishes the error is isotropic: whitened by σ_f.
    strong = ratio > 1e-12
    g2_safe = jnp.where(strong, g2, 1.0)
    d = g / jnp.sqrt(g2_safe)[:, None]
    along = jnp.sum(error * d, axis=-1) / jnp.sqrt(1.0 + ratio)
    across = error[:, 1] * d[:, 0] - error[:, 0] * d[:, 1]
    whitened = jnp.where(strong[:, None], jnp.stack([along, across], axis=-1), error) / sigma
    log_scale = jnp.where(strong, jnp.sqrt(jnp.log1p(jnp.where(strong, ratio, 1.0))), 0.0)
    return whitened, log_scale


def predicted_readings(est: MLEEstimator, data: MLEData, theta: Array) -> dict[str, Array]:
    """The noise-free readings of the model at θ, at `data.times`.

    **Arguments:** `est` (the `MLEEstimator`), `data` (its `MLEData`: only the times
    are used) and `theta` `(P,)` (`MLEEstimator.parameter_names`). **Returns** a dict:
    `"s"` `(K,)` (cm, with the fitted offset) and, with force readings, `"raw"`
    `(K, 2)` (dyn).
    """
    data = _as_data(data)
    states, forces, system, parts, _ = _model(est, jnp.asarray(theta), data.times, data.times[-1])
    out = {"s": states[:, 0] + system.finger_radius * jnp.deg2rad(parts.get("offset", 0.0))}
    if est.measurement in ("force", "both"):
        out["raw"] = _raw_readings(est, system, parts, states, forces)
    return out


def _project(est: MLEEstimator, theta: Array) -> Array:
    """Keep θ in the box of possible values (package docs)."""
    sys = est.system
    theta = theta.at[1].set(jnp.clip(theta[1], sys.u_lo, sys.u_hi))
    if est.s0_bounds is not None:
        theta = theta.at[0].set(jnp.clip(theta[0], est.s0_bounds[0], est.s0_bounds[1]))
    if est.initial == "full":
        theta = theta.at[2].set(jnp.clip(theta[2], -est.omega_bound, est.omega_bound))
        if est.order == 4:
            v_F = finger_motion(est.push, 0.0)[1]
            v_FT = jnp.dot(v_F, contact_frame(sys, theta[0])[2])
            bound = 2.0 * jnp.linalg.norm(v_F) + 1.0
            theta = theta.at[3].set(jnp.clip(theta[3], v_FT - bound, v_FT + bound))
    i = est.state_size
    for name in est.fit:
        size = PARAMETERS[name]
        if name in ("support_mu", "contact_mu"):
            theta = theta.at[i].set(jnp.maximum(theta[i], 0.0))
        elif name == "support_pressure":
            theta = theta.at[i].set(jnp.clip(theta[i], 0.0, 1.0))
        elif name == "force_gain":
            theta = theta.at[i : i + size].set(jnp.maximum(theta[i : i + size], MIN_GAIN))
        i += size
    return theta
