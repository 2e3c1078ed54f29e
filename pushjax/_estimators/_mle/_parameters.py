r"""The parts of the maximum-likelihood estimator that every other part uses: its
constants, status flags (`MLEStatus`) and data (`MLEData`), the unknowns θ (their
layout, the rest state and the system they describe), and the pushable edges. The
method is in the package docs (`pushjax._estimators._mle`); the estimator's settings
are `MLEEstimator` (`_estimator`)."""

from __future__ import annotations

import enum
from typing import TYPE_CHECKING, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..._errors import InputError
from ..._model._dynamics import contact_frame
from ..._model._push import finger_motion
from ..._model._system import PushSystem
from ..._types import Array

if TYPE_CHECKING:
    from ._estimator import MLEEstimator

__all__ = ["MLEData", "MLEStatus", "pushable_edges"]

INITIALS = ("rest", "full")
#: How the on-line updates fit (`MLEEstimator.online`, package docs "Online use").
ONLINE = ("refit", "linearised")
#: The linearised updates restart (grid and steps) at their first this many
#: re-linearisations (updates 0, 1 and 3), on the samples up to the third of them.
LINEARISED_RESTARTS = 3
#: The Marquardt damping of a linearised update (dimensionless, `marquardt_step`): it
#: only keeps an early, nearly singular information matrix from giving a wild step.
LINEARISED_DAMPING = 1e-9
MEASUREMENTS = ("angle", "force", "both")
#: The forward models of Coulomb contact (`MLEEstimator.forward`): `pushjax.simulate`
#: (adaptive steps, events located by root finding) or `pushjax.simulate_grid` (fixed
#: Runge–Kutta steps synchronous with the samples).
FORWARDS = ("events", "grid")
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

    `AT_BOUND`, `ILL_CONDITIONED` and `FAILED`: see the package docstring's "Status".
    """

    OK = 0
    AT_BOUND = 1  # û₀ on an end of the edge, or ŝ₀ on an end of `s0_bounds`
    ILL_CONDITIONED = 2  # JᵀJ singular: some unknown is not seen (its std is inf)
    FAILED = 4  # no finite fit: every solve failed, or the data are not finite

    @property
    def label(self) -> str:
        return "|".join(f.name.lower() for f in MLEStatus if f and f in self) or "ok"


def _count(value, where: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise InputError(f"{where}: must be an integer >= {minimum}, got {value!r}")
    return int(value)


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
    """The model's initial state `(n,)` from the state unknowns (package docs)."""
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


def pushable_edges(system: PushSystem) -> tuple[int, ...]:
    """The edges of `system.polygon` a finger can push: those with the centroid strictly
    inside (d > 0), as `pushjax.PushSystem` requires. Returns a tuple of indices (static)."""
    polygon = system.polygon
    d = np.asarray(polygon.edge_distance)
    return tuple(int(e) for e in np.flatnonzero(d > 1e-12 * float(polygon.circumradius)))
