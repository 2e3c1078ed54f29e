"""Every notebook in `notebooks/` runs top to bottom without an error (nbclient), and
shows each of its figures inline, once.

Parametrised over `notebooks/*.ipynb`, so new notebooks are picked up. Each runs in a
fresh `python3` kernel with `notebooks/` as its working directory; a cell that raises
fails the test with the cell's traceback. The kernel gets the environment without
`MPLBACKEND` (CI sets it to Agg) and without `EQX_ON_ERROR` (so Equinox's
runtime checks raise, their default), as in a Jupyter session, so matplotlib uses the
kernel's inline backend: a library that selected a backend itself would lose the
figures, and a cell that also returned its Figure would show it twice. Marked slow
(each kernel compiles its own simulations), but part of the default run. The kernels
compile with most of XLA's optimisations off (`_pushjax_cli.QUICK_COMPILE_ENV`, as the
files in `conftest.QUICK_COMPILE_FILES`): the notebooks check that every cell
runs and draws, not round-off, and nearly all of their time is compiling.
"""

import os
import re
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

from _pushjax_cli import QUICK_COMPILE_ENV

NOTEBOOKS = sorted((Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))
TIMEOUT_S = 900  # per cell
#: A call that makes one new figure: a `pushjax.plot_*` function or `plt.subplots`.
FIGURE_CALL = re.compile(r"\bplot_\w+\(|\bplt\.subplots\(")


def _images(cell) -> int:
    return sum("image/png" in output.get("data", {}) for output in cell.outputs)


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs(path):
    notebook = nbformat.read(path, as_version=4)
    client = NotebookClient(
        notebook,
        timeout=TIMEOUT_S,
        kernel_name="python3",
        resources={"metadata": {"path": str(path.parent)}},
    )
    # Equinox's default runtime checks (`raise`), as in a user's kernel: the rest of the
    # suite runs with `EQX_ON_ERROR=nan` (conftest.py).
    env = {k: v for k, v in os.environ.items() if k not in ("MPLBACKEND", "EQX_ON_ERROR")}
    env.update(QUICK_COMPILE_ENV)
    client.execute(env=env)  # raises CellExecutionError on the first failing cell
    for k, cell in enumerate(notebook.cells):
        if cell.cell_type == "code":
            figures = len(FIGURE_CALL.findall(cell.source))
            assert _images(cell) == figures, f"cell {k}: {figures} figure(s) drawn"
