"""The installed version of pushjax, from the package metadata (`pyproject.toml`)."""

import importlib.metadata

__all__ = ["__version__"]

__version__ = importlib.metadata.version("pushjax")
