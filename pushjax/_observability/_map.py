r"""Maps of observability over the contact position $u$ and the angular velocity $\omega$.

For a base state $x$ of one of the paper's systems, `observability_map` varies
$u$ (state 1) over a grid on the contact edge and $\omega$ (state 2) over a grid,
holding the other states, and evaluates at every grid point the rank test of the
codistribution (`pushjax.observability_report`) and the conditioning of the GHO
map's Jacobian (`pushjax.gho_conditioning`). `pushjax observability --plot` draws
$\log_{10}$ of both condition numbers from it.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .._types import Array
from ._codistribution import ObservabilityReport, observability_report
from ._gho_map import GHOConditioning, gho_conditioning
from ._systems import ControlAffineSystem

__all__ = ["ObservabilityMap", "observability_map"]


class ObservabilityMap(NamedTuple):
    """Reports on a `(len(omega), len(u))` grid (`omega` along axis 0).

    - `u`, `omega`: the grid values (cm, rad/s).
    - `states`: `(len(omega), len(u), n)`, the states evaluated.
    - `codistribution`: an `ObservabilityReport` with `(len(omega), len(u))` leading axes.
    - `gho`: a `GHOConditioning` with the same leading axes.
    """

    u: Array
    omega: Array
    states: Array
    codistribution: ObservabilityReport
    gho: GHOConditioning


def observability_map(
    system: ControlAffineSystem, base_state, u, omega, order: int = 3
) -> ObservabilityMap:
    """Codistribution and GHO conditioning over the grid `u` × `omega` around `base_state`.

    Pure; `jax.jit` it with `order` static (`eqx.filter_jit` does so for Python ints).

    **Arguments**

    - `system`: one of the paper's systems (state 1 is $u$, state 2 is $\\omega$).
    - `base_state`: the full state whose other entries are held, system units.
    - `u`: `(U,)` contact positions on the edge, cm.
    - `omega`: `(W,)` angular velocities, rad/s.
    - `order`: the longest word of the codistribution (default 3).

    **Returns** an `ObservabilityMap` on the `(W, U)` grid; `pushjax.plot_observability_map`
    draws it.
    """
    base = jnp.asarray(base_state, dtype=float)
    u, omega = jnp.asarray(u, dtype=float), jnp.asarray(omega, dtype=float)
    grid_w, grid_u = jnp.meshgrid(omega, u, indexing="ij")
    states = jnp.broadcast_to(base, (*grid_u.shape, base.shape[0]))
    states = states.at[..., 1].set(grid_u).at[..., 2].set(grid_w)
    flat = states.reshape(-1, base.shape[0])
    reports = jax.vmap(lambda x: observability_report(system, x, order))(flat)
    gho = jax.vmap(lambda x: gho_conditioning(system, x))(flat)
    shape = grid_u.shape
    reshape = lambda tree: jax.tree.map(lambda a: a.reshape(*shape, *a.shape[1:]), tree)  # noqa: E731
    return ObservabilityMap(u, omega, states, reshape(reports), reshape(gho))
