r"""The Gauthier–Hammouri–Othman (GHO) observer for the disk–polygon push (docs/model.md).

**Observer** (the paper's (11) and (13)). With the plant's vector field $f$ and the
measured contact coordinate $s$ on the finger,

$$\dot{\hat x} = f(\hat x;\, v_F, a_F)
  - \Big[\frac{\partial\Phi}{\partial x}(\hat x)\Big]^{-1} S_\infty^{-1}C^\top\,(\hat s - s),
  \qquad \Phi(x) = (s, L_f s, \dots, L_f^{n-1} s),$$

with $S_\infty^{-1}C^\top = (\binom{n}{k}\lambda^k)_k$ (`pushjax.gho_gain`). Two variants:

| contact | state $x$ | $n$ | $\Phi$ |
|---|---|---|---|
| frictionless | $(s, u, \omega, v_T)$ | 4 | $(s,\ r\omega,\ r\dot\omega,\ r\ddot\omega)$ |
| rolling | $(s, u, \omega)$ | 3 | $(s,\ r\omega,\ r\dot\omega)$ |

(for rolling, $v_T = v_{FT} + d\,\omega$ is no state). $L_f$ is taken along the field
with the known finger inputs frozen at the current time $t$: $v_F(t)$, and
`map_inputs="drift"` (default, the paper's (13), where $a_F$ enters as an input field
outside $\Phi$) takes $a_F = 0$ in $\Phi$, while `map_inputs="current"` uses $a_F(t)$.
The observer's own drift always uses the true $v_F(t)$, $a_F(t)$.

**Derivatives.** Since the field's first row is $\dot s = r\omega$ exactly in every
mode, $L_f^k s = r\,L_f^{k-1}\omega$: $\Phi = (s,\ r\omega,\ r f_\omega,\
r\,\mathrm{D}f_\omega[f])$, with the last Lie derivative a `jax.jvp` along $f$ (one
level of forward differentiation fewer per row than nesting `pushjax.lie_derivatives`
from $s$, which gives the same map and which the observability module uses), and
$\partial\Phi/\partial x$ from `jax.jacfwd`, through the plant's own vector fields
(`pushjax.frictionless_vector_field`, `pushjax.rolling_vector_field`) with support
friction replaced by its exact second-order Taylor model at $\hat x$
(`pushjax._friction_jet`): exact at the point, and far cheaper to differentiate.

**The solve and its guard.** $\Phi_1 = s$ and $\Phi_2 = r\omega$ (since $\dot s = r\omega$
in every mode), so the first two rows of $\partial\Phi/\partial x$ are $e_s$ and
$r e_\omega$ and the correction $\delta$ of $\partial\Phi/\partial x\,\delta = b$,
$b = S_\infty^{-1}C^\top e$, is $\delta_s = b_1$, $\delta_\omega = b_2/r$, and the reduced
system $B\,\delta_f = b_{3:} - (\ldots)$ for the free coordinates $f$ ($u, v_T$
frictionless; $u$ rolling). The set where $\partial\Phi/\partial x$ is singular is exactly
where $B$ is. It is solved in the GHO's natural scaling (rows of $\Phi_k$ times
$\lambda^{-(k-1)}$, $v_T$ in units of
$\lambda r$), where $\hat B$ is dimensionless and $O(1)$, with $\sigma = \sigma_{\min}(\hat B)$
its distance to singularity:

$$\hat\delta_f = (\hat B^\top \hat B + \mu^2 I)^{-1}\hat B^\top \hat b.$$

- `inverse="plain"`: $\mu = $ `guard` (default 1e-8): the exact inverse, to a relative
  $(\mu/\sigma)^2$, and finite when $\hat B$ is singular. Near the singular set the
  correction grows like $1/\sigma$ and, from one side, drives $\sigma$ to 0 in finite
  time (an impasse point of the ODE): the plain observer is then undefined, and a
  trial that reaches $\sigma <$ `singular` (default 1e-3) stops there with status
  `SINGULAR` (a fixed-step integrator would silently jump over it).
- `inverse="damped"`: Nakamura–Hanafusa selective damping (the singularity-robust
  inverse of robot kinematics), $\mu^2 = \mu_g^2 + \mu_0^2\,(1 - (\sigma/\varepsilon)^2)_+$:
  identical to the plain observer wherever $\sigma \ge \varepsilon$, and bounded by
  $|\hat b|/(2\mu_0)$ near the singular set. Defaults $\varepsilon = \mu_0 = 0.05$.

The observer never divides by zero; a trajectory that still fails (non-finite state
or too many steps) is reported by the caller's status (`pushjax.gho_trial`).

Source: J.-P. Gauthier, H. Hammouri, S. Othman, "A simple observer for nonlinear
systems: applications to bioreactors", IEEE TAC 37(6), 1992; Jia and Erdmann,
ICRA 1998, Section 4; Y. Nakamura, H. Hanafusa, "Inverse kinematic solutions with
singularity robustness", J. Dyn. Sys. Meas. Control 108, 1986.
"""

from __future__ import annotations

import enum
from typing import ClassVar, NamedTuple

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp

from .._errors import InputError
from .._model._dynamics import (
    finger_in_contact_frame,
    frictionless_vector_field,
    rolling_vector_field,
    world_pose,
)
from .._model._friction_jet import FrictionJet, friction_jet
from .._model._push import Push, finger_motion, jump_times
from .._model._system import PushSystem, known_contact
from .._types import Array
from ._base import AbstractContinuousObserver, EstimatorStatus, positive_number
from ._gain import gho_gain

__all__ = [
    "GHOCorrection",
    "GHOObserver",
    "GHOState",
    "GHOStatus",
    "gho_correction",
    "gho_init",
    "gho_step",
    "gho_vector_field",
    "observer_map",
    "observer_map_jacobian",
    "perceived_pose",
]

INVERSES = ("plain", "damped")


class GHOStatus(enum.IntFlag):
    """The GHO observer's own per-run flags (combined with `|`; 0 is a clean run).

    `SINGULAR`, `FAILED` and `ESCAPED` have the values of the neutral
    `pushjax.EstimatorStatus` flags; `NEAR_SINGULAR` and `GUARDED` are the GHO's own
    diagnostics (see each member's comment). `label` joins the set flags' names.
    """

    OK = 0
    NEAR_SINGULAR = 1  # σ_min(B̂) fell below `near_singular` at some time
    SINGULAR = 2  # plain inverse: σ reached `singular`, where the observer is undefined
    GUARDED = 4  # damped inverse: σ fell below ε, so the damping acted
    FAILED = 8  # non-finite estimate, or the solver gave up (too many steps)
    ESCAPED = 16  # the estimate û ran off the edge (see `pushjax.ESCAPE_EDGES`); stopped

    @property
    def label(self) -> str:
        return "|".join(f.name.lower() for f in GHOStatus if f and f in self) or "ok"


class GHOObserver(AbstractContinuousObserver):
    """Parameters of the GHO observer (an immutable pytree; see the module docs).

    **Arguments**

    - `system`: the `pushjax.PushSystem` (object, edge, finger, friction).
    - `push`: the known finger motion, a `pushjax.Push`.
    - `lam`: λ ≥ 0 (1/s), the observer's rate (the paper uses 5 and 10); 0 is the zero
      gain (an open-loop copy of the plant).
    - `contact`: `"frictionless"` (n = 4) or `"rolling"` (n = 3); default from
      `system.contact_mu` (0 → frictionless, inf → rolling).
    - `inverse`: `"plain"` (default) or `"damped"` (selective damping near the
      singular set).
    - `map_inputs`: `"drift"` (default, the paper's (13): a_F = 0 inside Φ) or
      `"current"` (a_F(t) inside Φ).
    - `guard`: μ_g, the Tikhonov floor of the plain inverse (default 1e-8).
    - `damping`, `damping_threshold`: μ₀ and ε of the damped inverse (default 0.05).
    - `near_singular`: σ_min(B̂) below which a trial is flagged `NEAR_SINGULAR`
      (default 0.02).
    - `singular`: σ_min(B̂) at which the plain observer is taken to have reached the
      singular set (default 1e-3; see the module docs).
    """

    system: PushSystem
    push: Push
    lam: Array
    guard: Array
    damping: Array
    damping_threshold: Array
    near_singular: Array
    singular: Array
    contact: str = eqx.field(static=True)
    inverse: str = eqx.field(static=True)
    map_inputs: str = eqx.field(static=True)

    def __init__(
        self,
        system: PushSystem,
        push: Push,
        lam=10.0,
        *,
        contact: str | None = None,
        inverse: str = "plain",
        map_inputs: str = "drift",
        guard=1e-8,
        damping=0.05,
        damping_threshold=0.05,
        near_singular=0.02,
        singular=1e-3,
    ):
        contact = known_contact(system, contact, "observer.contact", "the GHO observer")
        if inverse not in INVERSES:
            raise InputError(f"observer.inverse: must be one of {INVERSES}, got {inverse!r}")
        if map_inputs not in ("drift", "current"):
            raise InputError(
                f"observer.map_inputs: must be 'drift' or 'current', got {map_inputs!r}"
            )
        self.system = system
        self.push = push
        self.lam = jnp.asarray(positive_number(lam, "observer.lambda", allow_zero=True))
        self.guard = jnp.asarray(positive_number(guard, "observer.guard"))
        self.damping = jnp.asarray(positive_number(damping, "observer.damping"))
        self.damping_threshold = jnp.asarray(
            positive_number(damping_threshold, "observer.damping_threshold")
        )
        self.near_singular = jnp.asarray(positive_number(near_singular, "observer.near_singular"))
        self.singular = jnp.asarray(positive_number(singular, "observer.singular"))
        self.contact = contact
        self.inverse = inverse
        self.map_inputs = map_inputs

    @property
    def order(self) -> int:
        """n: 4 for frictionless contact, 3 for rolling."""
        return 4 if self.contact == "frictionless" else 3

    @property
    def gain(self) -> Array:
        """$S_\\infty^{-1}C^\\top$, `(n,)`."""
        return gho_gain(self.order, self.lam)

    @property
    def guard_threshold(self) -> Array:
        """σ of the guard event: `singular` (plain, `SINGULAR`) or ε (damped, `GUARDED`)."""
        if self.inverse == "damped":
            return self.damping_threshold
        return self.singular

    @property
    def guard_flag(self) -> GHOStatus:
        """The flag the guard event sets: `GUARDED` (damped) or `SINGULAR` (plain)."""
        return GHOStatus.GUARDED if self.inverse == "damped" else GHOStatus.SINGULAR

    # -- the estimator interface (`pushjax.AbstractContinuousObserver`) --

    name: ClassVar[str] = "gho"
    #: The diagnostic integrals: time near the singular set, time past the guard.
    num_diagnostics: ClassVar[int] = 2

    def for_trial(self, push: Push, lam) -> GHOObserver:
        """This observer with a trial's finger motion and rate λ (1/s)."""
        return eqx.tree_at(lambda o: (o.push, o.lam), self, (push, lam))

    def observer_field(self, t, x_hat, s):
        r"""$\dot{\hat x}$ (`gho_vector_field`) and the diagnostic integrands
        $(1 - \sigma/\theta)_+^2$ for θ = `near_singular` and the guard threshold: each
        positive iff σ = σ_min(B̂) is below θ (C¹ indicators to integrate)."""
        dx_hat, corr = gho_vector_field(self, t, x_hat, s)
        # With zero gain there is no correction, hence no singularity to report.
        active = self.lam > 0
        diagnostics = jnp.stack(
            [
                jnp.where(active, _below(corr.sigma, self.near_singular), 0.0),
                jnp.where(active, _below(corr.sigma, self.guard_threshold), 0.0),
            ]
        )
        return dx_hat, diagnostics

    def stop_condition(self, integrals):
        """Plain inverse: stop (`SINGULAR`) once the guard integral becomes positive."""
        if self.inverse != "plain":
            return None
        return integrals[1] - _TINY

    def run_flags(self, integrals, singular):
        """`GHOStatus` flags from the integrals; `SINGULAR` is also the neutral status."""
        guarded = (integrals[1] > 0) | singular
        flags = jnp.where(integrals[0] > 0, int(GHOStatus.NEAR_SINGULAR), 0)
        flags = flags | jnp.where(guarded, int(self.guard_flag), 0)
        plain = self.inverse == "plain"
        status = jnp.where(guarded & plain, int(EstimatorStatus.SINGULAR), 0)
        return status, flags

    def flag_names(self) -> dict[str, int]:
        """The flags counted in tables: `near_singular`, `guarded`."""
        return {
            "near_singular": int(GHOStatus.NEAR_SINGULAR),
            "guarded": int(GHOStatus.GUARDED),
        }


#: The guard integral is exactly 0 until σ drops below its threshold: any positive
#: value (past this round-off floor) means the observer got there.
_TINY = 1e-30


def _below(sigma, threshold) -> Array:
    """`(1 - σ/θ)₊²`: zero unless σ < θ, C¹ (a smooth indicator to integrate)."""
    return jnp.maximum(1.0 - sigma / threshold, 0.0) ** 2


def _field(obs: GHOObserver, x, v_F, a_F, friction=None):
    if obs.contact == "frictionless":
        return frictionless_vector_field(obs.system, x, v_F, a_F, friction=friction)[0]
    return rolling_vector_field(obs.system, x, v_F, a_F, friction=friction)[0]


def _jet(obs: GHOObserver, x, v_F) -> FrictionJet:
    """Friction jet at the state `x`: `z = (v_T, v_n, ω)` with `v_n = v_Fn - u ω`."""
    fin = finger_in_contact_frame(obs.system, x[0], v_F, jnp.zeros(2))
    u, omega = x[1], x[2]
    v_T = x[3] if obs.contact == "frictionless" else fin.v_FT + obs.system.d * omega
    return friction_jet(obs.system, v_T, fin.v_Fn - u * omega, omega)


def _inputs(obs: GHOObserver, t):
    _, v_F, a_F = finger_motion(obs.push, t)
    return v_F, a_F


def _map_and_jacobian(obs: GHOObserver, t, x):
    v_F, a_F = _inputs(obs, t)
    jet = _jet(obs, x, v_F)
    a_map = a_F if obs.map_inputs == "current" else jnp.zeros_like(a_F)
    r = obs.system.finger_radius

    def drift(y):
        return _field(obs, y, v_F, a_map, jet)

    def phi(y):
        # L_f s = r ω in every mode (the field's first row is r ω exactly), so
        # L_f^k s = r L_f^(k-1) ω: one jvp fewer per order than nesting from s.
        f = drift(y)
        rows = [y[0], r * y[2], r * f[2]]
        if obs.order == 4:
            rows.append(r * jax.jvp(lambda z: drift(z)[2], (y,), (f,))[1])
        return jnp.stack(rows)

    def with_value(y):
        value = phi(y)  # traced once, returned as output and as aux
        return value, value

    jac, value = jax.jacfwd(with_value, has_aux=True)(x)
    return value, jac, _field(obs, x, v_F, a_F, jet)


def observer_map(obs: GHOObserver, t, x) -> Array:
    r"""The observer's change of coordinates $\Phi(x) = (s, L_f s, \dots, L_f^{n-1} s)$.

    $L_f$ is the Lie derivative along the plant's vector field with the finger inputs
    frozen at time `t`: $v_F(t)$, and $a_F(t)$ with `map_inputs="current"` or $0$
    with `map_inputs="drift"` (the paper's (13)). Support friction is its exact
    second-order Taylor model at `x` (the module docs), so $\Phi(x)$ is exact. Since
    $\dot s = r\omega$ in every mode, $\Phi = (s, r\omega, r\dot\omega, r\ddot\omega)$
    (frictionless) or $(s, r\omega, r\dot\omega)$ (rolling).

    **Arguments:** `obs`, a `GHOObserver`; `t`, time, s; `x`, a state `(n,)`:
    `(s, u, ω, v_T)` frictionless or `(s, u, ω)` rolling (cm, cm, rad/s, cm/s).

    **Returns** $\Phi(x)$ `(n,)`; entry $k = 0..n-1$ is $L_f^k s$, in cm/s$^k$.
    """
    return _map_and_jacobian(obs, t, x)[0]


def observer_map_jacobian(obs: GHOObserver, t, x) -> tuple[Array, Array]:
    r"""$\Phi(x)$ and its Jacobian $\partial\Phi/\partial x$, in one pass.

    $\Phi$ as in `observer_map`; the Jacobian is `jax.jacfwd` of it (through the
    friction's Taylor model at `x`, exact there to the second derivatives that
    $\partial\Phi/\partial x$ needs for $n \le 4$). Its first two rows are $e_s$ and
    $r e_\omega$.

    **Arguments:** as `observer_map`.

    **Returns** `(phi, jacobian)`, shapes `(n,)` and `(n, n)`; `jacobian[k, i]` is
    $\partial L_f^k s / \partial x_i$, in cm/s$^k$ per unit of $x_i$.
    """
    value, jac, _ = _map_and_jacobian(obs, t, x)
    return value, jac


class GHOCorrection(NamedTuple):
    """The observer's correction at one point.

    - `delta`: `(n,)`, the solution δ of ∂Φ/∂x δ = S∞⁻¹Cᵀ e (guarded).
    - `sigma`: σ_min of the scaled reduced block B̂ (dimensionless, ~1 when healthy).
    - `damping`: the μ used (≥ `guard`).
    """

    delta: Array
    sigma: Array
    damping: Array


def _free(obs: GHOObserver) -> tuple[int, ...]:
    return (1, 3) if obs.contact == "frictionless" else (1,)


def _sigma_min_2x2(b: Array) -> Array:
    """Smallest singular value of a 2×2 matrix, closed form: D / σ_max."""
    frob = jnp.sum(b**2)
    det = jnp.abs(b[0, 0] * b[1, 1] - b[0, 1] * b[1, 0])
    disc = frob**2 - 4.0 * det**2
    # sqrt has an infinite derivative at 0 (equal singular values, e.g. B̂ = c I): guard.
    pos = disc > 0
    root = jnp.where(pos, jnp.sqrt(jnp.where(pos, disc, 1.0)), 0.0)
    big2 = 0.5 * (frob + root)
    # B̂ = 0: σ_max = 0 and D / σ_max is 0/0 (NaN); its σ_min is 0.
    nonzero = big2 > 0
    big = jnp.sqrt(jnp.where(nonzero, big2, 1.0))
    return jnp.where(nonzero, det / big, 0.0)


def _damped_solve(b_hat: Array, rhs: Array, mu2) -> Array:
    """`(B̂ᵀB̂ + μ² I)⁻¹ B̂ᵀ r`, for a 1×1 or 2×2 `B̂`, in closed form."""
    if b_hat.shape == (1, 1):
        return b_hat[0] * rhs[0] / (b_hat[0, 0] ** 2 + mu2)
    # Products and sums, not `@`: each small matrix product is a kernel of its own on
    # XLA's CPU backend.
    m = jnp.sum(b_hat[:, :, None] * b_hat[:, None, :], axis=0) + mu2 * jnp.eye(2)
    g = jnp.sum(b_hat * rhs[:, None], axis=0)
    det = m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]  # >= mu2**2 > 0
    return jnp.stack([m[1, 1] * g[0] - m[0, 1] * g[1], m[0, 0] * g[1] - m[1, 0] * g[0]]) / det


def _correction(obs: GHOObserver, jac: Array, error) -> GHOCorrection:
    n, r = obs.order, obs.system.finger_radius
    b = obs.gain * error
    d_s, d_w = b[0], b[1] / r
    free = _free(obs)
    rows = jac[2:]
    block = rows[:, free]
    rhs = b[2:] - rows[:, 0] * d_s - rows[:, 2] * d_w
    # λ = 0 means zero gain (b = 0); the scaling then only has to be finite.
    lam = jnp.where(obs.lam > 0, obs.lam, 1.0)
    row_scale = lam ** -jnp.arange(2.0, n)
    col_scale = jnp.array([1.0, lam])[: len(free)]
    b_hat = row_scale[:, None] * block * col_scale[None, :]
    rhs_hat = row_scale * rhs
    sigma = jnp.abs(b_hat[0, 0]) if len(free) == 1 else _sigma_min_2x2(b_hat)
    mu2 = obs.guard**2
    if obs.inverse == "damped":
        mu2 = mu2 + obs.damping**2 * jnp.maximum(1.0 - (sigma / obs.damping_threshold) ** 2, 0.0)
    d_free = col_scale * _damped_solve(b_hat, rhs_hat, mu2)
    # δ = (δ_s, δ_u, δ_ω[, δ_vT]), stacked (an indexed `.at[].set` is a scatter loop).
    delta = jnp.stack([d_s, d_free[0], d_w, *d_free[1:]])
    return GHOCorrection(delta=delta, sigma=sigma, damping=jnp.sqrt(mu2))


def gho_correction(obs: GHOObserver, t, x_hat, error) -> GHOCorrection:
    r"""The observer's correction: $\delta$ solving $\partial\Phi/\partial x(\hat x)\,\delta
    = S_\infty^{-1}C^\top e$, with $e = \hat s - s$.

    $S_\infty^{-1}C^\top = (\binom{n}{k}\lambda^k)_{k=1..n}$ (`pushjax.gho_gain`). The
    first two rows give $\delta_s = b_1$ and $\delta_\omega = b_2/r$; the rest is the
    reduced system for the free coordinates, solved in the GHO's natural scaling with
    the Tikhonov guard (`inverse="plain"`) or selective damping (`inverse="damped"`),
    as the module docs say. It never divides by zero.

    **Arguments:** `obs`, a `GHOObserver`; `t`, time, s; `x_hat`, the estimate `(n,)`;
    `error`, the output error $e = \hat s - s$, cm.

    **Returns** a `GHOCorrection`: `delta` `(n,)` in the state's units per second
    (what $\dot{\hat x}$ loses), `sigma` ($\sigma_{\min}(\hat B)$, dimensionless) and
    `damping` (the $\mu$ used).
    """
    _, jac, _ = _map_and_jacobian(obs, t, x_hat)
    return _correction(obs, jac, error)


def gho_vector_field(obs: GHOObserver, t, x_hat, s_measured) -> tuple[Array, GHOCorrection]:
    r"""The observer's right-hand side (the paper's (11)),

    $$\dot{\hat x} = f(\hat x;\, v_F(t), a_F(t))
      - \Big[\frac{\partial\Phi}{\partial x}(\hat x)\Big]^{-1} S_\infty^{-1}C^\top
      (\hat s - s),$$

    with $f$ the plant's vector field (`pushjax.frictionless_vector_field` or
    `pushjax.rolling_vector_field`, support friction by its Taylor model at $\hat x$,
    exact there) at the true finger inputs, and the correction from `gho_correction`.

    **Arguments:** `obs`, a `GHOObserver`; `t`, time, s; `x_hat`, the estimate `(n,)`
    (cm, cm, rad/s[, cm/s]); `s_measured`, the measured contact coordinate $s$ on the
    finger, cm.

    **Returns** `(x_hat_dot, correction)`: $\dot{\hat x}$ `(n,)` (the state's units
    per second) and the `GHOCorrection` subtracted in it.
    """
    _, jac, field = _map_and_jacobian(obs, t, x_hat)
    corr = _correction(obs, jac, x_hat[0] - s_measured)
    return field - corr.delta, corr


def perceived_pose(obs: GHOObserver, t, x_hat) -> Array:
    r"""The object's world pose implied by the estimate at time `t`.

    With the finger at $p_F(t)$ (the known push) and the estimated contact
    $(\hat s, \hat u)$: the centroid is $p_c = p_F + (r + d)\,n + \hat u\,T$, with
    $n = (\cos\varphi, \sin\varphi)$, $T = (-\sin\varphi, \cos\varphi)$ and
    $\varphi = \hat s / r$, and the orientation is $\theta = \varphi - \angle n_b$ ($n_b$
    the pushed edge's outward normal in the body frame); see `pushjax.world_pose`.

    **Arguments:** `obs`, a `GHOObserver`; `t`, time, s; `x_hat`, the estimate `(n,)`
    (only $\hat s$, $\hat u$ are used).

    **Returns** `(x, y, θ)` `(3,)`: the centroid in cm (world frame) and the rotation
    in rad that takes the vertices as given to the world.
    """
    p_F = finger_motion(obs.push, t)[0]
    return world_pose(obs.system, x_hat, p_F)


class GHOState(NamedTuple):
    """Observer state between measurements (`gho_step` maps one to the next).

    - `time`: t, s.
    - `estimate`: x̂ `(n,)`.
    - `sigma`: σ_min(B̂) at `time`.
    - `min_sigma`: the smallest σ seen at the step ends so far.
    - `status`: `GHOStatus` flags so far.
    """

    time: Array
    estimate: Array
    sigma: Array
    min_sigma: Array
    status: Array


def _status(obs: GHOObserver, sigma, finite) -> Array:
    flags = jnp.where(sigma < obs.near_singular, int(GHOStatus.NEAR_SINGULAR), 0)
    flags = flags | jnp.where(sigma < obs.guard_threshold, int(obs.guard_flag), 0)
    return (flags | jnp.where(finite, 0, int(GHOStatus.FAILED))).astype(jnp.int32)


def gho_init(obs: GHOObserver, estimate0, time=0.0) -> GHOState:
    r"""The observer's state at `time`, before any measurement, like optax's `init`.

    **Arguments:** `obs`, a `GHOObserver`; `estimate0`, the initial estimate
    $\hat x_0$ `(n,)`: `(s, u, ω, v_T)` frictionless or `(s, u, ω)` rolling (cm, cm,
    rad/s, cm/s); `time`, s (default 0).

    **Returns** a `GHOState` with `sigma = min_sigma` $=\sigma_{\min}(\hat B)$ at
    $\hat x_0$ (the distance of $\partial\Phi/\partial x$ to singularity, see the
    module docs) and `status` the `GHOStatus` flags it already sets
    (`NEAR_SINGULAR`, `SINGULAR` or `GUARDED` from $\sigma$; `FAILED` if $\hat x_0$
    is not finite).
    """
    x = jnp.asarray(estimate0, dtype=float)
    t = jnp.asarray(time, dtype=float)
    sigma = gho_correction(obs, t, x, 0.0).sigma
    return GHOState(t, x, sigma, sigma, _status(obs, sigma, jnp.all(jnp.isfinite(x))))


def _held_measurement_field(t, x_hat, args):
    """`gho_vector_field` for diffrax, with `(obs, s_measured)` passed as `args`.

    A module-level function, so that every `gho_step` builds an equal `ODETerm`: a
    term closing over the measurement would be a new static pytree each call, and
    diffrax's jitted solve would recompile for every sample.
    """
    obs, s_measured = args
    return gho_vector_field(obs, t, x_hat, s_measured)[0]


def gho_step(
    obs: GHOObserver,
    state: GHOState,
    s_measured,
    dt,
    *,
    rtol: float = 1e-8,
    atol: float = 1e-8,
    max_steps: int = 4096,
) -> GHOState:
    r"""Advance the observer by `dt` seconds holding the measurement `s_measured`.

    This is the zero-order hold of a sampled contact sensor, one call per sample, like
    optax's `update`: it integrates $\dot{\hat x}$ = `gho_vector_field(obs, t, x̂,
    s_measured)` from `state.time` to `state.time + dt` with Tsit5 and adaptive steps
    (`diffrax.PIDController(rtol, atol)`), clipped to land on the push's acceleration
    jumps (`diffrax.ClipStepSizeController`) so that no step straddles one. The
    measurement is passed to the solve as data, so repeated un-jitted calls with new
    measurements reuse one compiled solve.

    **Arguments**

    - `obs`: the `GHOObserver`; `state`: the `GHOState` before the step (`gho_init`).
    - `s_measured`: the measured contact coordinate $s$ on the finger, cm.
    - `dt`: the hold time (the sample period), s.
    - `rtol`, `atol`: the step-size controller's tolerances (of the state's units);
      `max_steps`: the solver's step limit.

    **Returns** the `GHOState` at `state.time + dt`: the estimate, $\sigma_{\min}(\hat B)$
    there, the smallest $\sigma$ so far and the accumulated `GHOStatus` flags. A
    failed solve (too many steps, or a non-finite estimate) keeps the previous time
    and estimate and sets `GHOStatus.FAILED`.
    """
    t0 = state.time
    t1 = t0 + jnp.asarray(dt, dtype=float)
    controller = diffrax.PIDController(rtol=rtol, atol=atol)
    jumps = jump_times(obs.push)
    if jumps.shape[0]:  # (an empty jump_ts is an error in diffrax)
        controller = diffrax.ClipStepSizeController(controller, jump_ts=jumps)
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(_held_measurement_field),
        diffrax.Tsit5(),
        t0,
        t1,
        None,
        state.estimate,
        args=(obs, jnp.asarray(s_measured, dtype=float)),
        stepsize_controller=controller,
        max_steps=max_steps,
        throw=False,
    )
    x1 = sol.ys[-1]
    ok = (sol.result == diffrax.RESULTS.successful) & jnp.all(jnp.isfinite(x1))
    x1 = jnp.where(ok, x1, state.estimate)
    sigma = gho_correction(obs, t1, x1, 0.0).sigma
    return GHOState(
        time=jnp.where(ok, t1, t0),
        estimate=x1,
        sigma=sigma,
        min_sigma=jnp.minimum(state.min_sigma, sigma),
        status=state.status | _status(obs, sigma, ok),
    )
