"""The package's layers import downward only, and its modules import without cycles.

The layers, bottom to top (a module imports only from its own layer or those below
it, so that each concept can be read without the ones built on it): the base modules
(`_types`, `_errors`, `_version`), then model, simulation, observability, estimators,
sensing, calibration, experiments, plotting, cli. The test reads every module's
imports with `ast` (function-local imports included, since they run too) and fails
on an import of a higher layer, on a cycle between modules (of the imports that run:
not those for type annotations only), and on a module that belongs to no layer. The
top-level `pushjax/__init__.py` (the flat public API) and `__main__.py` may import
anything.
"""

from __future__ import annotations

import ast
import importlib.util
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "pushjax"

BASE = ("_types", "_errors", "_version")
LAYERS = (
    "_model",
    "_simulation",
    "_observability",
    "_sensing",
    "_estimators",
    "_calibration",
    "_experiments",
    "_plotting",
    "_cli",
)
TOP = ("pushjax", "pushjax.__main__")


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _type_only(tree: ast.AST) -> set[int]:
    """The ids of the import nodes under `if TYPE_CHECKING:`, which never run."""
    ids = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and ast.unparse(node.test) in (
            "TYPE_CHECKING",
            "typing.TYPE_CHECKING",
        ):
            ids.update(id(n) for stmt in node.body for n in ast.walk(stmt))
    return ids


def _imports(path: Path, runtime: bool = False) -> set[str]:
    """The pushjax modules that `path` imports (resolved to module names); with
    `runtime`, leaving out the imports for type annotations only (`TYPE_CHECKING`)."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    tree = ast.parse(path.read_text(), str(path))
    skip = _type_only(tree) if runtime else set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.ImportFrom):
            base = (
                importlib.util.resolve_name("." * node.level + (node.module or ""), package)
                if node.level
                else node.module or ""
            )
            if base.split(".")[0] != "pushjax":
                continue
            for alias in node.names:
                # `from . import _x` names a module; `from ._x import y` names a value.
                candidate = f"{base}.{alias.name}"
                found.add(candidate if _exists(candidate) else base)
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.split(".")[0] == "pushjax")
    return found


def _exists(module: str) -> bool:
    rel = Path(*module.split(".")[1:])
    return (PACKAGE / rel).with_suffix(".py").is_file() or (PACKAGE / rel / "__init__.py").is_file()


def _layer(module: str) -> int | None:
    """-1 for the base modules, 0.. for the layers, None for the top level or unknown."""
    parts = module.split(".")
    if module in TOP:
        return None
    if len(parts) >= 2 and parts[1] in BASE:
        return -1
    if len(parts) >= 2 and parts[1] in LAYERS:
        return LAYERS.index(parts[1])
    raise AssertionError(f"{module} belongs to no layer: add it to a subpackage")


def _graph(runtime: bool = False) -> dict[str, set[str]]:
    return {_module_name(p): _imports(p, runtime) for p in sorted(PACKAGE.rglob("*.py"))}


def test_every_module_belongs_to_a_layer():
    for module in _graph():
        _layer(module)  # raises for a stray module


def test_imports_go_downward_only():
    upward = []
    for module, imported in _graph().items():
        mine = _layer(module)
        if mine is None:
            continue
        for target in imported:
            theirs = _layer(target)
            if theirs is None:
                upward.append(f"{module} imports the top-level package ({target})")
            elif theirs > mine:
                upward.append(
                    f"{module} ({LAYERS[mine] if mine >= 0 else 'base'}) imports "
                    f"{target} ({LAYERS[theirs]})"
                )
    assert not upward, "upward imports:\n" + "\n".join(sorted(upward))


def test_no_import_cycles():
    # An import for type annotations only (`if TYPE_CHECKING:`) never runs, so it
    # makes no cycle: the MLE's parts name `MLEEstimator` in their annotations, and
    # its module imports them.
    graph = _graph(runtime=True)
    # Package __init__ files re-export their modules; an edge into a package means its
    # __init__ (and so every module it re-exports).
    state: dict[str, int] = {}
    cycles = []

    def visit(node, stack):
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if nxt == node or nxt not in graph or nxt in TOP:
                continue
            if state.get(nxt) == 1:
                cycles.append(" -> ".join(stack[stack.index(nxt) :] + [nxt]))
            elif nxt not in state:
                visit(nxt, stack)
        stack.pop()
        state[node] = 2

    for node in graph:
        if node not in state:
            visit(node, [])
    assert not cycles, "import cycles:\n" + "\n".join(cycles)


@pytest.mark.parametrize(
    "source, target, expected",
    [
        # The checker itself: an upward and a downward import, resolved from source text.
        ("pushjax._model._geometry", "pushjax._cli._main", True),
        ("pushjax._cli._main", "pushjax._model._geometry", False),
        ("pushjax._experiments._trial", "pushjax._experiments._plant", False),
    ],
)
def test_the_layer_order_flags_upward_imports(source, target, expected):
    assert (_layer(target) > _layer(source)) is expected


def test_type_only_imports_are_left_out_of_the_runtime_graph():
    """The checker itself: an import under `if TYPE_CHECKING:` is in the full graph
    (the layer rule) but not in the runtime one (the cycle rule)."""
    module = PACKAGE / "_estimators" / "_mle" / "_fit.py"
    assert "pushjax._estimators._mle._estimator" in _imports(module)
    assert "pushjax._estimators._mle._estimator" not in _imports(module, runtime=True)
    assert "pushjax._estimators._mle._model" in _imports(module, runtime=True)
