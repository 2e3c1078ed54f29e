"""Plot of an observability map: condition numbers over (u, omega)."""

from __future__ import annotations

import numpy as np

from .._observability._map import ObservabilityMap
from ._axes import figure_axes

__all__ = ["plot_observability_map"]


def plot_observability_map(
    omap: ObservabilityMap, *, axes=None, base_state=None, title: str | None = None
):
    r"""Draw $\log_{10}$ of the condition numbers of `omap` over $(u, \omega)$.

    **Arguments**

    - `omap`: a `pushjax.ObservabilityMap` from `pushjax.observability_map`, on a grid
      of `u` (cm) and `omega` (rad/s).
    - `axes`: two matplotlib Axes, `[codistribution, GHO map]`; `None` makes a new
      figure, 11 × 4.4 in. Each gets its own colour bar.
    - `base_state`: the state the map was taken around, `(s, u, omega, ...)`; its
      `(u, omega)` is marked with a white cross. `None` marks nothing.
    - `title`: figure title (`suptitle`); none if empty.

    Left: the scaled codistribution (`ObservabilityReport.condition_number`); right:
    the scaled GHO Jacobian $\partial\Phi/\partial x$. Grid points where the matrix is
    rank deficient (condition number `inf`) are drawn at the top of the colour scale
    and outlined in red. The condition numbers are dimensionless.

    **Returns** the matplotlib Figure.
    """
    fig, axes = figure_axes(axes, (1, 2), "axes", figsize=(11, 4.4), constrained_layout=True)
    u, omega = np.asarray(omap.u), np.asarray(omap.omega)
    panels = [
        ("codistribution (rank test)", omap.codistribution.condition_number),
        (r"GHO map $\partial\Phi/\partial x$", omap.gho.condition_number),
    ]
    for ax, (name, cond) in zip(axes[0], panels, strict=True):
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
    return fig
