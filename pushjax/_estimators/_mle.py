r"""Maximum-likelihood estimation of the push from every sample so far, with its uncertainty.

**Model.** The contact is frictionless (state $x = (s, u, \omega, v_T)$), rolling
($x = (s, u, \omega)$) or Coulomb (`"coulomb"`: finite contact friction $\mu_c$, the
4-state with its sliding and sticking modes and the switches between them, as
`pushjax.simulate` runs them; docs/model.md), and the finger motion is known. The
unknowns $\theta$ are the initial state in a chosen parametrisation and, optionally,
model and sensor parameters:

- `initial="rest"` (default): the push starts with the object at rest relative to the
  finger, $x_0 = (s_0, u_0, 0, v_{FT}(s_0))$, and $\theta \ni (s_0, u_0)$ (Jia and
  Erdmann, IJRR 1999: the initial pose from the first contacts). `"full"`: every
  component of $x_0$ is unknown.
- `fit` adds any of `"offset"` (the angle sensor's constant offset, degrees),
  `"support_mu"` (support friction μ), `"contact_mu"` (contact friction μ_c, Coulomb
  contact only), `"support_pressure"` (the share β of the weight on the vertices,
  `pushjax.support_friction`), `"force_offset"` (the force sensor's bridge offsets
  $b$, dyn), `"force_rotation"` (its mounting rotation δ, rad) and `"force_gain"` (its
  gains $k$).

**Likelihood.** Readings are independent and Gaussian. The contact-angle sensor
(`pushjax.AngleSensor`) gives $\tilde s_i = s(t_i;\theta) + r\varphi_{\text{off}} +
r\sigma\xi_i$; the force sensor (`pushjax.ForceSensor`), when `measurement` includes
`"force"`, gives raw readings $\tilde f_i = \operatorname{diag}(k)R(\delta)^\top
f(t_i;\theta) + b + \sigma_f\eta_i$ with $f$ the model's contact force on the finger.
The negative log-likelihood is, up to a constant, $\tfrac12\lVert r(\theta)\rVert^2$
with the whitened residuals $r_i = (\text{model}_i - \text{reading}_i)/\sigma$ of the
valid samples (invalid ones are 0, whatever their value). The model is one diffrax
solve from $t = 0$ (Tsit5, PID steps landing on the finger's acceleration jumps),
evaluated at the samples by its dense output; for Coulomb contact it is
`pushjax.simulate` sampled on the data's uniform grid.

**Robust losses.** `loss="huber"` or `"cauchy"` replaces $\tfrac12 r_i^2$ by
$\rho(r_i)$ (Huber 1964: $r^2/2$ for $|r| \le k$, $k|r| - k^2/2$ beyond; Cauchy:
$\tfrac{k^2}2\log(1 + r^2/k^2)$), for readings with outliers (a force sensor's
stick–slip samples near zero). The solver sees the equivalent residuals
$\tilde r_i = \operatorname{sign}(r_i)\sqrt{2\rho(r_i)}$, so that
$\tfrac12\lVert\tilde r\rVert^2 = \sum\rho(r_i)$ and the same Gauss–Newton steps
apply (Triggs et al., "Bundle adjustment: a modern synthesis", 2000, §4.3, without
the second-order correction); the covariance is then $(\tilde J^\top\tilde J)^{-1}$,
the curvature of the robust cost, which down-weights the outliers it discounts.

**Solve.** Projected Levenberg–Marquardt (`pushjax._estimators._least_squares`) with
$J = \partial r/\partial\theta$ from `jax.jacfwd` through the solve
(`diffrax.ForwardMode`: forward sensitivities). Bounds are kept by projection: the
contact on the edge ($u_{lo} \le u_0 \le u_{hi}$), μ ≥ 0, gains ≥ 10⁻³, and for
`"full"` $|\omega_0| \le$ `omega_bound`, $|v_{T0} - v_{FT}| \le 2|v_F| + 1$ cm/s. The
likelihood has a second minimum across the fold (in frictionless contact at rest
$\dot\omega_0 = -uF_n/(u^2 + \rho^2)$ takes one value at $u$ and $\rho^2/u$), so a
*restart* evaluates the cost on `starts` values of $u_0$ evenly spaced on the edge
(vmapped, no derivatives; $s_0$ at the first reading, its error profiled out as a
constant shift of the readings; with force readings of Coulomb contact, also at $s_0$
shifted by $\pm r\arctan\mu_c$, the friction cone's edges), runs the steps from
the grid's two lowest local minima and from the previous solution, and keeps the most
likely.

**Mode switches and events.** Frictionless and rolling contact have one mode for the
whole horizon, so no event or switch lies inside the solve: the derivative is that of
a smooth ODE solution (diffrax's forward-mode differentiation of the Runge–Kutta
steps, with the step-size controller's decisions held fixed, the usual
discretise-then-differentiate convention). The finger's acceleration jumps are at
known times, which the steps land on; they do not depend on $\theta$. Coulomb contact
switches between sticking and sliding at events whose times depend on $\theta$:
`pushjax.simulate` locates them by a root find, which diffrax differentiates
implicitly, so $J$ includes the motion of the switch times; the mode sequence itself
is held fixed within one derivative (a switch that appears or vanishes is a kink of
the cost). Samples after the plant leaves the model (contact off the edge,
separation) must be marked invalid by the caller, as `pushjax.plant_record` does;
with Coulomb contact, samples after the simulated push ends hold its final state.

**Uncertainty.** The Laplace approximation of the posterior (flat prior) at the
estimate is Gaussian with covariance $\Sigma = (J^\top J)^{-1}$ (the Gauss–Newton
Hessian of the whitened cost, which is the Fisher information evaluated at
$\hat\theta$). Standard errors of any derived quantity $g(\theta)$ (the state along
the trajectory, the world pose) follow by the delta method,
$\operatorname{var} g = \nabla g\,\Sigma\,\nabla g^\top$, with the state's
sensitivities from the same forward-mode pass. The Cramér–Rao bound of the same data
is the same formula at the true $\theta$ (`mle_information`).

**Online use** (`mle_estimate`). Updates every `update_interval` seconds use the
samples so far. With `online="refit"` (default) each is a few steps warm-started
from the previous solution (with its damping); restarts run at the first update, at
updates $2^k$, and at the last one. With `online="linearised"` the model is
linearised at θ_lin (one forward-mode solve) at updates $2^k - 1$ up to half the
data and at the last, and every update is the Gauss–Newton step from θ_lin on the
running sums $H_k = \sum_{i \le j_k} J_i^\top J_i$, $b_k = \sum_{i \le j_k}
J_i^\top r_i$ of the samples so far, $\hat\theta_k = \theta_\text{lin} - H_k^{-1}b_k$
(projected), with covariance $H_k^{-1}$ and states $x_\text{lin} +
S(\hat\theta_k - \theta_\text{lin})$; the first `LINEARISED_RESTARTS`
linearisations start from the lowest cost of the restart grid and the previous
estimate (the recursive Gauss–Newton of Bell, "The iterated Kalman smoother as a
Gauss–Newton method", SIAM J. Optim. 1994, re-linearised on a doubling schedule).
The estimate between two updates is the model run from the earlier update's
solution, so the estimate at $t$ uses only the samples up to $t$. Before the first
update it is the model run from the initial estimate. The updates are one
`lax.scan` of fixed shape: jit and vmap it over trials.

**Status.** `MLEStatus` flags: `AT_BOUND` (the estimate of $u_0$ sits on an end of
the edge: the interval there is one-sided), `ILL_CONDITIONED` ($J^\top J$ singular:
some unknown is not seen, its standard error is inf), `FAILED` (no finite fit). A
failed update keeps the previous solution; the outputs stay finite.
"""

from __future__ import annotations

import enum
from typing import ClassVar, NamedTuple

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._errors import InputError
from .._model._dynamics import (
    contact_frame,
    frictionless_vector_field,
    rolling_vector_field,
    world_pose,
)
from .._model._push import Push, finger_motion, jump_times
from .._model._system import PushSystem, known_contact
from .._sensing._force_sensor import (
    ForceSensor,
    finger_force,
    sensor_from_arrays,
    sensor_reading,
)
from .._simulation._simulate import simulate
from .._simulation._solve import solve_fixed_mode
from .._simulation._trajectory import Outcome
from .._types import Array
from ._base import AbstractEstimator, EstimatorRun, EstimatorStatus, full_state, positive_number
from ._least_squares import marquardt_step, projected_levenberg_marquardt

__all__ = [
    "EdgeBank",
    "MLEData",
    "MLEDetails",
    "MLEEstimator",
    "MLEFit",
    "MLEStatus",
    "edge_bank",
    "mle_edge_bank",
    "mle_estimate",
    "mle_fit",
    "fitted_sensor",
    "mle_information",
    "predicted_readings",
    "pushable_edges",
]

INITIALS = ("rest", "full")
#: How the on-line updates fit (`MLEEstimator.online`, module docs "Online use").
ONLINE = ("refit", "linearised")
#: The linearised updates restart (grid and steps) at their first this many
#: re-linearisations (updates 0, 1 and 3), on the samples up to the third of them.
LINEARISED_RESTARTS = 3
#: The Marquardt damping of a linearised update (dimensionless, `marquardt_step`): it
#: only keeps an early, nearly singular information matrix from giving a wild step.
LINEARISED_DAMPING = 1e-9
MEASUREMENTS = ("angle", "force", "both")
#: The losses of a residual and their default scales k (in σ): 95% efficiency at the
#: Gaussian (Huber 1964; Holland and Welsch 1977).
LOSSES = {"gaussian": None, "huber": 1.345, "cauchy": 2.3849}
#: The optional unknowns (`MLEEstimator.fit`) and their sizes.
PARAMETERS = {
    "offset": 1,
    "support_mu": 1,
    "contact_mu": 1,
    "support_pressure": 1,
    "force_offset": 2,
    "force_rotation": 1,
    "force_gain": 2,
}
#: A unit-less floor on the force gains (the projection keeps k ≥ this).
MIN_GAIN = 1e-3
#: An information matrix whose smallest eigenvalue is below this fraction of its
#: largest is singular in double precision: some unknown is not seen by the data.
SINGULAR_RATIO = 1e-13


class MLEStatus(enum.IntFlag):
    """Health of a maximum-likelihood fit, as flags (combined with `|`; 0 is a clean fit).

    `AT_BOUND`, `ILL_CONDITIONED` and `FAILED`: see the module docstring's "Status".
    """

    OK = 0
    AT_BOUND = 1  # û₀ on an end of the edge: the projection is active there
    ILL_CONDITIONED = 2  # JᵀJ singular: some unknown is not seen (its std is inf)
    FAILED = 4  # no finite fit: every solve failed, or the data are not finite

    @property
    def label(self) -> str:
        return "|".join(f.name.lower() for f in MLEStatus if f and f in self) or "ok"


def _count(value, where: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise InputError(f"{where}: must be an integer >= {minimum}, got {value!r}")
    return int(value)


class MLEEstimator(AbstractEstimator):
    r"""The maximum-likelihood estimator of the push (an immutable pytree; module docs).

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
    - `initial`: `"rest"` (default; unknowns $s_0, u_0$) or `"full"` (the whole $x_0$).
    - `fit`: extra unknowns, a tuple of names from `PARAMETERS` (default none).
    - `measurement`: `"angle"` (default: the contact readings $\tilde s$), `"force"`
      (raw force-sensor readings) or `"both"`.
    - `force_sensor`: the `pushjax.ForceSensor` (its known offset, rotation and gain,
      or the starting guess of those in `fit`); `force_noise`: σ_f of each raw
      reading, dyn (default 1000 dyn = 0.01 N).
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
    - `online`: how `mle_estimate` updates (module docs, "Online use"): `"refit"`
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
    - `loss`: `"gaussian"` (default), `"huber"` or `"cauchy"` (module docs, "Robust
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
    edges: tuple | None = eqx.field(static=True)
    loss: str = eqx.field(static=True)
    loss_scale: float | None = eqx.field(static=True)
    online: str = eqx.field(static=True)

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
        online: str = "refit",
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
            try:
                prior = np.asarray(offset_prior, dtype=float)
            except (TypeError, ValueError):
                prior = np.full((1,), np.nan)
            if prior.shape != (2, 2) or not np.isfinite(prior).all() or not (prior[1] > 0).all():
                raise InputError(
                    "mle.offset_prior: must be (mean [bx, by], std [sx, sy]) in dyn, finite, "
                    f"std > 0; got {offset_prior!r}"
                )
            self.offset_prior = jnp.asarray(prior)
        if s0_prior is None:
            self.s0_prior = None
        else:
            try:
                s0p = np.asarray(s0_prior, dtype=float)
            except (TypeError, ValueError):
                s0p = np.full((1,), np.nan)
            if s0p.shape != (2,) or not np.isfinite(s0p).all() or not s0p[1] > 0:
                raise InputError(
                    f"mle.s0_prior: must be (mean, std) in cm, finite, std > 0; got {s0_prior!r}"
                )
            self.s0_prior = jnp.asarray(s0p)
        if online not in ONLINE:
            raise InputError(f"mle.online: must be one of {ONLINE}, got {online!r}")
        self.online = online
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


class MLEData(NamedTuple):
    """The readings an `MLEEstimator` fits, at `times` `(K,)` (s, from the push's t = 0).

    - `s`: `(K,)` contact readings $\\tilde s$, cm; `valid`: `(K,)` which count.
    - `raw`: `(K, 2)` raw force readings, dyn, or None; `raw_valid`: `(K,)` which
      count (default: `valid`).
    """

    times: Array
    s: Array
    valid: Array
    raw: Array | None = None
    raw_valid: Array | None = None


def _unpack(est: MLEEstimator, theta: Array) -> dict[str, Array]:
    parts = {"state": theta[: est.state_size]}
    i = est.state_size
    for name in est.fit:
        size = PARAMETERS[name]
        parts[name] = theta[i] if size == 1 else theta[i : i + size]
        i += size
    return parts


def _rest_state(est: MLEEstimator, s0, u0) -> Array:
    """The state `(n,)` at rest relative to the finger at t = 0: ω = 0, v_T = v_FT."""
    if est.contact == "rolling":
        return jnp.stack([s0, u0, jnp.zeros_like(u0)])
    v_F = finger_motion(est.push, 0.0)[1]
    return jnp.stack([s0, u0, jnp.zeros_like(u0), jnp.dot(v_F, contact_frame(est.system, s0)[2])])


def _initial_state(est: MLEEstimator, state_params: Array) -> Array:
    """The model's initial state `(n,)` from the state unknowns (module docs)."""
    if est.initial == "full":
        return state_params
    return _rest_state(est, state_params[0], state_params[1])


def _state_unknowns(est: MLEEstimator, x0: Array) -> Array:
    """The state unknowns of an initial state `(n,)` (the inverse of `_initial_state`)."""
    x0 = jnp.asarray(x0, dtype=float)
    return x0[:2] if est.initial == "rest" else x0[: est.order]


def initial_theta(est: MLEEstimator, x0: Array) -> Array:
    """θ from an initial state `(n,)` or `(4,)` and the estimator's nominal parameters."""
    parts = [_state_unknowns(est, x0)]
    sensor = est.force_sensor
    nominal = {
        "offset": lambda: jnp.zeros(1),
        "force_offset": lambda: sensor.offset,
        "force_rotation": lambda: sensor.rotation,
        "force_gain": lambda: sensor.gain,
    }
    for name in est.fit:
        value = getattr(est.system, name) if name in SYSTEM_PARAMETERS else nominal[name]()
        parts.append(jnp.asarray(value, dtype=float).reshape(-1))
    return jnp.concatenate(parts)


#: The fitted unknowns that are fields of the `PushSystem`.
SYSTEM_PARAMETERS = ("support_mu", "contact_mu", "support_pressure")


def _system(est: MLEEstimator, parts) -> PushSystem:
    """The system with the fitted model parameters of `parts` in place."""
    system = est.system
    for name in SYSTEM_PARAMETERS:
        if name in parts:
            system = eqx.tree_at(lambda s, n=name: getattr(s, n), system, parts[name])
    return system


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
    """`_model` for Coulomb contact: `pushjax.simulate` on `linspace(0, t1, K)`.

    The data's `times` must be that grid (the caller's promise; `MLEEstimator`). After
    an early end (an event) the samples hold the final state and force.
    """
    traj = simulate(
        system,
        est.push,
        _initial_state(est, parts["state"]),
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
    r"""The residuals $\operatorname{sign}(r)\sqrt{2\rho(r)}$ of the loss (module docs).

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
    """Whitened residuals `r` (module docs) of the samples where `mask`, and the states.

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
        whitened = _robust(est, (predicted - raw_safe) / est.force_noise)
        r.append(jnp.where(use, whitened, 0.0).reshape(-1))
    if est.offset_prior is not None:
        r.append((parts["force_offset"] - est.offset_prior[0]) / est.offset_prior[1])
    if est.s0_prior is not None:
        r.append(((theta[0] - est.s0_prior[0]) / est.s0_prior[1])[None])
    return jnp.concatenate(r), (states, ok)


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
    """Keep θ in the box of possible values (module docs)."""
    sys = est.system
    theta = theta.at[1].set(jnp.clip(theta[1], sys.u_lo, sys.u_hi))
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


class _Fit(NamedTuple):
    theta: Array
    cost: Array  # Σ r² (chi-square), inf if failed
    jacobian: Array  # (M, P) of the whitened residuals
    states: Array  # (K, 4)
    sensitivity: Array  # (K, 4, P)
    ok: Array
    damping: Array


def _steps(est, data, mask, t1, theta0, damping, iterations) -> _Fit:
    """`iterations` projected Levenberg–Marquardt steps from `theta0`."""

    def residual(theta):
        return _residual(est, theta, data, mask, t1)

    theta, r, J, (states, S), ok, lam, _ = projected_levenberg_marquardt(
        residual,
        _project(est, theta0),
        damping,
        iterations,
        lambda q: _project(est, q),
        aux_jacobian=True,
    )
    cost = jnp.where(ok & jnp.all(jnp.isfinite(r)), jnp.sum(r**2), jnp.inf)
    return _Fit(theta, cost, J, states, S, ok & jnp.isfinite(cost), lam)


def _s0_shifts(est: MLEEstimator) -> Array:
    """Shifts of the restart grid's `s₀` (cm): 0, and with force readings of Coulomb
    contact also ± r·atan μ_c, since the force on the finger points along the normal
    only up to the friction angle (`pushjax.contact_angle`)."""
    if est.measurement == "force" and est.contact == "coulomb":
        angle = jnp.arctan(est.system.contact_mu)
        return est.system.finger_radius * angle * jnp.array([0.0, -1.0, 1.0])
    return jnp.zeros(1)


def _starts(est: MLEEstimator, data: MLEData, theta: Array) -> Array:
    """Restart points `(S·starts + 1, P)`: `u₀` evenly spaced on the edge for each of
    the S shifts of `s₀` (`_s0_shifts`), then `theta`.

    The grid's `s₀` is the first valid reading less the offset (the contact is seen;
    with an `s0_prior` more precise than one reading, the prior's mean), shifted, and
    its other unknowns `theta`'s; a `"full"` grid point starts at rest.
    """
    sys = est.system
    u_grid = sys.u_lo + (sys.u_hi - sys.u_lo) * (jnp.arange(est.starts) + 0.5) / est.starts
    first = jnp.argmax(data.valid)
    s_first = jnp.where(jnp.any(data.valid), data.s[first], theta[0])
    s_first = jnp.where(jnp.isfinite(s_first), s_first, theta[0])
    if "offset" in est.fit:
        s_first = s_first - sys.finger_radius * jnp.deg2rad(_unpack(est, theta)["offset"])
    if est.s0_prior is not None:
        # The prior's mean where it is more precise than one reading.
        reading_std = sys.finger_radius * jnp.deg2rad(est.noise)
        s_first = jnp.where(est.s0_prior[1] < reading_std, est.s0_prior[0], s_first)

    def start(shift, u):
        s0 = s_first + shift
        t = theta.at[0].set(s0).at[1].set(u)
        if est.initial == "full":
            t = t.at[: est.order].set(_rest_state(est, s0, u))
        return t

    shifts = _s0_shifts(est)
    grid = jax.vmap(lambda sh: jax.vmap(lambda u: start(sh, u))(u_grid))(shifts)
    return jnp.concatenate([grid.reshape(-1, theta.shape[0]), theta[None]])


#: A restart refines this many of the grid's local minima (and the previous solution).
REFINED_MINIMA = 2


def _profiled_cost(est, data, mask, t1, q) -> Array:
    """χ² at θ = `q` of the samples where `mask`, with a constant shift of the angle
    readings profiled out (inf if the solve fails): a restart grid's cost.

    The grid's s₀ is the first reading, off by the noise: that shifts the whole
    trajectory, and costs as much as a wrong u₀.
    """
    r, (_, ok) = _residual(est, q, data, mask, t1)
    if est.measurement != "force":
        K = data.times.shape[0]
        use = mask & data.valid
        mean = jnp.sum(r[:K]) / jnp.maximum(jnp.sum(use), 1)
        r = r.at[:K].set(jnp.where(use, r[:K] - mean, 0.0))
    return jnp.where(ok & jnp.all(jnp.isfinite(r)), jnp.sum(r**2), jnp.inf)


def _restart(est, data, mask, t1, theta, iterations) -> tuple[_Fit, Array]:
    """A restart: the cost on the grid of `_starts` (vmapped, no derivatives), then
    `iterations` steps from the grid's `REFINED_MINIMA` lowest local minima in
    u₀ and from `theta`, one after the other. The most likely fit wins.

    Returns `(fit, grid_cost)`. The grid separates the basins on either side of the
    fold; refining only its minima keeps a restart to a few fits.
    """
    starts = _starts(est, data, theta)
    grid = starts[:-1]
    grid_cost = jax.vmap(lambda q: _profiled_cost(est, data, mask, t1, q))(grid)
    # Local minima in u₀, along each row of one s₀ shift.
    rows = grid_cost.reshape(-1, est.starts)
    edge = jnp.full((rows.shape[0], 1), jnp.inf)
    left = jnp.concatenate([edge, rows[:, :-1]], axis=1)
    right = jnp.concatenate([rows[:, 1:], edge], axis=1)
    minima = jnp.where((rows <= left) & (rows <= right), rows, jnp.inf).reshape(-1)
    chosen = jnp.argsort(minima)[:REFINED_MINIMA]
    # Where fewer minima exist, the next lowest grid points stand in (never an inf pick).
    chosen = jnp.where(
        jnp.isfinite(minima[chosen]), chosen, jnp.argsort(grid_cost)[:REFINED_MINIMA]
    )
    points = jnp.concatenate([grid[chosen], theta[None]])
    fits = jax.lax.map(lambda t0: _steps(est, data, mask, t1, t0, est.damping, iterations), points)
    best = jnp.argmin(fits.cost)
    return jax.tree.map(lambda a: a[best], fits), grid_cost


def _covariance(jacobian: Array) -> tuple[Array, Array]:
    """Σ = (JᵀJ)⁻¹ by eigendecomposition of the unit-diagonal scaling of JᵀJ, and whether
    JᵀJ is singular.

    A singular JᵀJ gives Σ = inf everywhere (no bound on what is not seen).
    """
    return _inverse_information(jacobian.T @ jacobian)


def _inverse_information(H: Array) -> tuple[Array, Array]:
    """`_covariance` from the information H = JᵀJ `(P, P)` itself."""
    # Scaled to unit diagonal first, so that the test does not depend on the units of
    # the unknowns (dyn against cm); a zero column (an unknown not seen) is singular.
    d = jnp.diag(H)
    seen = jnp.all(d > 0) & jnp.all(jnp.isfinite(H))
    scale = 1.0 / jnp.sqrt(jnp.where(seen, d, 1.0))
    w, V = jnp.linalg.eigh(H * scale[:, None] * scale[None, :])
    singular = (
        ~seen | ~(w[0] > SINGULAR_RATIO * jnp.maximum(w[-1], 0.0)) | ~jnp.all(jnp.isfinite(w))
    )
    w_safe = jnp.where(singular, 1.0, w)
    cov = scale[:, None] * ((V / w_safe) @ V.T) * scale[None, :]
    return jnp.where(singular, jnp.inf, cov), singular


def _state_std(sensitivity: Array, cov: Array) -> Array:
    """Delta-method standard errors `(..., 4)` of states with sensitivities `(..., 4, P)`."""
    var = jnp.einsum(
        "...ip,pq,...iq->...i", sensitivity, jnp.where(jnp.isfinite(cov), cov, 0.0), sensitivity
    )
    finite = jnp.all(jnp.isfinite(cov))
    return jnp.where(finite, jnp.sqrt(jnp.maximum(var, 0.0)), jnp.inf)


def _fit_status(est: MLEEstimator, fit: _Fit, singular) -> Array:
    return _status(est, fit.theta, fit.ok, singular)


def _status(est: MLEEstimator, theta: Array, ok, singular) -> Array:
    """`MLEStatus` flags of an estimate θ (module docs, "Status")."""
    sys = est.system
    u0 = theta[1]
    at_bound = (u0 <= sys.u_lo) | (u0 >= sys.u_hi)
    flags = jnp.where(at_bound, int(MLEStatus.AT_BOUND), 0)
    flags = flags | jnp.where(singular, int(MLEStatus.ILL_CONDITIONED), 0)
    return jnp.where(ok, flags, int(MLEStatus.FAILED)).astype(jnp.int32)


class MLEFit(NamedTuple):
    """The result of `mle_fit` (all samples), with its Laplace uncertainty.

    - `theta`, `theta_std`: the estimate of θ (`MLEEstimator.parameter_names`) and its
      standard errors; `covariance`: Σ `(P, P)` (inf if singular).
    - `states`, `states_std`: `(K, 4)` the fitted trajectory `(s, u, ω, v_T)` at the
      sample times and its standard errors.
    - `pose`, `pose_std`: `(K, 3)` the object's world pose `(x, y, θ)` (cm, rad,
      `pushjax.world_pose`) along the fit, and its standard errors.
    - `cost`: $\\lVert r\\rVert^2$ at the estimate (χ² of the whitened residuals);
      `num_residuals`: the count of residuals that entered it.
    - `log_evidence`: the Laplace approximation of $\\log p(\\text{data})$ with a
      uniform prior of $u_0$ on the edge (flat for the other unknowns; constants
      common to every edge of one object dropped; see `pushjax.mle_edge_bank`).
    - `start_cost`: the cost at each point of the restart's grid of u₀ (`starts`; for
      force readings of Coulomb contact, three rows of s₀, `_s0_shifts`, one after the other);
      `status`: `MLEStatus`.
    """

    theta: Array
    theta_std: Array
    covariance: Array
    states: Array
    states_std: Array
    pose: Array
    pose_std: Array
    cost: Array
    num_residuals: Array
    log_evidence: Array
    start_cost: Array
    status: Array


def _pose(est: MLEEstimator, times, states, sensitivity, cov):
    p_F = jax.vmap(lambda t: finger_motion(est.push, t)[0])(times)

    def pose(x, p):
        return world_pose(est.system, x, p)

    poses = jax.vmap(pose)(states, p_F)
    dpose = jax.vmap(jax.jacfwd(pose))(states, p_F)  # (K, 3, 4)
    pose_sens = jnp.einsum("kij,kjp->kip", dpose, sensitivity)
    return poses, _state_std(pose_sens, cov)


def _log_evidence(est: MLEEstimator, fit: _Fit, cov: Array, singular) -> Array:
    """The Laplace log-evidence of a fit (see `mle_edge_bank`); -inf if it failed."""
    return _laplace_log_evidence(est, fit.cost, fit.ok, cov, singular)


def _laplace_log_evidence(est: MLEEstimator, cost, ok, cov: Array, singular) -> Array:
    """`_log_evidence` of a χ² `cost` and covariance `cov` `(P, P)`."""
    length = est.system.u_hi - est.system.u_lo
    P = cov.shape[0]
    _, logdet = jnp.linalg.slogdet(jnp.where(singular, jnp.eye(P), cov))
    log_z = -0.5 * cost + 0.5 * P * jnp.log(2 * jnp.pi) + 0.5 * logdet - jnp.log(length)
    return jnp.where(ok & ~singular, log_z, -jnp.inf)


def mle_fit(est: MLEEstimator, data: MLEData, estimate0: Array) -> MLEFit:
    """The maximum-likelihood fit to every valid sample of `data` (a restart; module docs).

    **Arguments**

    - `est`: the `MLEEstimator` (its unknowns, measurement model and solver settings).
    - `data`: the readings, an `MLEData` (or a tuple of its fields).
    - `estimate0`: `(n,)` or `(4,)` an initial state, one of the starting points (with
      the estimator's nominal parameters); non-finite: at rest mid-edge.

    **Returns** an `MLEFit`. Pure and single-sample: vmap it over recordings.
    """
    data = _as_data(data)
    theta0 = initial_theta(est, _finite_start(est, estimate0))
    t1 = data.times[-1]
    mask = jnp.ones(data.times.shape, bool)
    fit, grid_cost = _restart(est, data, mask, t1, theta0, est.final_iterations)
    cov, singular = _covariance(fit.jacobian)
    theta_std = jnp.where(
        singular, jnp.inf, jnp.sqrt(jnp.maximum(jnp.diag(jnp.where(singular, 0.0, cov)), 0.0))
    )
    states_std = _state_std(fit.sensitivity, cov)
    pose, pose_std = _pose(est, data.times, fit.states, fit.sensitivity, cov)
    used = _num_residuals(est, data)
    log_evidence = _log_evidence(est, fit, cov, singular)
    return MLEFit(
        theta=fit.theta,
        theta_std=theta_std,
        covariance=cov,
        states=fit.states,
        states_std=states_std,
        pose=pose,
        pose_std=pose_std,
        cost=fit.cost,
        num_residuals=used,
        log_evidence=log_evidence,
        start_cost=grid_cost,
        status=_fit_status(est, fit, singular),
    )


def mle_information(est: MLEEstimator, data: MLEData, theta: Array) -> tuple[Array, Array]:
    r"""The Fisher information of θ and the Cramér–Rao standard deviations of the states.

    **Arguments:** `est` (the `MLEEstimator`: its unknowns and noise model), `data`
    (`MLEData`), `theta` `(P,)` the point (e.g. `initial_theta(est, true_x0)`).

    For Gaussian readings the information of the data `data` (its times and `valid`
    masks; the readings' values do not enter) about θ is $F = J^\top J$ with $J$ the
    whitened residuals' Jacobian at `theta` (e.g. the truth). Any unbiased estimate of
    the state at the sample times has a standard deviation of at least
    $\sqrt{\operatorname{diag}(S F^{-1} S^\top)}$, with $S = \partial x(t_i)/\partial\theta$.

    **Returns** `(F (P, P), std (K, 4))`; `std` is inf where $F$ is singular.
    """
    data = _as_data(data)
    mask = jnp.ones(data.times.shape, bool)

    def outputs(q):
        r, (states, _) = _residual(
            est, q, data._replace(s=jnp.zeros_like(data.s)), mask, data.times[-1]
        )
        return r, states

    J, S = jax.jacfwd(outputs)(jnp.asarray(theta, dtype=float))
    cov, _ = _covariance(J)
    return J.T @ J, _state_std(S, cov)


def _num_residuals(est: MLEEstimator, data: MLEData) -> Array:
    """The number of readings that enter the likelihood (a force reading counts 2)."""
    count = jnp.zeros((), jnp.int32)
    if est.measurement in ("angle", "both"):
        count = count + jnp.sum(data.valid)
    if est.measurement in ("force", "both"):
        raw_valid = data.valid if data.raw_valid is None else data.raw_valid
        count = count + 2 * jnp.sum(raw_valid)
    if est.offset_prior is not None:
        count = count + 2
    if est.s0_prior is not None:
        count = count + 1
    return count


def _as_data(data) -> MLEData:
    if not isinstance(data, MLEData):
        data = MLEData(*data)
    times = jnp.asarray(data.times, dtype=float)
    raw = None if data.raw is None else jnp.asarray(data.raw, dtype=float)
    return MLEData(
        times,
        jnp.asarray(data.s, dtype=float),
        jnp.asarray(data.valid, bool),
        raw,
        None if data.raw_valid is None else jnp.asarray(data.raw_valid, bool),
    )


def _finite_start(est: MLEEstimator, estimate0: Array) -> Array:
    """`estimate0` as an `(n,)` state; a non-finite one becomes at rest mid-edge."""
    x = jnp.asarray(estimate0, dtype=float)[: est.order]
    mid = 0.5 * (est.system.u_lo + est.system.u_hi)
    rest = _rest_state(est, est.system.finger_radius * jnp.pi / 2, mid)
    return jnp.where(jnp.all(jnp.isfinite(x)), x, rest)


def update_indices(est: MLEEstimator, num_samples: int) -> np.ndarray:
    """The sample index of each on-line update: every `update_interval` samples, and the
    last sample (static)."""
    step = est.update_interval
    count = max(1, -(-(num_samples - 1) // step))
    return np.minimum(step * np.arange(1, count + 1), num_samples - 1)


def _num_solves(est: MLEEstimator, restart: np.ndarray) -> int:
    """Model solves of an on-line run: each start of a restart evaluates its start and
    one candidate per step, as does each warm update; plus the prior's solve."""
    restarts = int(np.sum(restart))
    warm = restart.size - restarts
    per_restart = est.starts + (REFINED_MINIMA + 1) * (est.restart_iterations + 1)
    final = (REFINED_MINIMA + 1) * (est.final_iterations - est.restart_iterations)
    return restarts * per_restart + final + warm * (est.iterations + 1) + 1


class MLEDetails(NamedTuple):
    """The MLE's own diagnostics of an on-line run (`EstimatorRun.details`).

    - `theta`, `theta_std`: the last update's estimate of θ and its standard errors.
    - `update_index`: `(U,)` the sample index of each update; `update_theta`: `(U, P)`
      the estimate after each; `update_cost`: `(U,)` its χ²; `update_log_evidence`:
      `(U,)` its Laplace log-evidence (`mle_edge_bank`); `update_status`: `(U,)`
      `MLEStatus` flags.
    - `edge_probabilities`: `(E,)` the posterior of each hypothesised edge at the last
      update (`MLEEstimator.edges`), or None for a known edge.
    """

    theta: Array
    theta_std: Array
    update_index: Array
    update_theta: Array
    update_cost: Array
    update_log_evidence: Array
    update_status: Array
    edge_probabilities: Array | None = None


def mle_estimate(est: MLEEstimator, data: MLEData, estimate0: Array) -> EstimatorRun:
    """On-line maximum-likelihood estimates at every sample of `data` (module docs).

    **Arguments:** `est` (the `MLEEstimator`), `data` (`MLEData`), `estimate0` `(n,)`
    the initial estimate: the model is run from it until the first update, and it is
    a starting point of the first restart.

    With `est.edges`, the edge bank on-line: one run per hypothesised edge (vmapped,
    each started at rest mid-edge), and at each sample the run of the edge with the
    highest Laplace evidence at the latest update; `EstimatorRun.edge` is the edge
    chosen at the end, `details.edge_probabilities` the posterior there. Otherwise:

    Updates at `update_indices`: each fits the samples up to its index (a restart at
    the first, at updates 2ᵏ and at the last; otherwise `iterations` steps from the
    previous solution) and predicts to the next update. Returns an `EstimatorRun`
    with the estimates `(K, 4)`, their standard errors `std` (the delta method on
    each update's Laplace covariance), `MLEStatus` flags in `flags` (of the last
    update, plus `FAILED` if any update failed), and `MLEDetails`. Pure and
    single-sample: vmap it over trials.
    """
    if est.contact == "coulomb" and est.online == "refit":
        raise InputError(
            "mle.contact: the refit on-line updates need contact 'frictionless' or "
            "'rolling'; update Coulomb contact with online='linearised', or fit it with "
            "pushjax.mle_fit or pushjax.mle_edge_bank"
        )
    data = _as_data(data)
    if est.edges is not None:
        return _bank_estimate(est, data)
    return _online_run(est, data, estimate0)


def _online(est: MLEEstimator, data: MLEData, estimate0: Array) -> EstimatorRun:
    """`mle_estimate` on the known edge `est.system.edge` (whatever `est.edges` says)."""
    K = data.times.shape[0]
    idx = update_indices(est, K)
    U = idx.shape[0]
    step = est.update_interval
    restart = np.isin(np.arange(U), _restart_updates(U))
    x0 = _finite_start(est, estimate0)
    theta0 = initial_theta(est, x0)
    sample = jnp.arange(K)
    ahead = np.minimum(idx + step, K - 1)

    def update(carry, xs):
        theta, lam, last_ok = carry
        j, j_ahead, is_restart, iterations = xs
        mask = sample <= j
        t1 = data.times[j_ahead]
        fit = jax.lax.cond(
            is_restart,
            lambda: _restart(est, data, mask, t1, theta, iterations)[0],
            lambda: _steps(est, data, mask, t1, theta, lam, est.iterations),
        )
        cov, singular = _covariance(fit.jacobian)
        pad = jnp.concatenate([fit.states, jnp.broadcast_to(fit.states[-1], (step, 4))])
        sens = jnp.concatenate(
            [
                fit.sensitivity,
                jnp.broadcast_to(fit.sensitivity[-1], (step, *fit.sensitivity.shape[1:])),
            ]
        )
        states = jax.lax.dynamic_slice_in_dim(pad, j, step)
        std = _state_std(jax.lax.dynamic_slice_in_dim(sens, j, step), cov)
        status = _fit_status(est, fit, singular)
        # A failed update keeps the previous solution (and its damping).
        new_theta = jnp.where(fit.ok, fit.theta, theta)
        new_lam = jnp.where(fit.ok, jnp.where(is_restart, lam, fit.damping), lam)
        out = (
            states,
            std,
            new_theta,
            jnp.where(fit.ok, jnp.sqrt(jnp.diag(jnp.where(singular, jnp.inf, cov))), jnp.inf),
            fit.cost,
            _log_evidence(est, fit, cov, singular),
            status,
            fit.ok,
        )
        return (new_theta, new_lam, fit.ok), out

    carry0 = (theta0, est.damping, jnp.asarray(True))
    # The last update is the all-samples fit: its restart takes `final_iterations`.
    iterations = np.where(np.arange(U) == U - 1, est.final_iterations, est.restart_iterations)
    xs = (jnp.asarray(idx), jnp.asarray(ahead), jnp.asarray(restart), jnp.asarray(iterations))
    _, (states_u, std_u, thetas, theta_std, costs, log_z, status_u, oks) = jax.lax.scan(
        update, carry0, xs
    )
    # The prior: the model run from the initial estimate, before the first update.
    prior_states, _, _, _, prior_ok = _model(est, theta0, data.times, data.times[idx[0]])
    which = jnp.searchsorted(jnp.asarray(idx), sample, side="right") - 1
    offset = sample - jnp.asarray(idx)[jnp.maximum(which, 0)]
    from_update = states_u[jnp.maximum(which, 0), jnp.clip(offset, 0, step - 1)]
    std_update = std_u[jnp.maximum(which, 0), jnp.clip(offset, 0, step - 1)]
    before = (which < 0)[:, None]
    states = jnp.where(before, prior_states, from_update)
    std = jnp.where(before, jnp.inf, std_update)
    any_failed = ~jnp.all(oks) | ~prior_ok
    # Estimates of a failed update hold its previous solution's prediction: mark FAILED.
    flags = status_u[-1] | jnp.where(any_failed, int(MLEStatus.FAILED), 0)
    finite = jnp.all(jnp.isfinite(states))
    states = jnp.where(finite, states, 0.0)
    failed = any_failed | ~finite
    return EstimatorRun(
        states=states,
        status=jnp.where(failed, int(EstimatorStatus.FAILED), 0).astype(jnp.int32),
        flags=(flags | jnp.where(failed, int(MLEStatus.FAILED), 0)).astype(jnp.int32),
        num_steps=jnp.asarray(_num_solves(est, restart), jnp.int32),
        details=MLEDetails(
            theta=thetas[-1],
            theta_std=theta_std[-1],
            update_index=jnp.asarray(idx),
            update_theta=thetas,
            update_cost=costs,
            update_log_evidence=log_z,
            update_status=status_u,
        ),
        std=std,
    )


def _online_run(est: MLEEstimator, data: MLEData, estimate0: Array) -> EstimatorRun:
    """`mle_estimate` on the known edge `est.system.edge`, updated as `est.online` says."""
    if est.online == "linearised":
        return _linearised(est, data, estimate0)
    return _online(est, data, estimate0)


def _restart_updates(num_updates: int) -> np.ndarray:
    """The on-line updates that restart (refit) or re-linearise (linearised): the first,
    those numbered 2ᵏ − 1 and the last (static)."""
    U = num_updates
    return np.array([k for k in range(U) if k == 0 or k == U - 1 or (k + 1) & k == 0])


def _residual_samples(est: MLEEstimator, K: int) -> np.ndarray:
    """The sample index of each entry of `_residual`'s r (static): angle readings one per
    sample, force readings two, and -1 for the priors' (always counted)."""
    parts = []
    if est.measurement in ("angle", "both"):
        parts.append(np.arange(K))
    if est.measurement in ("force", "both"):
        parts.append(np.repeat(np.arange(K), 2))
    if est.offset_prior is not None:
        parts.append(np.full(2, -1))
    if est.s0_prior is not None:
        parts.append(np.full(1, -1))
    return np.concatenate(parts)


def _linearisation(est: MLEEstimator, data: MLEData, theta: Array, t1):
    """The model linearised at θ: `(r, J, states, sensitivity, ok)`, the whitened
    residuals of every sample `(M,)` (0 where invalid) and their Jacobian `(M, P)`, the states
    `(K, 4)` and their sensitivities `(K, 4, P)`, solved on `[0, t1]` (one forward-mode
    pass through one solve)."""
    mask = jnp.ones(data.times.shape[0], bool)

    def f(q):
        r, (states, ok) = _residual(est, q, data, mask, t1)
        return (r, states), (r, states, ok)

    (J, S), (r, states, ok) = jax.jacfwd(f, has_aux=True)(theta)
    # Only the solve decides `ok`: a non-finite reading spoils the updates from its
    # sample on (through the cumulative sums), never the earlier ones.
    ok = ok & jnp.all(jnp.isfinite(states)) & jnp.all(jnp.isfinite(S))
    return r, jnp.where(ok, J, 0.0), states, jnp.where(ok, S, 0.0), ok


def _linearised(est: MLEEstimator, data: MLEData, estimate0: Array) -> EstimatorRun:
    r"""`mle_estimate` by linearised updates (`online="linearised"`; module docs).

    At the re-linearisation updates (updates 2ᵏ − 1 up to half the data, and the last)
    θ_lin is the latest estimate (at the first `LINEARISED_RESTARTS` of them, the
    lowest cost of it and a restart's grid, on the data up to the third of them), and
    one forward-mode solve gives the
    residuals $r_i$ and Jacobian $J_i$ of every sample at θ_lin, up to the horizon of
    the next re-linearisation. Each update k until then is the Gauss–Newton step
    $\hat	heta_k = 	heta_	ext{lin} - H_k^{-1} b_k$ with
    $H_k = \sum_{i \le j_k} J_i^	op J_i$, $b_k = \sum_{i \le j_k} J_i^	op r_i$
    (cumulative sums; a tiny Marquardt damping keeps an early, nearly singular $H_k$
    finite), projected into the box, and its covariance is $H_k^{-1}$. Its states are
    the linearised model $x_	ext{lin}(t) + S(t)(\hat	heta_k - 	heta_	ext{lin})$.
    """
    K = data.times.shape[0]
    idx = update_indices(est, K)
    U = idx.shape[0]
    step = est.update_interval
    levels = np.array([k for k in _restart_updates(U) if 2 * k <= U - 1 or k == U - 1])
    ends = np.append(levels[1:], U)
    restarts = min(LINEARISED_RESTARTS, levels.size)
    prefix_len = int(min(K, idx[levels[restarts - 1]] + step + 1))
    prefix = MLEData(*(None if a is None else a[:prefix_len] for a in data))
    samples_of = jnp.asarray(_residual_samples(est, K))
    sample = jnp.arange(K)
    idx_j = jnp.asarray(idx)
    which = jnp.searchsorted(idx_j, sample, side="right") - 1  # the update of each sample
    x0 = _finite_start(est, estimate0)
    theta0 = initial_theta(est, x0)
    P = theta0.shape[0]

    coulomb = est.contact == "coulomb"

    def horizon_time(times, h):
        # Coulomb contact simulates on the data's own grid, to its end (`_model`).
        return times[-1] if coulomb else times[h]

    def restart(theta, j0):
        # The lowest of the grid's and θ's costs (vmapped, no derivatives); the
        # re-linearisation's Gauss–Newton step then refines it.
        mask = jnp.arange(prefix_len) <= j0
        t1 = horizon_time(prefix.times, jnp.minimum(j0 + step, prefix_len - 1))
        points = _starts(est, prefix, theta)
        cost = jax.vmap(lambda q: _profiled_cost(est, prefix, mask, t1, q))(points)
        best = jnp.argmin(jnp.where(jnp.isnan(cost), jnp.inf, cost))
        return jnp.where(jnp.isfinite(cost[best]), points[best], theta)

    def level(carry, xs):
        theta, out = carry
        number, k0, k1 = xs
        theta_lin = jax.lax.cond(number < restarts, restart, lambda t, _: t, theta, idx_j[k0])
        t1 = horizon_time(data.times, jnp.minimum(idx_j[k1 - 1] + step, K - 1))
        r, J, states, S, ok = _linearisation(est, data, theta_lin, t1)
        # Per-sample sums of JᵀJ, Jᵀr and r², then cumulative: H_k, b_k, c_k at each update.
        seg = samples_of + 1
        H = jnp.cumsum(jax.ops.segment_sum(J[:, :, None] * J[:, None, :], seg, K + 1), axis=0)
        b = jnp.cumsum(jax.ops.segment_sum(J * r[:, None], seg, K + 1), axis=0)
        c = jnp.cumsum(jax.ops.segment_sum(r * r, seg, K + 1), axis=0)
        H, b, c = H[idx_j + 1], b[idx_j + 1], c[idx_j + 1]
        steps = jax.vmap(lambda h, g: marquardt_step(h, g, LINEARISED_DAMPING))(H, b)
        thetas = jax.vmap(lambda d: _project(est, theta_lin + d))(steps)
        delta = thetas - theta_lin
        cost = c + 2.0 * jnp.einsum("up,up->u", b, delta)
        cost = cost + jnp.einsum("up,upq,uq->u", delta, H, delta)
        cov, singular = jax.vmap(_inverse_information)(H)
        good = ok & jnp.all(jnp.isfinite(thetas), axis=1) & jnp.isfinite(cost)
        mine = (jnp.arange(U) >= k0) & (jnp.arange(U) < k1)
        # A failed re-linearisation keeps the estimate it started from.
        thetas = jnp.where(good[:, None], thetas, theta_lin)
        delta = jnp.where(good[:, None], delta, 0.0)
        theta_std = jnp.where(
            good[:, None],
            jnp.sqrt(jnp.diagonal(jnp.where(singular[:, None, None], jnp.inf, cov), 0, 1, 2)),
            jnp.inf,
        )
        status = jax.vmap(lambda t, g, sg: _status(est, t, g, sg))(thetas, good, singular)
        log_z = jax.vmap(lambda cst, g, cv, sg: _laplace_log_evidence(est, cst, g, cv, sg))(
            cost, good, cov, singular
        )
        u = jnp.maximum(which, 0)
        covered = (which >= k0) & (which < k1)
        x = states + jnp.einsum("kip,kp->ki", S, delta[u])
        std = jax.vmap(_state_std)(S, cov[u])
        std = jnp.where(good[u][:, None], std, jnp.inf)
        new = dict(
            states=jnp.where(covered[:, None], x, out["states"]),
            std=jnp.where(covered[:, None], std, out["std"]),
            theta=jnp.where(mine[:, None], thetas, out["theta"]),
            theta_std=jnp.where(mine[:, None], theta_std, out["theta_std"]),
            cost=jnp.where(mine, jnp.where(good, cost, jnp.inf), out["cost"]),
            log_z=jnp.where(mine, log_z, out["log_z"]),
            status=jnp.where(mine, status, out["status"]),
            ok=jnp.where(mine, good, out["ok"]),
        )
        return (thetas[k1 - 1], new), None

    out0 = dict(
        states=jnp.zeros((K, 4)),
        std=jnp.full((K, 4), jnp.inf),
        theta=jnp.zeros((U, P)),
        theta_std=jnp.full((U, P), jnp.inf),
        cost=jnp.full(U, jnp.inf),
        log_z=jnp.full(U, -jnp.inf),
        status=jnp.zeros(U, jnp.int32),
        ok=jnp.zeros(U, bool),
    )
    xs = (jnp.arange(levels.size), jnp.asarray(levels), jnp.asarray(ends))
    (_, out), _ = jax.lax.scan(level, (theta0, out0), xs)
    # The prior: the model run from the initial estimate, before the first update.
    prior_states, _, _, _, prior_ok = _model(
        est, theta0, data.times, horizon_time(data.times, idx[0])
    )
    before = (which < 0)[:, None]
    states = jnp.where(before, prior_states, out["states"])
    std = jnp.where(before, jnp.inf, out["std"])
    any_failed = ~jnp.all(out["ok"]) | ~prior_ok
    flags = out["status"][-1] | jnp.where(any_failed, int(MLEStatus.FAILED), 0)
    finite = jnp.all(jnp.isfinite(states))
    states = jnp.where(finite, states, 0.0)
    failed = any_failed | ~finite
    per_restart = _s0_shifts(est).shape[0] * est.starts + 1
    return EstimatorRun(
        states=states,
        status=jnp.where(failed, int(EstimatorStatus.FAILED), 0).astype(jnp.int32),
        flags=(flags | jnp.where(failed, int(MLEStatus.FAILED), 0)).astype(jnp.int32),
        num_steps=jnp.asarray(levels.size + restarts * per_restart + 1, jnp.int32),
        details=MLEDetails(
            theta=out["theta"][-1],
            theta_std=out["theta_std"][-1],
            update_index=idx_j,
            update_theta=out["theta"],
            update_cost=out["cost"],
            update_log_evidence=out["log_z"],
            update_status=out["status"],
        ),
        std=std,
    )


def _posterior(log_z: Array) -> Array:
    """Softmax of log-evidences over the leading axis; uniform if none is finite."""
    finite = jnp.isfinite(log_z)
    top = jnp.max(jnp.where(finite, log_z, -jnp.inf), axis=0)
    top = jnp.where(jnp.isfinite(top), top, 0.0)
    weights = jnp.where(finite, jnp.exp(log_z - top), 0.0)
    total = jnp.sum(weights, axis=0)
    uniform = jnp.full_like(log_z, 1.0 / log_z.shape[0])
    return jnp.where(total > 0, weights / jnp.where(total > 0, total, 1.0), uniform)


def _bank_estimate(est: MLEEstimator, data: MLEData) -> EstimatorRun:
    """The on-line edge bank (see `mle_estimate`)."""
    index = jnp.asarray(est.edges)
    start = jnp.full(est.order, jnp.nan)  # at rest mid-edge (`_finite_start`)
    runs = jax.vmap(
        lambda e: _online_run(eqx.tree_at(lambda x: x.system.edge, est, e), data, start)
    )(index)
    probabilities = _posterior(runs.details.update_log_evidence)  # (E, U)
    best = jnp.argmax(probabilities, axis=0)  # (U,)
    idx = runs.details.update_index[0]
    sample = jnp.arange(data.times.shape[0])
    which = jnp.searchsorted(idx, sample, side="right") - 1
    # Before the first update the edges are equally likely: the first listed is shown.
    chosen = jnp.where(which < 0, 0, best[jnp.maximum(which, 0)])
    final = best[-1]
    return EstimatorRun(
        states=runs.states[chosen, sample],
        status=runs.status[final],
        flags=runs.flags[final],
        num_steps=jnp.sum(runs.num_steps),
        details=runs.details._replace(
            theta=runs.details.theta[final],
            theta_std=runs.details.theta_std[final],
            edge_probabilities=probabilities[:, -1],
        ),
        std=runs.std[chosen, sample],
        edge=index[final].astype(jnp.int32),
    )


def _checked_edges(system: PushSystem, edges) -> tuple[int, ...]:
    """The edges of `edges` (`"auto"` or indices), checked against `pushable_edges`.

    Under `jit` the polygon is traced and cannot be checked: explicit indices are then
    taken as given (check them outside, as `MLEEstimator(edges=...)` does), and
    `"auto"` raises.
    """
    try:
        available = pushable_edges(system)
    except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
        if isinstance(edges, str):
            raise InputError(
                "mle.edges: 'auto' needs a concrete polygon; under jit pass the edge "
                "indices (pushjax.pushable_edges(system), computed outside)"
            ) from None
        return tuple(int(e) for e in edges)
    if isinstance(edges, str):
        if edges != "auto":
            raise InputError(f"mle.edges: must be 'auto' or edge indices, got {edges!r}")
        return available
    edges = tuple(edges)
    if not edges:
        raise InputError("mle.edges: no edge to hypothesise")
    for e in edges:
        if isinstance(e, bool) or not isinstance(e, (int, np.integer)) or e not in available:
            raise InputError(
                f"mle.edges: {e!r} is not a pushable edge of the object; choose from {available}"
            )
    if len(set(edges)) != len(edges):
        raise InputError(f"mle.edges: edges repeat in {edges}")
    return tuple(int(e) for e in edges)


class EdgeBank(NamedTuple):
    """The result of `mle_edge_bank`: one `MLEFit` per hypothesised contact edge.

    - `edges`: `(E,)` the edge indices hypothesised.
    - `probabilities`: `(E,)` their posterior probabilities (Laplace evidence, equal
      prior per edge).
    - `best`: the most probable edge (an edge index, not a position in `edges`).
    - `fits`: the `MLEFit`s, with a leading `(E,)` axis.
    """

    edges: Array
    probabilities: Array
    best: Array
    fits: MLEFit


def pushable_edges(system: PushSystem) -> tuple[int, ...]:
    """The edges of `system.polygon` a finger can push: those with the centroid strictly
    inside (d > 0), as `pushjax.PushSystem` requires. Returns a tuple of indices (static)."""
    polygon = system.polygon
    d = np.asarray(polygon.edge_distance)
    return tuple(int(e) for e in np.flatnonzero(d > 1e-12 * float(polygon.circumradius)))


def mle_edge_bank(est: MLEEstimator, data: MLEData, edges=None) -> EdgeBank:
    r"""Fit every hypothesised contact edge (vmapped) and weigh them by their evidence.

    Each edge $e$ gets the maximum-likelihood fit `mle_fit` of `est` with
    `system.edge = e`, started from rest mid-edge. Its Laplace evidence is
    $\log p(D \mid e) \approx -\tfrac12\chi^2_{\min} + \tfrac P2\log 2\pi +
    \tfrac12\log\det\Sigma - \log\ell_e$, with a uniform prior of $u_0$ on the edge's
    length $\ell_e$ and priors common to all edges for the other unknowns, and the
    posterior is its softmax over the edges (equal prior odds). The Laplace evidence
    rather than BIC, because BIC drops the prior volume $\ell_e$ and $\det\Sigma$,
    which differ between edges with the same number of unknowns.

    **Arguments:** `est` (the `MLEEstimator`; its `system.edge` is replaced), `data`
    (`MLEData`), `edges` the edge indices to hypothesise (default: every pushable
    edge, `pushable_edges`). A bad index raises `pushjax.InputError`. Pure apart from that
    check: vmap it over recordings.
    """
    edges = _checked_edges(est.system, "auto" if edges is None else edges)
    data = _as_data(data)
    index = jnp.asarray(edges)
    start = jnp.full(est.order, jnp.nan)  # at rest mid-edge (`_finite_start`)

    def fit_edge(e):
        return mle_fit(eqx.tree_at(lambda x: x.system.edge, est, e), data, start)

    return edge_bank(index, jax.vmap(fit_edge)(index))


def edge_bank(edges, fits: MLEFit) -> EdgeBank:
    """The `EdgeBank` of per-edge fits already made: `edges` `(E,)` the edge indices and
    `fits` their `MLEFit`s stacked on a leading `(E,)` axis, weighed by their Laplace
    evidence as `mle_edge_bank` does (softmax; uniform if none is finite)."""
    index = jnp.asarray(edges)
    probabilities = _posterior(fits.log_evidence)
    return EdgeBank(
        edges=index,
        probabilities=probabilities,
        best=index[jnp.argmax(probabilities)],
        fits=fits,
    )
