"""Writing the commands' output: figures, and the folders they go to."""

from __future__ import annotations

from pathlib import Path

__all__ = ["save_figure", "writable_directory"]

#: Resolution of every PNG the commands write.
DPI = 120

#: The file a folder is probed with before a command runs (removed at once).
PROBE = ".pushjax-write-probe"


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


def writable_directory(value, option: str) -> Path:
    """The folder `value` of `option`, created if need be, once a probe file could be
    written in it and removed: a command checks its output folder before it reads or
    fits anything.

    **Returns** the `Path`. Raises `CLIError`, one line naming `option`, the folder and
    the reason (it is a file, a parent is a file, no permission, ...), otherwise.
    """
    from ._main import CLIError

    out = Path(value)
    if out.exists() and not out.is_dir():
        raise CLIError(f"pushjax: error: {option}: {out} exists and is not a folder")
    probe = out / PROBE
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        where = "" if e.filename in (None, str(out), str(probe)) else f" ({e.filename})"
        raise CLIError(
            f"pushjax: error: {option}: cannot write to {out}{where}: {e.strerror or e}"
        ) from None
    return out
