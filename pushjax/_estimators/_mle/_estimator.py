r"""The maximum-likelihood estimator's settings, checked once at construction
(`MLEEstimator`). The method is in the package docs (`pushjax._estimators._mle`)."""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..._errors import InputError
from ..._model._push import Push
from ..._model._system import PushSystem, known_contact
from ..._sensing._force_sensor import ForceSensor
from ..._simulation._grid import grid_substeps
from ..._types import Array
from .._base import AbstractEstimator, EstimatorRun, positive_number
from ._online import mle_estimate
from ._parameters import (
    FORWARDS,
    INITIALS,
    LOSSES,
    MEASUREMENTS,
    ONLINE,
    PARAMETERS,
    MLEData,
    MLEStatus,
    _checked_edges,
    _count,
)

__all__ = ["MLEEstimator"]


class MLEEstimator(AbstractEstimator):
    r"""The maximum-likelihood estimator of the push (an immutable pytree; package docs).

    **Arguments**

    - `system`, `push`: the plant model and the known finger motion.
    - `noise`: the angle sensor's standard deviation σ, degrees (default 0.5, the
      paper's); the readings' σ in cm is $r\sigma$.
    - `contact`: `"frictionless"`, `"rolling"` or `"coulomb"` (default: from
      `system.contact_mu`: 0 frictionless, inf rolling, otherwise Coulomb). Coulomb
      contact runs `pushjax.simulate` (sliding, sticking and their switches) and
      supports the all-samples fits (`mle_fit`, `mle_edge_bank`) and the linearised
      on-line updates (`online="linearised"`), not the refit ones; its data must be
      sampled uniformly from t = 0.
    - `forward`: the forward model of Coulomb contact: `"events"` (default:
      `pushjax.simulate`, adaptive steps, its mode switches and ends located by root
      finding) or `"grid"` (`pushjax.simulate_grid`: fixed Runge–Kutta steps
      synchronous with the samples, the contact mode chosen at each step's start;
      `grid_substeps` steps per sample interval, from the support friction's stiffness
      at the push's starting speed, `pushjax.grid_substeps`, so the push must be
      concrete). The grid's program compiles several times faster; its contact force
      is within a percent or two of a force sensor's noise of `"events"`. Frictionless
      and rolling contact have one solve without events and take only `"events"`.
    - `initial`: `"rest"` (default; unknowns $s_0, u_0$) or `"full"` (the whole $x_0$).
    - `fit`: extra unknowns, a tuple of names from `PARAMETERS` (default none).
    - `measurement`: `"angle"` (default: the contact readings $\tilde s$), `"force"`
      (raw force-sensor readings) or `"both"`.
    - `force_sensor`: the `pushjax.ForceSensor` (its known offset, rotation and gain,
      or the starting guess of those in `fit`); `force_noise`: σ_f of each raw
      reading, dyn (default 1000 dyn = 0.01 N); `force_vibration`: None (default:
      isotropic noise) or κ ≥ 0, the readings' relative vibration along the force
      (package docs, "Vibration": standard deviation $\sqrt{\sigma_f^2 +
      \kappa^2\lVert f\rVert^2}$ along the predicted force, σ_f across it).
    - `sample_rate`: the sensor rate, Hz (default 2000).
    - `update_interval`: time between on-line updates, s (default 0.01).
    - `iterations`: Levenberg–Marquardt steps per warm update (default 1: the data
      grow by a few per cent per update); `restart_iterations`: steps per refined
      start of an on-line restart (default 6); `final_iterations`: the same for the
      all-samples fit (`mle_fit`, and the last on-line update; default 20: where the
      data say little, e.g. û₀ < 0 on Table 1's edge, the cost is a long flat valley
      that 6 steps do not descend);
      `starts`: grid points of $u_0$ evenly spaced on the edge, whose costs a restart
      compares before refining the lowest local minima (default 12).
    - `online`: how `mle_estimate` updates (package docs, "Online use"): `"refit"`
      (default: each update fits the samples so far by Levenberg–Marquardt steps from
      t = 0) or `"linearised"` (each update is one Gauss–Newton step from a
      linearisation re-computed at updates 0, 1, 3, 7, …: one model solve per
      re-linearisation, about 20x less compute on Table 1's 1.5 s pushes).
    - `damping`: λ of a restart's first step (default 1).
    - `omega_bound`: $|\omega_0|$ bound for `initial="full"`, rad/s (default 20).
    - `edges`: None (default: the contact edge is `system.edge`, known), `"auto"`
      (every pushable edge, `pushable_edges`) or a tuple of edge indices: the on-line
      estimate then runs once per edge (vmapped) and reports, at each sample, the edge
      of highest posterior at the latest update (`mle_edge_bank`), with its estimate.
    - `offset_prior`: None (default) or `(mean (2,), std (2,))`, dyn: independent
      readings of the force sensor's offsets alone, e.g. the mean and its standard
      error of the readings while the finger is still and the contact force is zero.
      They enter the likelihood as two Gaussian residuals $(b - m)/\sigma_m$ (with
      `fit` containing `"force_offset"`); without them, an offset along the push is
      confounded with the support friction that sets the force's size.
    - `s0_prior`: None (default: $s_0$ is fitted from the readings alone) or
      `(mean, std)`, cm: an independent measurement of the initial contact $s_0$
      (e.g. from a camera, or the contact taken as measured: a tiny `std` pins $s_0$
      to `mean`). It enters the likelihood as one Gaussian residual
      $(s_0 - m)/\sigma_m$. Taking $s_0$ as the first angle reading would discard
      information: the fit's $s_0$ is far more precise than one reading ($r\sigma$).
    - `s0_bounds`: None (default: $s_0$ unbounded) or `(lo, hi)`, cm: the interval
      $s_0$ is searched in (every step is projected into it, and the restart grid's
      $s_0$ too). With force readings alone the contact is seen only through the
      force's direction, which lies inside the friction cone about the contact
      normal: $s_0$ within $r(\arctan\mu_c + \text{margin})$ of the angle of the
      first readings' force. Unbounded, a fit can end on the far side of the finger,
      where another pose and force scale explain the readings about as well. A fit
      on an end of `s0_bounds` is flagged `MLEStatus.AT_BOUND`.
    - `loss`: `"gaussian"` (default), `"huber"` or `"cauchy"` (package docs, "Robust
      losses"); `loss_scale`: its k, in units of σ (default 1.345 for Huber, 2.3849
      for Cauchy).
    - `rtol`, `atol`, `max_steps`: the diffrax settings of the model solves (default
      1e-7: the model's error, ~1e-7 cm, is 10⁻⁴ of the readings' σ = 8.7e-3 cm at
      0.5° on a 1 cm finger; 1e-8 costs 1.6 times the steps).
    """

    name: ClassVar[str] = "mle"

    system: PushSystem
    push: Push
    noise: Array
    force_sensor: ForceSensor
    force_noise: Array
    force_vibration: Array | None
    damping: Array
    omega_bound: Array
    contact: str = eqx.field(static=True)
    initial: str = eqx.field(static=True)
    fit: tuple = eqx.field(static=True)
    measurement: str = eqx.field(static=True)
    sample_rate: float = eqx.field(static=True)
    update_interval: int = eqx.field(static=True)
    iterations: int = eqx.field(static=True)
    restart_iterations: int = eqx.field(static=True)
    final_iterations: int = eqx.field(static=True)
    starts: int = eqx.field(static=True)
    rtol: float = eqx.field(static=True)
    atol: float = eqx.field(static=True)
    max_steps: int = eqx.field(static=True)
    offset_prior: Array | None
    s0_prior: Array | None
    s0_bounds: Array | None
    edges: tuple | None = eqx.field(static=True)
    loss: str = eqx.field(static=True)
    loss_scale: float | None = eqx.field(static=True)
    online: str = eqx.field(static=True)
    forward: str = eqx.field(static=True)
    grid_substeps: int = eqx.field(static=True)

    def __init__(
        self,
        system: PushSystem,
        push: Push,
        *,
        noise: float = 0.5,
        edges=None,
        contact: str | None = None,
        initial: str = "rest",
        fit=(),
        measurement: str = "angle",
        force_sensor: ForceSensor | None = None,
        force_noise: float = 1000.0,
        force_vibration: float | None = None,
        sample_rate: float = 2000.0,
        update_interval: float = 0.01,
        iterations: int = 1,
        restart_iterations: int = 6,
        final_iterations: int = 20,
        starts: int = 12,
        damping: float = 1.0,
        omega_bound: float = 20.0,
        rtol: float = 1e-7,
        atol: float = 1e-7,
        max_steps: int = 4096,
        loss: str = "gaussian",
        loss_scale: float | None = None,
        offset_prior=None,
        s0_prior=None,
        s0_bounds=None,
        online: str = "refit",
        forward: str = "events",
    ):
        self.system = system
        self.push = push
        self.noise = jnp.asarray(positive_number(noise, "mle.noise"))
        self.contact = known_contact(system, contact, "mle.contact", "the estimator", coulomb=True)
        if initial not in INITIALS:
            raise InputError(f"mle.initial: must be one of {INITIALS}, got {initial!r}")
        self.initial = initial
        fit = (fit,) if isinstance(fit, str) else tuple(fit)
        for name in fit:
            if name not in PARAMETERS:
                raise InputError(f"mle.fit: {name!r} is not one of {tuple(PARAMETERS)}")
        if len(set(fit)) != len(fit):
            raise InputError(f"mle.fit: names repeat in {fit}")
        if measurement not in MEASUREMENTS:
            raise InputError(f"mle.measurement: must be one of {MEASUREMENTS}, got {measurement!r}")
        if measurement == "angle" and any(n.startswith("force_") for n in fit):
            raise InputError(
                f"mle.fit: {[n for n in fit if n.startswith('force_')]} need force readings; "
                "set measurement='force' or 'both'"
            )
        if measurement == "force" and "offset" in fit:
            raise InputError("mle.fit: 'offset' is the angle sensor's; it needs angle readings")
        if "contact_mu" in fit and self.contact != "coulomb":
            raise InputError(
                f"mle.fit: 'contact_mu' needs contact='coulomb' (the contact is {self.contact})"
            )
        # Canonical order, so that the parameter layout does not depend on the spelling.
        self.fit = tuple(n for n in PARAMETERS if n in fit)
        self.measurement = measurement
        if force_sensor is not None and not isinstance(force_sensor, ForceSensor):
            raise InputError(f"mle.force_sensor: must be a ForceSensor, got {force_sensor!r}")
        self.force_sensor = ForceSensor() if force_sensor is None else force_sensor
        self.force_noise = jnp.asarray(positive_number(force_noise, "mle.force_noise"))
        if force_vibration is None:
            self.force_vibration = None
        else:
            if measurement == "angle":
                raise InputError("mle.force_vibration: needs force readings (measurement)")
            kappa = _finite_array(force_vibration, ())
            if kappa is None or not kappa >= 0:
                raise InputError(
                    f"mle.force_vibration: must be a finite number >= 0, got {force_vibration!r}"
                )
            self.force_vibration = jnp.asarray(float(kappa))  # weakly typed, as force_noise
        self.sample_rate = positive_number(sample_rate, "mle.sample_rate")
        interval = positive_number(update_interval, "mle.update_interval")
        self.update_interval = max(1, round(interval * self.sample_rate))
        self.iterations = _count(iterations, "mle.iterations", 1)
        self.restart_iterations = _count(restart_iterations, "mle.restart_iterations", 1)
        self.final_iterations = _count(final_iterations, "mle.final_iterations", 1)
        self.starts = _count(starts, "mle.starts", 1)
        self.damping = jnp.asarray(positive_number(damping, "mle.damping"))
        self.omega_bound = jnp.asarray(positive_number(omega_bound, "mle.omega_bound"))
        self.rtol = positive_number(rtol, "mle.rtol")
        self.atol = positive_number(atol, "mle.atol")
        self.max_steps = _count(max_steps, "mle.max_steps", 1)
        self.edges = None if edges is None else _checked_edges(system, edges)
        if offset_prior is None:
            self.offset_prior = None
        else:
            if "force_offset" not in self.fit:
                raise InputError("mle.offset_prior: needs 'force_offset' in fit")
            prior = _finite_array(offset_prior, (2, 2))
            if prior is None or not (prior[1] > 0).all():
                raise InputError(
                    "mle.offset_prior: must be (mean [bx, by], std [sx, sy]) in dyn, finite, "
                    f"std > 0; got {offset_prior!r}"
                )
            self.offset_prior = jnp.asarray(prior)
        if s0_prior is None:
            self.s0_prior = None
        else:
            s0p = _finite_array(s0_prior, (2,))
            if s0p is None or not s0p[1] > 0:
                raise InputError(
                    f"mle.s0_prior: must be (mean, std) in cm, finite, std > 0; got {s0_prior!r}"
                )
            self.s0_prior = jnp.asarray(s0p)
        if s0_bounds is None:
            self.s0_bounds = None
        else:
            box = _finite_array(s0_bounds, (2,))
            if box is None or not box[0] < box[1]:
                raise InputError(
                    f"mle.s0_bounds: must be (lo, hi) in cm, finite, lo < hi; got {s0_bounds!r}"
                )
            self.s0_bounds = jnp.asarray(box)
        if online not in ONLINE:
            raise InputError(f"mle.online: must be one of {ONLINE}, got {online!r}")
        self.online = online
        if forward not in FORWARDS:
            raise InputError(f"mle.forward: must be one of {FORWARDS}, got {forward!r}")
        if forward == "grid" and self.contact != "coulomb":
            raise InputError(
                f"mle.forward: 'grid' is a forward model of Coulomb contact; the contact is "
                f"{self.contact}, whose one solve has no events (use 'events')"
            )
        self.forward = forward
        self.grid_substeps = 0
        if forward == "grid":
            try:
                self.grid_substeps = grid_substeps(system, push, 1.0 / self.sample_rate)
            except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
                raise InputError(
                    "mle.forward: 'grid' sets its steps from the push and support_mu, "
                    "which must be concrete (construct the estimator outside jit)"
                ) from None
        if loss not in LOSSES:
            raise InputError(f"mle.loss: must be one of {tuple(LOSSES)}, got {loss!r}")
        self.loss = loss
        if loss == "gaussian":
            if loss_scale is not None:
                raise InputError("mle.loss_scale: the gaussian loss has no scale")
            self.loss_scale = None
        else:
            default = LOSSES[loss]
            scale = default if loss_scale is None else loss_scale
            self.loss_scale = positive_number(scale, "mle.loss_scale")

    # -- the parameter vector -------------------------------------------------------

    @property
    def state_size(self) -> int:
        """The number of initial-state unknowns: 2 for `"rest"`, n for `"full"`."""
        return 2 if self.initial == "rest" else self.order

    def parameter_names(self) -> tuple[str, ...]:
        """One name per entry of θ, e.g. `("s0", "u0", "support_mu")`."""
        names = ["s0", "u0"] + (
            ["omega0", "v_T0"][: self.order - 2] if self.initial == "full" else []
        )
        for name in self.fit:
            size = PARAMETERS[name]
            names += [name] if size == 1 else [f"{name}_{i}" for i in range(size)]
        return tuple(names)

    def flag_names(self) -> dict[str, int]:
        """The MLE flags counted in tables: estimates on an end of the edge, singular fits."""
        return {
            "at_bound": int(MLEStatus.AT_BOUND),
            "ill_conditioned": int(MLEStatus.ILL_CONDITIONED),
        }

    def check_sample_rate(self, rate: float, where: str) -> None:
        """The update interval counts samples at `sample_rate`: the data must match it."""
        if float(rate) != self.sample_rate:
            raise InputError(
                f"{where}.sample_rate: {self.sample_rate:g} Hz, but the samples come at "
                f"{float(rate):g} Hz"
            )

    def estimate(self, times, s_measured, valid, estimate0, solver=None) -> EstimatorRun:
        """On-line estimates at `times` from the readings so far (see `mle_estimate`)."""
        del solver  # the model solves use the estimator's own settings
        return mle_estimate(self, MLEData(times, s_measured, valid), estimate0)


def _finite_array(value, shape: tuple) -> np.ndarray | None:
    """`value` as a float array of `shape` with finite entries, or None if it is not one
    (not numeric, another shape, or NaN/inf): the common part of the checks of
    `offset_prior`, `s0_prior` and `s0_bounds` in `MLEEstimator.__init__`, each of
    which adds its own condition and message."""
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return None
    if array.shape != shape or not np.isfinite(array).all():
        return None
    return array
