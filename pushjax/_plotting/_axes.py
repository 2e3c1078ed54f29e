"""The axes a plotting function draws on: the caller's, or a new figure's.

No backend is chosen here: a new figure comes from `matplotlib.pyplot`, on whatever
backend the session uses (inline in Jupyter, a window in a script, Agg when there is
no display or `MPLBACKEND=Agg`). matplotlib is imported on first use, so
`import pushjax` does not import it.
"""

from __future__ import annotations

import math

import numpy as np

from .._errors import InputError

__all__ = ["figure_axes"]


def figure_axes(axes, shape: tuple[int, int], where: str, **figure_options):
    """`(figure, axes)` with `axes` an object array of matplotlib Axes of `shape`.

    `axes=None` makes a new pyplot figure with `plt.subplots(*shape, **figure_options)`;
    otherwise `axes` is one Axes (for `shape == (1, 1)`) or a sequence of
    `prod(shape)` Axes, in row-major order, all on one figure, and `figure_options`
    are ignored. `where` names the argument in the error for a wrong count.
    """
    count = math.prod(shape)
    if axes is None:
        import matplotlib.pyplot as plt

        fig, new = plt.subplots(*shape, squeeze=False, **figure_options)
        return fig, new
    flat = [axes] if hasattr(axes, "figure") else list(np.ravel(np.asarray(axes, dtype=object)))
    if len(flat) != count or not all(hasattr(a, "figure") for a in flat):
        raise InputError(f"{where}: expected {count} matplotlib Axes, got {axes!r}")
    if any(a.figure is not flat[0].figure for a in flat):
        raise InputError(f"{where}: the Axes must all be on one figure")
    given = np.empty(count, dtype=object)
    given[:] = flat
    return flat[0].figure, given.reshape(shape)
