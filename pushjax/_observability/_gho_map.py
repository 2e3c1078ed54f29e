r"""The Gauthier–Hammouri–Othman map $\Phi$ and the conditioning of $\partial\Phi/\partial x$.

The GHO observer (Gauthier, Hammouri and Othman 1992; the paper's Theorem 4 and
(13)) works in the coordinates
$$\Phi(x) = \big(h,\ L_f h,\ \dots,\ L_f^{n-1} h\big)(x)$$
of one output $h$ and the drift $f$, for the $n$ unknown states. It needs
$\partial\Phi/\partial x$ invertible and inverts it at every step, so where that
Jacobian is singular or ill-conditioned the observer cannot work (docs: Model, "The
GHO observer", *Locality*). For the paper's systems $h = s$ and the unknown states are
$(s, u, \omega, v_T)$ (frictionless and sliding, $n = 4$:
$\Phi = (s, r\omega, r L_f\omega, r L_f^2\omega)$) or $(s, u, \omega)$ (rolling,
$n = 3$); $v_{FT}$, $v_{FN}$ are known, so their columns are left out
(`ControlAffineSystem.gho_states`).

The drift is the system's $f$ (zero input, constant world-frame finger velocity with
the corrected drift). With the paper's printed drift, $L_f^3 s$ (frictionless)
differs, and so does the singular set.

**Conditioning.** As for the codistribution (`pushjax.observability_rank`), rows and
columns are made dimensionless: row $k$ ($L_f^k h$) by $T^k / Y$ and column $i$ by
the state scale $X_i$. The report gives the singular values of the scaled Jacobian,
their ratio (the condition number), and its determinant.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .._types import Array
from ._codistribution import default_rtol
from ._lie import lie_derivatives
from ._systems import ControlAffineSystem

__all__ = ["GHOConditioning", "gho_conditioning", "gho_jacobian", "gho_map"]


class GHOConditioning(NamedTuple):
    """Conditioning of the scaled $\\partial\\Phi/\\partial x$ at one state.

    - `singular_values`: `(n,)`, descending.
    - `normalised_singular_values`: divided by the largest.
    - `condition_number`: largest over smallest (`inf` where singular).
    - `determinant`: of the scaled Jacobian (its sign shows which side of the
      singular set the state is on).
    - `rank`: singular values above `rtol` times the largest
      (`1e3 · n · eps`, as for the codistribution).
    """

    singular_values: Array
    normalised_singular_values: Array
    condition_number: Array
    determinant: Array
    rank: Array


def _num(system: ControlAffineSystem) -> int:
    return len(system.gho_states)


def gho_map(system: ControlAffineSystem, x, output: int = 0) -> Array:
    r"""$\Phi(x) = (h, L_f h, \dots, L_f^{n-1} h)$ for output `output`, shape `(n,)`,
    with `n = len(system.gho_states)` and $f$ the drift.

    **Arguments**

    - `system`: a `ControlAffineSystem` (e.g. `pushjax.frictionless_contact_system`).
    - `x`: the full state of the system, in its units.
    - `output`: index of the output $h$ (default 0: $s$ for the paper's systems).

    **Returns** `(n,)`: row $k$ is $L_f^k h$, in the output's units per $\mathrm{s}^k$.
    """
    n = _num(system)
    return lie_derivatives(system.output(output), system.drift, n - 1)(jnp.asarray(x, float))


def gho_jacobian(system: ControlAffineSystem, x, output: int = 0) -> Array:
    r"""$\partial\Phi/\partial x$ at `x`, columns restricted to `system.gho_states`:
    `(n, n)`. Unscaled (units of $L_f^k h$ per unit of each state).

    Uses `system.localised(x, n - 1)`: $\Phi$'s last row needs the drift's derivatives
    up to order $n - 1$ only.

    **Arguments**

    - `system`: a `ControlAffineSystem`.
    - `x`: the full state, in the system's units.
    - `output`: index of the output $h$ (default 0).

    **Returns** the `(n, n)` Jacobian.
    """
    x = jnp.asarray(x, dtype=float)
    local = system.localised(x, _num(system) - 1)
    jac = jax.jacfwd(lambda z: gho_map(local, z, output))(x)
    return jac[:, jnp.asarray(system.gho_states)]


def gho_conditioning(system: ControlAffineSystem, x, output: int = 0) -> GHOConditioning:
    """The conditioning of the dimensionless GHO Jacobian at `x` (module docstring).

    Pure and single-state; `jax.vmap` it over states.

    **Arguments**

    - `system`: a `ControlAffineSystem` (its state, output and time scales are used).
    - `x`: the full state, in the system's units.
    - `output`: index of the output $h$ (default 0).

    **Returns** a `GHOConditioning` (dimensionless singular values, condition number,
    determinant, rank).
    """
    n = _num(system)
    jac = gho_jacobian(system, x, output)
    cols = system.state_scales[jnp.asarray(system.gho_states)]
    rows = system.time_scale ** jnp.arange(n) / system.output_scales[output]
    scaled = rows[:, None] * jac * cols[None, :]
    sv = jnp.linalg.svd(scaled, compute_uv=False)
    top = sv[0]
    # Zero Jacobian: normalise by 1 rather than divide 0 by 0.
    safe_top = jnp.where(top > 0, top, 1.0)
    smallest = sv[-1]
    condition = jnp.where(smallest > 0, top / jnp.where(smallest > 0, smallest, 1.0), jnp.inf)
    rank = jnp.sum(sv > default_rtol(n, n) * top) * (top > 0)
    return GHOConditioning(
        singular_values=sv,
        normalised_singular_values=sv / safe_top,
        condition_number=condition,
        determinant=jnp.linalg.det(scaled),
        rank=rank.astype(jnp.int32),
    )
