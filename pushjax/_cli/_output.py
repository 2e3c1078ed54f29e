"""Writing the commands' figures to files."""

from __future__ import annotations

__all__ = ["save_figure"]

#: Resolution of every PNG the commands write.
DPI = 120


def save_figure(fig, path) -> None:
    """Write `fig` to `path` (format from the suffix) at `DPI`, then close it.

    The figures come from pyplot (`pushjax.plot_*` with no `axes`), on whatever backend
    matplotlib picks: Agg when there is no display, or `MPLBACKEND`. Closing releases
    them, as a long-running process (tests, a notebook) would otherwise keep them all.
    """
    import matplotlib.pyplot as plt

    try:
        fig.savefig(path, dpi=DPI)
    finally:
        plt.close(fig)
