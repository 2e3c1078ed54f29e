"""The `pushjax` command line (layer 9)."""

from ._main import CLIError as CLIError
from ._main import main as main
