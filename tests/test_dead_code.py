"""No dead names or rules: every `__all__` lists what its module defines and what leaves
it, and every path pattern in the configuration matches something.

A private module's `__all__` is its interface to the rest of the package: the names
its package `__init__` re-exports, or that another module (of pushjax, the tests or
the benchmarks) imports from it. A name listed there that nothing takes is dead; so is
a name that does not exist. Read with `ast`, so nothing is imported.
"""

from __future__ import annotations

import ast
import fnmatch
import importlib.util
import os
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "pushjax"
USERS = [PACKAGE, ROOT / "tests", ROOT / "benchmarks"]


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _parse(path: Path) -> ast.Module:
    return ast.parse(path.read_text(), str(path))


def _defined(tree: ast.Module) -> set[str]:
    """Names bound at the top level of a module."""
    names = set()
    for node in tree.body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            names.add(node.name)
        elif isinstance(node, ast.Assign | ast.AnnAssign):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names |= {n.id for t in targets for n in ast.walk(t) if isinstance(n, ast.Name)}
        elif isinstance(node, ast.Import | ast.ImportFrom):
            names |= {a.asname or a.name.split(".")[0] for a in node.names}
    return names


def _all(tree: ast.Module) -> list[str] | None:
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets
        ):
            return [ast.literal_eval(e) for e in node.value.elts]
    return None


def _imported_names(path: Path) -> set[tuple[str, str]]:
    """`(module, name)` for every `from module import name` in `path`."""
    if path.is_relative_to(PACKAGE):
        name = _module_name(path)
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    else:
        package = None
    found = set()
    for node in ast.walk(_parse(path)):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                if package is None:
                    continue
                module = importlib.util.resolve_name(
                    "." * node.level + (node.module or ""), package
                )
            else:
                module = node.module or ""
            found |= {(module, alias.name) for alias in node.names}
    return found


def _commands() -> set[str]:
    """The CLI command modules, which `pushjax._cli._main` imports by name for `register`."""
    for node in _parse(PACKAGE / "_cli" / "_main.py").body:
        if isinstance(node, ast.Assign) and node.targets[0].id == "COMMANDS":
            return set(ast.literal_eval(node.value))
    raise AssertionError("pushjax._cli._main.COMMANDS not found")


MODULES = sorted(PACKAGE.rglob("*.py"))


@pytest.mark.parametrize("path", MODULES, ids=[_module_name(p) for p in MODULES])
def test_all_names_exist(path):
    tree = _parse(path)
    names = _all(tree)
    if names is not None:
        assert len(set(names)) == len(names), "a name is listed twice"
        missing = sorted(set(names) - _defined(tree))
        assert not missing, f"in __all__ but not defined: {', '.join(missing)}"


def test_all_names_are_taken_and_reexports_are_listed():
    imports = set()
    for folder in USERS:
        for path in folder.rglob("*.py"):
            imports |= {(m, n, _module_name(path)) for m, n in _imported_names(path)}
    commands = _commands()
    dead, unlisted = [], []
    for path in MODULES:
        name = _module_name(path)
        if path.name.startswith("__") or not path.stem.startswith("_"):
            continue
        listed = _all(_parse(path))
        if listed is None:
            continue
        taken = {n for m, n, user in imports if m == name and user != name}
        if name in commands:
            taken.add("register")
        dead += [f"{name}.{n}" for n in listed if n not in taken]
        init = _module_name(path.parent / "__init__.py")
        reexported = {n for m, n, user in imports if m == name and user == init}
        unlisted += [f"{name}.{n}" for n in sorted(reexported - set(listed))]
    assert not dead, f"in __all__ but imported by no other module: {', '.join(dead)}"
    assert not unlisted, f"re-exported but not in the module's __all__: {', '.join(unlisted)}"


def test_subpackage_exports_reach_the_flat_api():
    top = {n for _, n in _imported_names(PACKAGE / "__init__.py")}
    missing = []
    for init in sorted(PACKAGE.glob("_*/__init__.py")):
        if init.parent.name == "_cli":  # the command line's own: `pushjax._cli:main`
            continue
        missing += [f"{init.parent.name}.{n}" for _, n in _imported_names(init) if n not in top]
    assert not missing, f"not re-exported by pushjax/__init__.py: {', '.join(missing)}"


def test_configured_paths_exist():
    """ruff's per-file ignores and `.gitignore`'s re-includes name existing files."""
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    files = []
    for folder, subfolders, names in os.walk(ROOT):
        subfolders[:] = [d for d in subfolders if not d.startswith(".")]  # .git, .venv, ...
        files += [(Path(folder) / n).relative_to(ROOT).as_posix() for n in names]
    ignores = config["tool"]["ruff"]["lint"].get("per-file-ignores", {})
    unmatched = [glob for glob in ignores if not fnmatch.filter(files, glob)]
    rules = (ROOT / ".gitignore").read_text().splitlines()
    reincluded = [r[1:] for r in rules if r.startswith("!")]
    # `/x` is anchored at the root, `x/` a folder: a file under it must exist.
    patterns = {glob: glob.lstrip("/") + ("*" if glob.endswith("/") else "") for glob in reincluded}
    unmatched += [f"!{glob}" for glob, p in patterns.items() if not fnmatch.filter(files, p)]
    assert not unmatched, f"match no file: {', '.join(unmatched)}"


def test_sources_hold_no_tab_characters():
    """No literal TAB in the Python sources: in a docstring's LaTeX a TAB is what `\\t`
    in a non-raw string becomes (`\\theta`, `\\text` and `\\top` lose their first two
    characters), and the style indents with spaces."""
    tabbed = [
        f"{path.relative_to(ROOT)}:{number}"
        for folder in USERS
        for path in sorted(folder.rglob("*.py"))
        for number, line in enumerate(path.read_text().splitlines(), 1)
        if "\t" in line
    ]
    assert not tabbed, tabbed
