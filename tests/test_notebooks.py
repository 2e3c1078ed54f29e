"""Every notebook in `notebooks/` runs top to bottom without an error (nbclient).

Parametrised over `notebooks/*.ipynb`, so new notebooks are picked up. Each runs in a
fresh `python3` kernel with `notebooks/` as its working directory; a cell that raises
fails the test with the cell's traceback. Marked slow (each kernel compiles its own
simulations), but part of the default run.
"""

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))
TIMEOUT_S = 900  # per cell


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
    client.execute()  # raises CellExecutionError on the first failing cell
