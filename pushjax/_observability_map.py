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

from ._gho_map import GHOConditioning, gho_conditioning
from ._observability import ObservabilityReport, observability_report
from ._observability_systems import ControlAffineSystem
from ._types import Array

__all__ = ["ObservabilityMap", "observability_map", "plot_observability_map"]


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


def plot_observability_map(omap: ObservabilityMap, path, *, base_state=None, title=None) -> None:
    r"""Draw $\log_{10}$ of the condition numbers of `omap` over $(u, \omega)$ to `path`.

    Left: the scaled codistribution (`ObservabilityReport.condition_number`); right:
    the scaled GHO Jacobian $\partial\Phi/\partial x$. Grid points where the matrix is
    rank deficient (condition number `inf`) are drawn at the top of the colour scale
    and outlined. `base_state` marks the state the map was taken around.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    u, omega = np.asarray(omap.u), np.asarray(omap.omega)
    panels = [
        ("codistribution (rank test)", omap.codistribution.condition_number),
        (r"GHO map $\partial\Phi/\partial x$", omap.gho.condition_number),
    ]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.4), constrained_layout=True)
    for ax, (name, cond) in zip(axes, panels, strict=True):
        cond = np.asarray(cond, dtype=float)
        finite = np.isfinite(cond) & (cond > 0)
        logc = np.full(cond.shape, np.nan)
        logc[finite] = np.log10(cond[finite])
        top = np.nanmax(logc) if finite.any() else 1.0
        logc[~finite] = top
        mesh = ax.pcolormesh(u, omega, logc, shading="nearest", cmap="viridis")
        if (~finite).any():
            ax.contour(u, omega, (~finite).astype(float), levels=[0.5], colors="r", linewidths=1)
        fig.colorbar(mesh, ax=ax, label=r"$\log_{10}$ condition number")
        if base_state is not None:
            ax.plot(float(base_state[1]), float(base_state[2]), "w+", ms=10, mew=2)
        ax.set_xlabel("u (cm)")
        ax.set_ylabel(r"$\omega$ (rad/s)")
        ax.set_title(name)
    if title:
        fig.suptitle(title)
    fig.savefig(path, dpi=120)
    plt.close(fig)
