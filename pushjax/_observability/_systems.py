r"""Control-affine systems for observability: the paper's pushing systems, and linear ones.

A `ControlAffineSystem` is $\dot x = f(x) + \sum_i a_i\,g_i(x)$, $y = h(x)$, written
as pure JAX functions of `(params, x)`. `pushjax.observability_codistribution` and
`pushjax.gho_map` take one.

**The paper's systems** (Section 3.2; docs: Model, "The paper's control-affine
systems"). The finger velocity
joins the state, its acceleration is the input, and the sensed contact position and
the (known) finger velocity are the outputs. Components are in the contact frame
$(T, N)$ with the paper's normal $N = -n$, so $v_{FN} = -v_{Fn}$ and
$a_{FN} = -a_{Fn}$ (docs: Model, "Geometry and frames"):

- frictionless and sliding contact: $x = (s, u, \omega, v_T, v_{FT}, v_{FN})$;
- rolling contact: $x = (s, u, \omega, v_{FT}, v_{FN})$;
- inputs $(a_{FT}, a_{FN})$ and output $y = (s, v_{FT}, v_{FN})$ for all three.

Rolling drops $v_T$, which no slip fixes at $v_T = v_{FT} + d\,\omega$, and keeps both
$s$ and $u$ although $u + s$ is constant (that constant is what the observer must
find; keeping $u$ keeps the paper's coordinates).

**Erratum.** The paper's drift field (9) gives $v_{FT}$ and $v_{FN}$ zero drift.
But the frame turns with the object, $\dot T = -\omega\,n = \omega N$ and
$\dot N = -\omega T$, so with $a_{FT} = a_F\cdot T$, $a_{FN} = a_F\cdot N$:
$$\dot v_{FT} = a_{FT} + \omega\,v_{FN},\qquad \dot v_{FN} = a_{FN} - \omega\,v_{FT}.$$
`drift="corrected"` (the default) uses these; `drift="printed"` is the paper's (9)
as printed, so that the difference can be seen (it shows first in $L_f^3 s$).

Support friction $(F_T, F_n, \tau)$ comes from `pushjax.contact_friction`, at the
centroid velocity $v_T T + v_n n$ with $v_n = v_{Fn} - u\omega = -v_{FN} - u\omega$.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from typing import Any, Literal

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .._errors import InputError
from .._model._dynamics import contact_friction
from .._model._system import PushSystem
from .._model._taylor import TaylorPolynomial, taylor_polynomial
from .._types import Array

__all__ = [
    "ControlAffineSystem",
    "frictionless_contact_system",
    "linear_system",
    "rolling_contact_system",
    "sliding_contact_system",
]


def _names(names, count: int, prefix: str, where: str) -> tuple[str, ...]:
    if names is None:
        return tuple(f"{prefix}{i}" for i in range(count))
    names = tuple(str(n) for n in names)
    if len(names) != count:
        raise InputError(f"{where}: expected {count} names, got {len(names)}: {names}")
    return names


def _scales(value, count: int, where: str) -> Array:
    v = np.broadcast_to(np.asarray(1.0 if value is None else value, dtype=np.float64), (count,))
    if not (np.isfinite(v).all() and (v > 0).all()):
        raise InputError(f"{where}: scales must be finite and > 0, got {v.tolist()}")
    return jnp.asarray(v)


class ControlAffineSystem(eqx.Module):
    r"""$\dot x = f(x) + \sum_{i=1}^m a_i\,g_i(x)$, $y = h(x)$, with pure JAX fields.

    **Arguments**

    - `drift`: `drift(params, x) -> (n,)`, the field $f$.
    - `inputs`: `inputs(params, x) -> (m, n)`, the input fields $g_i$ as rows
      (`m` may be 0).
    - `outputs`: `outputs(params, x) -> (p,)`, the output map $h$.
    - `params`: any pytree passed first to the three functions (e.g. a
      `pushjax.PushSystem`); it may be batched and jitted over.
    - `num_states`, `num_inputs`, `num_outputs`: `n`, `m`, `p`.
    - `state_names`, `input_names`, `output_names`: labels (default `x0, a0, y0, ...`).
    - `state_scales` `(n,)`, `output_scales` `(p,)`, `time_scale`, `input_scales`
      `(m,)`: characteristic sizes used to make the rank test dimensionless (see
      `pushjax.observability_rank`). Default 1.
    - `gho_states`: indices of the unknown states the GHO map is differentiated
      by (default: all).
    - `localise`: optional `localise(params, x0, order) -> params`, returning
      parameters for which every Lie derivative of the outputs along words of length
      `<= order`, and its differential, is unchanged at `x0` (a local Taylor
      substitution that makes deep differentiation cheap; see
      `pushjax.taylor_polynomial`). Fields that agree with the original ones in all
      derivatives up to `order` at `x0` always qualify. The codistribution and the
      GHO Jacobian at `x0` use it; `None` (default) means no substitution.

    The three functions must be module-level functions (they are static fields, so
    a new lambda per call would recompile jitted code).
    """

    params: Any
    drift_fn: Callable = eqx.field(static=True)
    inputs_fn: Callable = eqx.field(static=True)
    outputs_fn: Callable = eqx.field(static=True)
    localise_fn: Callable | None = eqx.field(static=True)
    state_names: tuple[str, ...] = eqx.field(static=True)
    input_names: tuple[str, ...] = eqx.field(static=True)
    output_names: tuple[str, ...] = eqx.field(static=True)
    gho_states: tuple[int, ...] = eqx.field(static=True)
    state_scales: Array
    output_scales: Array
    time_scale: Array
    input_scales: Array

    def __init__(
        self,
        drift: Callable,
        inputs: Callable,
        outputs: Callable,
        params: Any = None,
        *,
        num_states: int,
        num_inputs: int,
        num_outputs: int,
        state_names=None,
        input_names=None,
        output_names=None,
        state_scales=None,
        output_scales=None,
        time_scale=1.0,
        input_scales=None,
        gho_states=None,
        localise=None,
    ):
        n, m, p = int(num_states), int(num_inputs), int(num_outputs)
        if n < 1 or m < 0 or p < 1:
            raise InputError(
                f"need num_states >= 1, num_inputs >= 0, num_outputs >= 1; got {n, m, p}"
            )
        self.params = params
        self.drift_fn, self.inputs_fn, self.outputs_fn = drift, inputs, outputs
        self.localise_fn = localise
        self.state_names = _names(state_names, n, "x", "state_names")
        self.input_names = _names(input_names, m, "a", "input_names")
        self.output_names = _names(output_names, p, "y", "output_names")
        gho = tuple(range(n)) if gho_states is None else tuple(int(i) for i in gho_states)
        if not gho or len(set(gho)) != len(gho) or not all(0 <= i < n for i in gho):
            raise InputError(f"gho_states: must be distinct indices in 0..{n - 1}, got {gho}")
        self.gho_states = gho
        self.state_scales = _scales(state_scales, n, "state_scales")
        self.output_scales = _scales(output_scales, p, "output_scales")
        self.time_scale = _scales(time_scale, 1, "time_scale")[0]
        self.input_scales = _scales(input_scales, m, "input_scales")

    @property
    def num_states(self) -> int:
        return len(self.state_names)

    @property
    def num_inputs(self) -> int:
        return len(self.input_names)

    @property
    def num_outputs(self) -> int:
        return len(self.output_names)

    @property
    def field_names(self) -> tuple[str, ...]:
        """`("f", "g_<input>", ...)`: the drift, then one input field per input."""
        return ("f", *(f"g_{name}" for name in self.input_names))

    @property
    def field_scales(self) -> Array:
        r"""`(1 + m,)`: the factor one Lie derivative along each field adds to a row
        of the dimensionless codistribution: $T$ for $f$ and $T\,A_i$ for $g_i$
        ($\tilde f = T X^{-1} f$, $\tilde g_i = T A_i X^{-1} g_i$)."""
        return self.time_scale * jnp.concatenate([jnp.ones(1), self.input_scales])

    def drift(self, x) -> Array:
        """$f(x)$, shape `(n,)`."""
        return jnp.asarray(self.drift_fn(self.params, x))

    def inputs(self, x) -> Array:
        """The input fields $g_i(x)$ as rows, shape `(m, n)`."""
        return jnp.reshape(self.inputs_fn(self.params, x), (self.num_inputs, self.num_states))

    def outputs(self, x) -> Array:
        """$h(x)$, shape `(p,)`."""
        return jnp.asarray(self.outputs_fn(self.params, x))

    def fields(self, x) -> Array:
        """`(1 + m, n)`: the drift, then the input fields, as rows."""
        return jnp.concatenate([self.drift(x)[None], self.inputs(x)], axis=0)

    def localised(self, x0, order: int) -> ControlAffineSystem:
        """This system with parameters exact to derivative `order` at `x0` (see
        `localise`); itself if it has no `localise` function."""
        if self.localise_fn is None:
            return self
        params = self.localise_fn(self.params, jnp.asarray(x0, dtype=float), int(order))
        return eqx.tree_at(lambda s: s.params, self, params)

    def field(self, index: int) -> Callable[[Array], Array]:
        """Field `index` (0 is the drift, `i` is $g_i$) as a function `x -> (n,)`."""
        return lambda x: self.fields(x)[index]

    def output(self, index: int) -> Callable[[Array], Array]:
        """Output `index` as a scalar function `x -> ()`."""
        return lambda x: self.outputs(x)[index]


# -- linear systems ---------------------------------------------------------------------


class _Linear(eqx.Module):
    A: Array
    B: Array
    C: Array


def _linear_drift(params: _Linear, x):
    return params.A @ x


def _linear_inputs(params: _Linear, x):
    return params.B.T


def _linear_outputs(params: _Linear, x):
    return params.C @ x


def linear_system(A, B, C, **kwargs) -> ControlAffineSystem:
    r"""$\dot x = A x + B a$, $y = C x$ as a `ControlAffineSystem`.

    Its observation space is spanned by the rows of $C A^k$, so its codistribution has
    the rank of the Kalman observability matrix $[C; CA; \dots; CA^{n-1}]$.

    **Arguments**

    - `A`: `(n, n)` the drift matrix.
    - `B`: `(n, m)` the input matrix (`m` may be 0; a 1-D array is one input).
    - `C`: `(p, n)` the output matrix (a 1-D array is one output).
    - `**kwargs`: passed to `ControlAffineSystem` (names, scales, `gho_states`).

    **Returns** the `ControlAffineSystem`. Raises `pushjax.InputError` for
    inconsistent shapes.
    """
    A = np.asarray(A, dtype=np.float64)
    C = np.atleast_2d(np.asarray(C, dtype=np.float64))
    n = A.shape[0] if A.ndim == 2 else -1
    if A.shape != (n, n) or n < 1:
        raise InputError(f"A: must be a square matrix, got shape {A.shape}")
    B = np.asarray(B, dtype=np.float64).reshape(n, -1) if np.size(B) else np.zeros((n, 0))
    if C.shape[1] != n:
        raise InputError(f"C: must have {n} columns, got shape {C.shape}")
    params = _Linear(jnp.asarray(A), jnp.asarray(B), jnp.asarray(C))
    return ControlAffineSystem(
        _linear_drift,
        _linear_inputs,
        _linear_outputs,
        params,
        num_states=n,
        num_inputs=B.shape[1],
        num_outputs=C.shape[0],
        **kwargs,
    )


# -- the paper's pushing systems -----------------------------------------------------------


class _ContactParams(eqx.Module):
    system: PushSystem
    sigma_mu: Array  # σ μ_c: 0 for frictionless contact
    friction_scales: Array  # (V/L, V, V): units of (ω, v_T, v_n) for the Taylor substitution
    support_friction: bool = eqx.field(static=True)
    corrected_drift: bool = eqx.field(static=True)
    rolling: bool = eqx.field(static=True)
    friction_poly: TaylorPolynomial | None = None  # set by `_localise_contact`


def _friction_arguments(params: _ContactParams, x) -> Array:
    """`(ω, v_T, v_n)`, the arguments of support friction, with v_n = -v_FN - u ω."""
    u, omega, v_FN = x[1], x[2], x[-1]
    v_T = x[-2] + params.system.d * omega if params.rolling else x[3]
    return jnp.stack([omega, v_T, -v_FN - u * omega])


def _exact_friction(system: PushSystem, z) -> Array:
    return jnp.stack(contact_friction(system, None, z[0], z[1], z[2]))


def _friction(params: _ContactParams, x):
    """Support friction `(F_T, F_n, tau)` at state `x` (zero when it is switched off)."""
    if not params.support_friction:
        return 0.0, 0.0, 0.0
    z = _friction_arguments(params, x)
    if params.friction_poly is not None:
        return tuple(params.friction_poly(z))
    return tuple(_exact_friction(params.system, z))


def _localise_contact(params: _ContactParams, x0, order: int) -> _ContactParams:
    """Replace support friction by its Taylor polynomial at `x0`, of degree `order - 1`.

    Friction depends on `x` only through `z = (ω, v_T, v_n)`, a polynomial in `x`. It
    enters the drift in the ω and v_T components only, which no output reads, so the
    first Lie derivatives of the outputs are free of it, a word of length `k` holds
    friction differentiated at most `k - 2` times and its differential `k - 1` times.
    Degree `order - 1` therefore leaves all words up to `order` and their differentials
    unchanged at `x0` (`pushjax.taylor_polynomial`).
    """
    if not params.support_friction or order < 2:
        return params
    plain = dataclasses.replace(params, friction_poly=None)
    z0 = _friction_arguments(plain, x0)
    poly = taylor_polynomial(
        functools.partial(_exact_friction, params.system), z0, order - 1, params.friction_scales
    )
    return dataclasses.replace(params, friction_poly=poly)


def _finger_frame_drift(params: _ContactParams, omega, v_FT, v_FN):
    """$(\\omega v_{FN}, -\\omega v_{FT})$, or zero for the paper's printed (9)."""
    if not params.corrected_drift:
        return jnp.zeros(()), jnp.zeros(())
    return omega * v_FN, -omega * v_FT


def _sliding_drift(params: _ContactParams, x):
    s, u, omega, v_T, v_FT, v_FN = x
    sys = params.system
    r, d, rho, smu = sys.finger_radius, sys.d, sys.rho, params.sigma_mu
    F_T, F_n, tau = _friction(params, x)
    K0 = -2.0 * omega * (v_T - v_FT) + (r + d) * omega**2
    lever = u + smu * d
    omega_dot = (lever * (K0 - F_n) + tau) / (rho**2 + u * lever)
    f_n = K0 - u * omega_dot - F_n
    v_T_dot = -smu * f_n + F_T + omega * (v_FN + u * omega)
    u_dot = v_T - v_FT - (r + d) * omega
    dv_FT, dv_FN = _finger_frame_drift(params, omega, v_FT, v_FN)
    return jnp.stack(jnp.broadcast_arrays(r * omega, u_dot, omega_dot, v_T_dot, dv_FT, dv_FN))


def _sliding_inputs(params: _ContactParams, x):
    u = x[1]
    sys = params.system
    d, rho, smu = sys.d, sys.rho, params.sigma_mu
    lever = u + smu * d
    den = rho**2 + u * lever
    zero, one = jnp.zeros_like(u), jnp.ones_like(u)
    g_T = jnp.stack([zero, zero, zero, zero, one, zero])
    # a_FN = -a_Fn enters K; f_n then gains -ρ²/den per unit a_FN, and v_T -σμ_c f_n.
    g_N = jnp.stack([zero, zero, -lever / den, smu * rho**2 / den, zero, one])
    return jnp.stack([g_T, g_N])


def _rolling_drift(params: _ContactParams, x):
    s, u, omega, v_FT, v_FN = x
    sys = params.system
    r, d, rho = sys.finger_radius, sys.d, sys.rho
    F_T, F_n, tau = _friction(params, x)
    omega_dot = (r * u * omega**2 + d * F_T - u * F_n + tau) / (u**2 + d**2 + rho**2)
    dv_FT, dv_FN = _finger_frame_drift(params, omega, v_FT, v_FN)
    return jnp.stack(jnp.broadcast_arrays(r * omega, -r * omega, omega_dot, dv_FT, dv_FN))


def _rolling_inputs(params: _ContactParams, x):
    u = x[1]
    sys = params.system
    den = u**2 + sys.d**2 + sys.rho**2
    zero, one = jnp.zeros_like(u), jnp.ones_like(u)
    # ω̇ gains (u a_Fn - d a_FT)/den, with a_Fn = -a_FN.
    g_T = jnp.stack([zero, zero, -sys.d / den, one, zero])
    g_N = jnp.stack([zero, zero, -u / den, zero, one])
    return jnp.stack([g_T, g_N])


def _contact_outputs(params: _ContactParams, x):
    return jnp.stack([x[0], x[-2], x[-1]])


def _contact_system(
    system: PushSystem,
    kind: str,
    sigma: float,
    drift: str,
    support_friction,
    length_scale,
    velocity_scale,
) -> ControlAffineSystem:
    if not isinstance(system, PushSystem):
        raise InputError(f"system: must be a pushjax.PushSystem, got {type(system).__name__}")
    if drift not in ("corrected", "printed"):
        raise InputError(f'drift: must be "corrected" or "printed", got {drift!r}')
    mu = float(system.support_mu)
    friction = mu > 0 if support_friction is None else bool(support_friction)
    mu_c = float(system.contact_mu)
    if kind == "sliding" and not np.isfinite(mu_c):
        raise InputError("system.contact_mu: sliding needs a finite contact friction, got inf")
    sigma_mu = sigma * mu_c if kind == "sliding" else 0.0
    length = float(system.rho) if length_scale is None else float(length_scale)
    speed = float(velocity_scale)
    if not (np.isfinite(length) and length > 0 and np.isfinite(speed) and speed > 0):
        raise InputError(
            f"length_scale and velocity_scale: must be finite and > 0, got {length}, {speed}"
        )
    rate = speed / length
    params = _ContactParams(
        system,
        jnp.asarray(sigma_mu),
        jnp.asarray([rate, speed, speed]),
        friction,
        drift == "corrected",
        kind == "rolling",
    )
    if kind == "rolling":
        names = ("s", "u", "omega", "v_FT", "v_FN")
        scales = (length, length, rate, speed, speed)
        fns = (_rolling_drift, _rolling_inputs)
        gho = (0, 1, 2)
    else:
        names = ("s", "u", "omega", "v_T", "v_FT", "v_FN")
        scales = (length, length, rate, speed, speed, speed)
        fns = (_sliding_drift, _sliding_inputs)
        gho = (0, 1, 2, 3)
    # Acceleration scale: the kinematic V²/L, or support friction's μ g if larger;
    # time scale sqrt(L / A) (= L / V without friction).
    accel = max(speed * rate, mu * float(system.gravity)) if friction else speed * rate
    return ControlAffineSystem(
        *fns,
        _contact_outputs,
        params,
        num_states=len(names),
        num_inputs=2,
        num_outputs=3,
        state_names=names,
        input_names=("a_FT", "a_FN"),
        output_names=("s", "v_FT", "v_FN"),
        state_scales=scales,
        output_scales=(length, speed, speed),
        time_scale=math.sqrt(length / accel),
        input_scales=accel,
        gho_states=gho,
        localise=_localise_contact,
    )


def frictionless_contact_system(
    system: PushSystem,
    *,
    drift: Literal["corrected", "printed"] = "corrected",
    support_friction: bool | None = None,
    length_scale: float | None = None,
    velocity_scale: float = 5.0,
) -> ControlAffineSystem:
    r"""The paper's 6-state system (8)–(9): frictionless finger contact.

    $x = (s, u, \omega, v_T, v_{FT}, v_{FN})$, inputs $(a_{FT}, a_{FN})$, output
    $y = (s, v_{FT}, v_{FN})$. With $K_0 = -2\omega(v_T - v_{FT}) + (r + d)\omega^2$
    and support friction $(F_T, F_n, \tau)$ (docs: Model, "Frictionless contact"):
    $$f = \begin{pmatrix} r\omega \\ v_T - v_{FT} - (r + d)\omega \\
      \dfrac{u (K_0 - F_n) + \tau}{u^2 + \rho^2} \\ \omega(v_{FN} + u\omega) + F_T \\
      \omega v_{FN} \\ -\omega v_{FT} \end{pmatrix},\quad
      g_T = e_5,\quad
      g_N = \Big(0, 0, -\frac{u}{u^2 + \rho^2}, 0, 0, 1\Big)^{\!\top},$$
    so that $L_{g_N} L_f s = -r u/(u^2 + \rho^2)$ (paper, proof of Theorem 3).
    Units: cm, s, rad.

    **Arguments**

    - `system`: a `pushjax.PushSystem` (polygon, contact edge, finger radius `r`,
      support friction μ and g; its `contact_mu` is used by sliding only).
    - `drift`: `"corrected"` (default) or `"printed"`, the paper's (9) with zero
      drift for $v_{FT}$, $v_{FN}$ (see the module docstring, "Erratum").
    - `support_friction`: include the support friction terms; default: when
      `system.support_mu > 0`. With `False` the fields are those of μ = 0.
    - `length_scale` $L$ (default ρ, cm) and `velocity_scale` $V$ (default 5 cm/s,
      the paper's push speed) set the scales of the dimensionless rank test: states
      $(L, L, V/L, V, V, V)$ (rolling: without $v_T$), outputs $(L, V, V)$,
      accelerations $A = V^2/L$, or $\max(V^2/L, \mu g)$ with support friction,
      and time $\sqrt{L/A}$ ($= L/V$ without friction).

    **Returns** the 6-state `ControlAffineSystem` (GHO unknowns $(s, u, \omega, v_T)$).
    """
    return _contact_system(
        system, "frictionless", 0.0, drift, support_friction, length_scale, velocity_scale
    )


def sliding_contact_system(
    system: PushSystem,
    sigma: int = 1,
    *,
    drift: Literal["corrected", "printed"] = "corrected",
    support_friction: bool | None = None,
    length_scale: float | None = None,
    velocity_scale: float = 5.0,
) -> ControlAffineSystem:
    r"""Sliding contact on the edge $f_t = -\sigma\mu_c f_n$ of the friction cone.

    The frictionless state, inputs and outputs, with $\lambda = u + \sigma\mu_c d$,
    $D = \rho^2 + u\lambda$, $\dot\omega = (\lambda(K - F_n) + \tau)/D$,
    $f_n = K - u\dot\omega - F_n$ and
    $\dot v_T = -\sigma\mu_c f_n + F_T + \omega(v_{FN} + u\omega)$ (docs: Model,
    "Sliding"), where $K = K_0 - a_{FN}$. Hence
    $g_N = (0, 0, -\lambda/D, \sigma\mu_c\rho^2/D, 0, 1)$ and $g_T = e_5$.
    `sigma` is the slip sign ±1; μ_c is `system.contact_mu` (finite). The fields
    are singular where $D = 0$ (Painlevé), which needs $\mu_c d > 2\rho$.

    **Arguments**

    - `system`: a `pushjax.PushSystem` (polygon, contact edge, finger radius `r`,
      support friction μ and g; its `contact_mu` is used by sliding only).
    - `drift`: `"corrected"` (default) or `"printed"`, the paper's (9) with zero
      drift for $v_{FT}$, $v_{FN}$ (see the module docstring, "Erratum").
    - `support_friction`: include the support friction terms; default: when
      `system.support_mu > 0`. With `False` the fields are those of μ = 0.
    - `length_scale` $L$ (default ρ, cm) and `velocity_scale` $V$ (default 5 cm/s,
      the paper's push speed) set the scales of the dimensionless rank test: states
      $(L, L, V/L, V, V, V)$ (rolling: without $v_T$), outputs $(L, V, V)$,
      accelerations $A = V^2/L$, or $\max(V^2/L, \mu g)$ with support friction,
      and time $\sqrt{L/A}$ ($= L/V$ without friction).
    - `sigma`: the slip sign, `+1` or `-1`.

    **Returns** the 6-state `ControlAffineSystem`.
    """
    if sigma not in (1, -1):
        raise InputError(f"sigma: must be +1 or -1, got {sigma!r}")
    return _contact_system(
        system, "sliding", float(sigma), drift, support_friction, length_scale, velocity_scale
    )


def rolling_contact_system(
    system: PushSystem,
    *,
    drift: Literal["corrected", "printed"] = "corrected",
    support_friction: bool | None = None,
    length_scale: float | None = None,
    velocity_scale: float = 5.0,
) -> ControlAffineSystem:
    r"""Rolling contact (no slip): the 5-state $x = (s, u, \omega, v_{FT}, v_{FN})$.

    $v_T = v_{FT} + d\omega$ is not a state, and $u + s$ is constant. With
    $D = u^2 + d^2 + \rho^2$ (docs: Model, "Rolling"; $a_{Fn} = -a_{FN}$):
    $$f = \Big(r\omega,\ -r\omega,\ \frac{r u\omega^2 + d F_T - u F_n + \tau}{D},\
      \omega v_{FN},\ -\omega v_{FT}\Big),\quad
      g_T = \Big(0, 0, -\frac{d}{D}, 1, 0\Big),\quad
      g_N = \Big(0, 0, -\frac{u}{D}, 0, 1\Big).$$
    Output $(s, v_{FT}, v_{FN})$. The GHO map uses $(s, u, \omega)$ (n = 3).

    **Arguments**

    - `system`: a `pushjax.PushSystem` (polygon, contact edge, finger radius `r`,
      support friction μ and g; its `contact_mu` is used by sliding only).
    - `drift`: `"corrected"` (default) or `"printed"`, the paper's (9) with zero
      drift for $v_{FT}$, $v_{FN}$ (see the module docstring, "Erratum").
    - `support_friction`: include the support friction terms; default: when
      `system.support_mu > 0`. With `False` the fields are those of μ = 0.
    - `length_scale` $L$ (default ρ, cm) and `velocity_scale` $V$ (default 5 cm/s,
      the paper's push speed) set the scales of the dimensionless rank test: states
      $(L, L, V/L, V, V, V)$ (rolling: without $v_T$), outputs $(L, V, V)$,
      accelerations $A = V^2/L$, or $\max(V^2/L, \mu g)$ with support friction,
      and time $\sqrt{L/A}$ ($= L/V$ without friction).

    **Returns** the 5-state `ControlAffineSystem`.
    """
    return _contact_system(
        system, "rolling", 0.0, drift, support_friction, length_scale, velocity_scale
    )
