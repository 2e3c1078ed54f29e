"""List the public exports of `pushjax` whose docstring is missing or too thin.

    python docs/_hooks/check_docstrings.py [--layer _model ...]

Reads the package statically with griffe and its `griffe_sphinx` extension (as the
API reference does, so `#:` comments document constants), follows each
name that `pushjax/__init__.py` re-exports to its definition, and reports:

- `missing`: no docstring at all;
- `one line`: a docstring of a single line;
- `undocumented args`: function (or class constructor) parameters whose name does not
  appear in the docstring.

Exit status 1 when any export is reported, else 0.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

import griffe

ROOT = Path(__file__).resolve().parents[2]


def _parameters(obj) -> list[str]:
    if obj.is_class:
        init = obj.members.get("__init__")
        if init is not None and not init.is_alias and init.is_function:
            params = init.parameters
        else:  # dataclass-like (eqx.Module, NamedTuple): the fields
            return []
    elif obj.is_function:
        params = obj.parameters
    else:
        return []
    return [p.name for p in params if p.name not in ("self", "cls") and not p.name.startswith("_")]


def _docstring(obj) -> str:
    text = obj.docstring.value if obj.docstring else ""
    if obj.is_class and not text.strip():
        init = obj.members.get("__init__")
        if init is not None and init.docstring:
            text = init.docstring.value
    return text


def problems(obj) -> list[str]:
    text = _docstring(obj)
    if not text.strip():
        return ["missing"]
    out = []
    if len([line for line in text.strip().splitlines() if line.strip()]) < 2:
        out.append("one line")
    if obj.is_class:
        init = obj.members.get("__init__")
        if init is not None and init.docstring:
            text = text + "\n" + init.docstring.value
    missing = [p for p in _parameters(obj) if not re.search(rf"\b{re.escape(p)}\b", text)]
    if missing:
        out.append("undocumented args: " + ", ".join(missing))
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--layer", action="append", help="only exports from this subpackage")
    args = parser.parse_args(argv)
    package = griffe.load(
        "pushjax",
        search_paths=[str(ROOT)],
        resolve_aliases=True,
        extensions=griffe.load_extensions("griffe_sphinx"),  # `#:` comments, as the docs
    )
    bad = 0
    for name, member in sorted(package.members.items(), key=lambda kv: kv[0].lower()):
        if name.startswith("_") and name != "__version__":
            continue
        if not member.is_alias:
            continue
        try:
            target = member.final_target
        except griffe.AliasResolutionError:
            continue
        module = target.path.split(".")[1] if "." in target.path else ""
        if args.layer and module not in args.layer:
            continue
        found = problems(target)
        if found:
            bad += 1
            where = f"{target.filepath.relative_to(ROOT)}:{target.lineno}"
            print(f"{name:32s} {where:48s} {'; '.join(found)}")
    print(f"{bad} export(s) reported", file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
