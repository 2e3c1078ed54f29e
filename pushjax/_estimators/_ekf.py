r"""A continuous–discrete extended Kalman filter: the baseline a user would pick instead.

**Filter** (Jazwinski, *Stochastic Processes and Filtering Theory*, 1970, Section 8.4;
Särkkä and Solin, *Applied Stochastic Differential Equations*, 2019, Algorithm 10.15).
The state follows $\dot x = f(t, x) + w$, $w$ white with spectral density $Q$; it is
sampled at times $t_0 < t_1 < \dots$ as $y_k = h(x(t_k)) + e_k$, $e_k \sim \mathcal
N(0, R)$. Between samples the filter integrates its mean and covariance,

$$\dot{\hat x} = f(t, \hat x),\qquad \dot P = F P + P F^\top + Q,\qquad
F = \frac{\partial f}{\partial x}(t, \hat x),$$

with $F$ from `jax.jacfwd`, and at each sample it updates them with the measurement
(scalar $y$, $H = \partial h/\partial x$):

$$S = H P H^\top + R,\quad K = P H^\top / S,\quad \hat x^+ = \hat x + K\,(y - h(\hat x)),\quad
P^+ = (I - K H)\,P\,(I - K H)^\top + K R K^\top,$$

in Joseph's form (Bucy and Joseph, 1968), which keeps $P^+$ symmetric positive
semi-definite under round-off, and symmetrised. The first update is at $t_0$, with the
prior $(\hat x_0, P_0)$.

**Integration.** Each interval $[t_{k-1}, t_k]$ is its own diffrax solve of the
$(\hat x, P)$ ODE (`pushjax._simulation._solve.solve_fixed_mode`: Tsit5, adaptive PID
steps, the first step the whole interval). At the sensor's 2000 Hz an interval is
0.5 ms, far below the push's time scales (≥ 0.05 s), so one step is almost always
accepted (measured on Table 1's trials: 3000–3030 steps for 3000 intervals at
rtol = atol = 1e-8). No step
straddles a jump of the field: jumps strictly inside an interval clip its steps
(`diffrax.ClipStepSizeController`), and an interval that ends on a jump is integrated
to the float just before it, so that no Runge–Kutta stage sees the acceleration of the
next segment (the field is taken right-continuous, as `pushjax.finger_motion` is).
The filter is a `lax.scan` over the samples: fixed shape, so it jits and vmaps.

**Failures.** A solve that fails (`max_steps`, a stalled step) or a non-finite
prediction or update (a NaN sample marked valid) stops the filter: it holds its last
finite mean and covariance to the end, and the run is `failed`. A `stop` condition
(e.g. the estimate escaping the contact edge) stops it the same way. A stopped filter
integrates a zero field, one step per interval.

**The push estimator.** `EKFEstimator` runs the filter on the known-mode contact model
(`pushjax.frictionless_vector_field`, `pushjax.rolling_vector_field`) driven by the
known finger motion, with $h(x) = s$ and $R = (r\sigma)^2$ for an angle noise $\sigma$
(rad) on a finger of radius $r$.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from typing import ClassVar, NamedTuple

import diffrax
import equinox as eqx
import equinox.internal as eqxi
import jax
import jax.numpy as jnp
import numpy as np

from .._errors import InputError
from .._model._dynamics import frictionless_vector_field, rolling_vector_field
from .._model._push import Push, finger_motion, jump_times
from .._model._system import PushSystem, known_contact
from .._simulation._solve import solve_fixed_mode
from .._types import Array
from ._base import (
    AbstractEstimator,
    EstimatorRun,
    EstimatorStatus,
    escape_distance,
    full_state,
    positive_number,
)

__all__ = [
    "EKFDetails",
    "EKFEstimator",
    "EKFRun",
    "EKFStatus",
    "continuous_discrete_ekf",
]


class EKFRun(NamedTuple):
    """What `continuous_discrete_ekf` returns for one run of `K` samples.

    - `means`: `(K, n)` filtered means $\\hat x(t_k)$ (after the update at $t_k$).
    - `covariances`: `(K, n, n)` filtered covariances $P(t_k)$.
    - `innovations`: `(K,)` $y_k - h(\\hat x^-_k)$ (0 where no update was made).
    - `innovation_variances`: `(K,)` $S_k = H P^- H^\\top + R$.
    - `updated`: `(K,)` whether the sample was used (valid, and the filter running).
    - `held`: `(K,)` whether the row is a held value of a stopped filter.
    - `failed`: whether a solve failed or a value went non-finite (the filter stopped).
    - `stopped`: whether `stop` fired (the filter stopped).
    - `num_steps`: solver steps over all intervals.
    """

    means: Array
    covariances: Array
    innovations: Array
    innovation_variances: Array
    updated: Array
    held: Array
    failed: Array
    stopped: Array
    num_steps: Array


def _update(measure, R, x, P, y, valid):
    """The Joseph-form update of `(x, P)` with the scalar sample `y` where `valid`."""
    h, H = jax.value_and_grad(measure)(x)
    S = H @ P @ H + R
    K = P @ H / S
    # An invalid sample may hold NaN: select it away before it enters the innovation.
    innovation = jnp.where(valid, y, h) - h
    A = jnp.eye(x.shape[0]) - jnp.outer(K, H)
    P_new = A @ P @ A.T + R * jnp.outer(K, K)
    P_new = 0.5 * (P_new + P_new.T)
    x_new = jnp.where(valid, x + K * innovation, x)
    P_new = jnp.where(valid, P_new, P)
    return x_new, P_new, innovation, S


def continuous_discrete_ekf(
    field: Callable[[Array, Array], Array],
    x0: Array,
    P0: Array,
    Q: Array,
    R,
    times: Array,
    y: Array,
    valid: Array | None = None,
    jumps: Array | None = None,
    *,
    rtol: float = 1e-8,
    atol: float = 1e-8,
    max_steps: int = 64,
    measure: Callable[[Array], Array] | None = None,
    stop: Callable[[Array], Array] | None = None,
) -> EKFRun:
    r"""Run a continuous–discrete extended Kalman filter (see the module docs).

    **Arguments**

    - `field(t, x) -> (n,)`: the drift $f$; right-continuous in $t$ at `jumps`.
    - `x0` `(n,)`, `P0` `(n, n)`: the prior mean and covariance at `times[0]`.
    - `Q` `(n, n)`: the process noise's spectral density (units of $x^2$ per second).
    - `R`: the measurement variance (units of $y^2$).
    - `times` `(K,)`: strictly increasing sample times; `y` `(K,)`: the samples.
    - `valid` `(K,)`: samples to use (default all); the others may be NaN.
    - `jumps` `(m,)`: times at which `field` may jump in $t$ (e.g. `pushjax.jump_times`).
    - `rtol`, `atol`, `max_steps`: each interval's diffrax solve (`max_steps` per
      interval, a static integer).
    - `measure(x) -> ()`: the measurement function $h$ (default $x_0$); $H$ by `jax.grad`.
    - `stop(x) -> bool`: stops the filter at the first sample (used or not) after which
      it is True (optional).

    **Returns** an `EKFRun`. Pure and single-sample: vmap it over runs.
    """
    x0 = jnp.asarray(x0, dtype=float)
    P0 = jnp.asarray(P0, dtype=float)
    Q = jnp.asarray(Q, dtype=float)
    R = jnp.asarray(R, dtype=float)
    times = jnp.asarray(times, dtype=float)
    y = jnp.asarray(y, dtype=float)
    K = times.shape[0]
    valid = jnp.ones(K, bool) if valid is None else jnp.asarray(valid, bool)
    jumps = jnp.zeros((0,)) if jumps is None else jnp.asarray(jumps, dtype=float)
    measure = (lambda x: x[0]) if measure is None else measure

    def moments(t, state, running):
        x, P = state
        # The value comes out of the same forward pass as the Jacobian.
        F, f = jax.jacfwd(lambda z: (lambda v: (v, v))(field(t, z)), has_aux=True)(x)
        dP = F @ P + P @ F.T + Q
        # A stopped filter's held state is integrated with a zero field (one cheap step).
        return jnp.where(running, f, 0.0), jnp.where(running, dP, 0.0)

    def predict(x, P, t0, t1, running):
        # An interval ending on a jump ends one float before it, so that no stage sees
        # the next segment's value; jumps strictly inside clip the steps.
        t1 = jnp.where(jnp.any(jumps == t1), eqxi.prevbefore(t1), t1)
        inside = jnp.where((jumps > t0) & (jumps < t1), jumps, jnp.inf)
        sol = solve_fixed_mode(
            diffrax.ODETerm(lambda t, state, args: moments(t, state, running)),
            (x, P),
            t0,
            t1,
            rtol=rtol,
            atol=atol,
            max_steps=max_steps,
            jumps=inside if jumps.shape[0] > 0 else None,
            save_t1=True,
            dt0=t1 - t0,
        )
        x1, P1 = sol.ys[0][0], sol.ys[1][0]
        ok = sol.result == diffrax.RESULTS.successful
        return x1, 0.5 * (P1 + P1.T), ok, sol.stats["num_steps"]

    def finite(x, P):
        return jnp.all(jnp.isfinite(x)) & jnp.all(jnp.isfinite(P))

    def advance(x, P, running, x_new, P_new, ok):
        """Keep the new moments if they are fine, else hold; then the stop test."""
        ok = ok & finite(x_new, P_new)
        keep = running & ok
        x = jnp.where(keep, x_new, x)
        P = jnp.where(keep, P_new, P)
        fired = keep & (jnp.asarray(False) if stop is None else stop(x))
        return x, P, keep & ~fired, running & ~ok, fired

    # The prior: a non-finite one is no estimate at all (the filter never runs).
    start = finite(x0, P0)
    x_safe = jnp.where(start, x0, 0.0)
    P_safe = jnp.where(start, P0, jnp.eye(x0.shape[0]))
    x_up, P_up, nu0, S0 = _update(measure, R, x_safe, P_safe, y[0], valid[0])
    x, P, running, failed, stopped = advance(x_safe, P_safe, start, x_up, P_up, jnp.asarray(True))
    used0 = valid[0] & start & ~failed
    first = (x, P, jnp.where(used0, nu0, 0.0), S0, used0, ~start | failed)

    def body(carry, sample):
        x, P, running, failed, stopped, steps = carry
        t0, t1, y_k, valid_k = sample
        x_pred, P_pred, ok, n = predict(x, P, t0, t1, running)
        x_up, P_up, nu, S = _update(measure, R, x_pred, P_pred, y_k, valid_k)
        x, P, running_new, fail, fire = advance(x, P, running, x_up, P_up, ok)
        used = running & valid_k & ~fail
        held = ~running_new & ~fire
        carry = (x, P, running_new, failed | fail, stopped | fire, steps + n)
        return carry, (x, P, jnp.where(used, nu, 0.0), S, used, held)

    samples = (times[:-1], times[1:], y[1:], valid[1:])
    carry0 = (x, P, running, failed | ~start, stopped, jnp.asarray(0, jnp.int32))
    (_, _, _, failed, stopped, steps), rows = jax.lax.scan(body, carry0, samples)
    means, covs, nus, Ss, used, held = (
        jnp.concatenate([a[None], b]) for a, b in zip(first, rows, strict=True)
    )
    means = jnp.where(start, means, x0)
    return EKFRun(
        means=means,
        covariances=covs,
        innovations=nus,
        innovation_variances=Ss,
        updated=used,
        held=held,
        failed=failed,
        stopped=stopped,
        num_steps=steps,
    )


class EKFStatus(enum.IntFlag):
    """The EKF estimator's own flags (combined with `|`; 0 is a clean run).

    `FAILED` and `ESCAPED` have the values of the neutral `pushjax.EstimatorStatus`.
    """

    OK = 0
    INDEFINITE = 1  # a posterior variance came out negative (its std is reported as 0)
    FAILED = 8  # a solve failed or a value went non-finite: the last finite estimate held
    ESCAPED = 16  # û ran off the contact edge (`pushjax.ESCAPE_EDGES`): the filter stopped

    @property
    def label(self) -> str:
        return "|".join(f.name.lower() for f in EKFStatus if f and f in self) or "ok"


class EKFDetails(NamedTuple):
    """The EKF estimator's own diagnostics of one run (`EstimatorRun.details`).

    - `innovations`: `(K,)` $\\tilde s_k - \\hat s^-_k$, cm (0 where no update was made).
    - `innovation_variances`: `(K,)` $S_k$, cm².
    - `updated`: `(K,)` whether sample `k` was used.

    The normalised innovations squared $\\nu_k^2/S_k$ of a consistent filter are
    $\\chi^2_1$: their mean over the used samples is about 1.
    """

    innovations: Array
    innovation_variances: Array
    updated: Array


#: Default process-noise densities, per second, of `(s, u, ω, v_T)`: cm²/s, cm²/s,
#: rad²/s³, cm²/s³ (see `EKFEstimator`).
DEFAULT_PROCESS_NOISE = (0.0, 1e-4, 1e-2, 1e-2)
#: The default initial standard deviations of ω (rad/s) and v_T (cm/s).
DEFAULT_OMEGA_STD = 0.5
DEFAULT_VELOCITY_STD = 1.0


def _vector(value, n: int, where: str, *, allow_zero: bool, names: tuple[str, ...]) -> Array:
    try:
        v = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{where}: must be {n} numbers {names}, got {value!r}") from None
    if v.shape != (n,):
        raise InputError(f"{where}: must be {n} numbers {names}, got shape {v.shape}")
    for name, x in zip(names, v, strict=True):
        positive_number(x, f"{where}.{name}", allow_zero=allow_zero)
    return jnp.asarray(v)


class EKFEstimator(AbstractEstimator):
    r"""A continuous–discrete EKF on the push's known-mode model (an immutable pytree).

    **Arguments**

    - `system`, `push`: the plant model and the known finger motion.
    - `contact`: `"frictionless"` (state `(s, u, ω, v_T)`) or `"rolling"` (`(s, u, ω)`);
      default from `system.contact_mu`, as `pushjax.NewtonEstimator`.
    - `noise`: the angle sensor's standard deviation σ, degrees (default 0.5, the
      paper's); the measurement variance is $R = (r\sigma)^2$ cm² with σ in rad.
    - `process_noise`: the diagonal of $Q$, `(n,)` spectral densities of `(s, u, ω, v_T)`
      (cm²/s, cm²/s, rad²/s³, cm²/s³; rolling drops `v_T`). The model is the plant's
      own, so $Q$ stands only for what the linearisation misses: it keeps $P$ from
      collapsing while the estimate is still far off. Default `(0, 1e-4, 1e-2, 1e-2)`:
      none on $s$ (its rate $r\omega$ is exact), and random walks that spread $u$ by
      $\sqrt{1.5\cdot 10^{-4}} = 0.012$ cm over Table 1's 1.5 s (a quarter of its
      0.05 cm tolerance) and ω by 0.12 rad/s. Measured on 24 Table 1 trials per contact
      at 0.5° noise (seed 0), the 95% intervals of û at the end cover the truth in 96%
      of the rolling trials (mean of $z^2$ 0.45) and in 80% of the frictionless ones;
      the misses are trials whose estimate converged slowly or to the wrong side of the
      fold, with $P$ already small, which no $Q$ of this size repairs. With $Q = 0$ the
      coverage falls to 83% and 60%.
    - `initial_std`: `(n,)` prior standard deviations of the initial estimate. Default:
      `s`: $r\sigma$ (one reading's error); `u`: the edge length over $\sqrt{12}$ (the
      standard deviation of a contact uniform on the edge); `ω`: 0.5 rad/s; `v_T`:
      1 cm/s (a push that starts near rest relative to the finger: at Table 1's
      5 cm/s, a tenth of the finger speed per rad/s of ω across the 1 cm finger).
    - `rtol`, `atol`: each interval's diffrax tolerances (default 1e-8); `max_steps`:
      the steps allowed per interval (default 64; one is the norm at 2000 Hz).

    Validated here, outside `jit` (`pushjax.InputError` naming `ekf.<field>`).
    """

    name: ClassVar[str] = "ekf"

    system: PushSystem
    push: Push
    noise: Array
    process_noise: Array
    initial_std: Array
    contact: str = eqx.field(static=True)
    rtol: float = eqx.field(static=True)
    atol: float = eqx.field(static=True)
    max_steps: int = eqx.field(static=True)

    def __init__(
        self,
        system: PushSystem,
        push: Push,
        *,
        contact: str | None = None,
        noise: float = 0.5,
        process_noise=None,
        initial_std=None,
        rtol: float = 1e-8,
        atol: float = 1e-8,
        max_steps: int = 64,
    ):
        contact = known_contact(system, contact, "ekf.contact", "the EKF")
        n = 4 if contact == "frictionless" else 3
        names = ("s", "u", "omega", "v_T")[:n]
        noise = positive_number(noise, "ekf.noise", allow_zero=False)
        if process_noise is None:
            process_noise = DEFAULT_PROCESS_NOISE[:n]
        process_noise = _vector(process_noise, n, "ekf.process_noise", allow_zero=True, names=names)
        if initial_std is None:
            r = float(system.finger_radius)
            length = float(system.u_hi - system.u_lo)
            default = (r * math.radians(noise), length / math.sqrt(12.0), DEFAULT_OMEGA_STD)
            initial_std = (*default, DEFAULT_VELOCITY_STD)[:n]
        initial_std = _vector(initial_std, n, "ekf.initial_std", allow_zero=False, names=names)
        if isinstance(max_steps, bool) or int(max_steps) != max_steps or max_steps < 1:
            raise InputError(f"ekf.max_steps: must be an integer >= 1, got {max_steps!r}")
        self.system = system
        self.push = push
        self.noise = jnp.asarray(noise)
        self.process_noise = process_noise
        self.initial_std = initial_std
        self.contact = contact
        self.rtol = positive_number(rtol, "ekf.rtol", allow_zero=False)
        self.atol = positive_number(atol, "ekf.atol", allow_zero=False)
        self.max_steps = int(max_steps)

    @property
    def measurement_variance(self) -> Array:
        """$R = (r\\sigma)^2$, cm²: the variance of one reading of $s$."""
        return (self.system.finger_radius * jnp.deg2rad(self.noise)) ** 2

    def flag_names(self) -> dict[str, int]:
        """The EKF flags counted in tables: negative posterior variances."""
        return {"indefinite": int(EKFStatus.INDEFINITE)}

    def field(self, t, x) -> Array:
        """The model's drift $f(t, x)$ of the known mode, driven by the finger."""
        _, v_F, a_F = finger_motion(self.push, t)
        vector_field = (
            frictionless_vector_field if self.contact == "frictionless" else rolling_vector_field
        )
        return vector_field(self.system, x, v_F, a_F)[0]

    def estimate(self, times, s_measured, valid, estimate0, solver=None) -> EstimatorRun:
        """Filter the readings `s_measured` `(K,)` (cm) at `times` `(K,)` (s) from the
        prior mean `estimate0` `(n,)` at `times[0]` and `initial_std`.

        Returns an `EstimatorRun` with the filtered means as `states`, their standard
        deviations as `std` (rolling: $v_T$'s by the delta method), `EKFStatus` flags
        and `EKFDetails`. The filter's own `rtol`, `atol`, `max_steps` are used, not
        `solver`'s.
        """
        del solver  # the interval solves have their own settings
        n = self.order
        times = jnp.asarray(times, dtype=float)
        run = continuous_discrete_ekf(
            self.field,
            jnp.asarray(estimate0, dtype=float)[:n],
            jnp.diag(self.initial_std**2),
            jnp.diag(self.process_noise),
            self.measurement_variance,
            times,
            s_measured,
            valid,
            jump_times(self.push),
            rtol=self.rtol,
            atol=self.atol,
            max_steps=self.max_steps,
            stop=lambda x: escape_distance(self.system, x[1]) >= 0,
        )

        def with_variances(t, x, P):
            # (s, u, ω, v_T) and the diagonal of its covariance G P Gᵀ: G = I for
            # frictionless contact, the no-slip v_T's gradient for rolling (delta method).
            G = jax.jacfwd(lambda z: full_state(self.system, self.push, t, z))(x)
            return full_state(self.system, self.push, t, x), jnp.diag(G @ P @ G.T)

        states, variances = jax.vmap(with_variances)(times, run.means, run.covariances)
        indefinite = jnp.any(variances < 0)
        # A negative variance (round-off on a collapsed direction) would give a NaN std.
        std = jnp.sqrt(jnp.where(variances > 0, variances, 0.0))
        # A filter that never started (a non-finite prior) bounds nothing.
        std = jnp.where(jnp.isfinite(states), std, jnp.inf)
        failed = jnp.where(run.failed, int(EstimatorStatus.FAILED), 0)
        escaped = jnp.where(run.stopped, int(EstimatorStatus.ESCAPED), 0)
        status = failed | escaped
        flags = status | jnp.where(indefinite, int(EKFStatus.INDEFINITE), 0)
        return EstimatorRun(
            states=states,
            status=jnp.asarray(status, jnp.int32),
            flags=jnp.asarray(flags, jnp.int32),
            num_steps=run.num_steps,
            details=EKFDetails(run.innovations, run.innovation_variances, run.updated),
            std=std,
        )
