"""MkDocs hook: the pages that are generated at build time, so that they never go stale.

- `cli.md`: the `--help` of every `pushjax` command, from `build_parser()`;
- `api/*.md`: one page per layer, listing every name that `pushjax/__init__.py`
  re-exports (read with `ast`, grouped by the subpackage it comes from), each rendered
  by mkdocstrings from its docstring;
- `examples/index.md` and the notebooks of `notebooks/`, rendered by mkdocs-jupyter
  (at `notebooks/<name>/` in the site);
- `results/index.md`: the results pages that the benchmark scripts wrote to
  `docs/results/<name>.md` (committed when regenerated), or, for a benchmark whose
  page is missing, the command that writes it.

The nav entries `api/index.md`, `examples/index.md` and `results/index.md` of
`mkdocs.yml` become sections holding the generated pages.
"""

from __future__ import annotations

import ast
import contextlib
import os
from pathlib import Path

import yaml
from mkdocs.plugins import event_priority
from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "pushjax"
NOTEBOOKS = ROOT / "notebooks"
BENCHMARKS = ROOT / "benchmarks"
RESULTS = ROOT / "docs" / "results"

#: Titles of the layers (subpackages) in the API reference, in layer order. A
#: subpackage that is not listed here still gets its page, titled by its name.
LAYERS = {
    "_errors": "Errors",
    "_model": "Model",
    "_simulation": "Simulation",
    "_observability": "Observability",
    "_estimators": "Observers and estimators",
    "_sensing": "Sensing",
    "_calibration": "Calibration",
    "_experiments": "Experiments",
    "_plotting": "Plotting",
    "_cli": "Command line",
}

#: Width of the generated `--help` text.
HELP_COLUMNS = 96


# --- API reference ----------------------------------------------------------------


def public_api() -> dict[str, list[str]]:
    """`{subpackage: [exported names, in the order of pushjax/__init__.py]}`."""
    tree = ast.parse((PACKAGE / "__init__.py").read_text())
    groups: dict[str, list[str]] = {}
    for node in tree.body:
        if isinstance(node, ast.ImportFrom) and node.level == 1 and node.module:
            layer = node.module.split(".")[0]
            for alias in node.names:
                name = alias.asname or alias.name
                if name.startswith("_") and name != "__version__":
                    continue
                groups.setdefault(layer, []).append(name)
    ordered = [k for k in LAYERS if k in groups] + sorted(k for k in groups if k not in LAYERS)
    return {k: groups[k] for k in ordered}


def _layer_slug(layer: str) -> str:
    return layer.strip("_") or "package"


def _layer_title(layer: str) -> str:
    return LAYERS.get(layer, layer.strip("_").replace("_", " ").capitalize())


def _layer_summary(layer: str) -> str:
    init = PACKAGE / layer / "__init__.py"
    if not init.exists():
        return ""
    return ast.get_docstring(ast.parse(init.read_text())) or ""


def api_pages() -> dict[str, str]:
    """`{src_uri: markdown}` of the API reference."""
    groups = public_api()
    pages = {}
    index = [
        "# API reference",
        "",
        "The public API is flat: every name below is imported as `pushjax.NAME`",
        "(`import pushjax as pj`). It is grouped here by layer; a layer uses only the",
        "layers above it in this list. The pages are generated from the docstrings at",
        "build time.",
        "",
        "| layer | names |",
        "|---|---|",
    ]
    version = []
    for layer, names in groups.items():
        if layer == "_version":
            version = names
            continue
        slug = _layer_slug(layer)
        index.append(f"| [{_layer_title(layer)}]({slug}.md) | {len(names)} |")
        lines = [f"# {_layer_title(layer)}", ""]
        summary = _layer_summary(layer)
        if summary:
            lines += [summary, ""]
        lines += ["Names on this page: " + ", ".join(f"`{n}`" for n in names) + ".", ""]
        for name in names:
            lines += [f"::: pushjax.{name}", ""]
        pages[f"api/{slug}.md"] = "\n".join(lines)
    if version:
        index += ["", "`pushjax.__version__` is the installed package's version string."]
    pages["api/index.md"] = "\n".join(index) + "\n"
    return pages


# --- CLI reference ----------------------------------------------------------------


@contextlib.contextmanager
def _columns(width: int):
    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = str(width)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = old


def cli_page() -> str:
    """The `--help` of `pushjax` and of each command, as one page."""
    import argparse

    from pushjax._cli._main import build_parser

    with _columns(HELP_COLUMNS):
        parser = build_parser()
        top = parser.format_help()
        commands = []
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                helps = {a.dest: a.help for a in action._choices_actions}
                for name, sub in action.choices.items():
                    commands.append((name, helps.get(name) or "", sub.format_help()))
    lines = [
        "# CLI reference",
        "",
        "Generated at build time from the parser of the `pushjax` command",
        "(`pushjax._cli._main.build_parser()`), so it is the `--help` text of the",
        "installed version. Errors a user can fix (a bad scenario, recording or option)",
        "print one line and exit with code 2. Units: cm, s, dyn; angles in degrees on the",
        "command line and in scenario files (see [Getting started](index.md#scenario-files)).",
        "",
        "| command | what it does |",
        "|---|---|",
    ]
    lines += [f"| [`{n}`](#pushjax-{n}) | {h} |" for n, h, _ in commands]
    lines += ["", "```text", top.rstrip(), "```", ""]
    for name, _, text in commands:
        lines += [f"## pushjax {name}", "", "```text", text.rstrip(), "```", ""]
    return "\n".join(lines)


# --- Results ----------------------------------------------------------------------


#: Scripts of `benchmarks/` that are not benchmarks (they write no results page).
NOT_BENCHMARKS = {"run_quick"}  # runs every benchmark's --quick mode, for CI


def benchmarks() -> dict[str, str]:
    """`{name: first docstring line}` of the benchmark scripts (`benchmarks/*.py`, less
    the `_` helpers and `NOT_BENCHMARKS`)."""
    out = {}
    for path in sorted(BENCHMARKS.glob("*.py")):
        if path.name.startswith("_") or path.stem in NOT_BENCHMARKS:
            continue
        doc = ast.get_docstring(ast.parse(path.read_text())) or ""
        first = doc.strip().splitlines()[0] if doc.strip() else path.stem
        out[path.stem] = first.removeprefix("Benchmark: ")
    return out


def _front_matter(path: Path) -> dict:
    text = path.read_text()
    if text.startswith("---\n"):
        end = text.find("\n---", 4)
        if end > 0:
            with contextlib.suppress(yaml.YAMLError):
                return yaml.safe_load(text[4:end]) or {}
    return {}


def result_pages() -> list[str]:
    """The results pages present in `docs/results/`, by name."""
    return sorted(p.stem for p in RESULTS.glob("*.md") if p.stem != "index")


def results_index() -> str:
    present = set(result_pages())
    lines = [
        "# Results",
        "",
        "These pages are written by the benchmark scripts in `benchmarks/`, on the machine",
        "that ran them: each names its CPU, core count, JAX device, date and commit. They",
        "are committed when regenerated, never edited by hand; for a benchmark without a",
        "page the table gives the command that writes it. Timings on a shared machine are",
        "upper bounds.",
        "",
        "| benchmark | what it measures | page |",
        "|---|---|---|",
    ]
    scripts = benchmarks()
    for name, summary in scripts.items():
        if name in present:
            meta = _front_matter(RESULTS / f"{name}.md")
            when = meta.get("date", "")
            machine = meta.get("machine", "")
            commit = meta.get("commit", "")
            machine = f"{machine}, commit {commit}" if machine and commit else machine
            cell = f"[{when}]({name}.md) ({machine})" if machine else f"[{when or name}]({name}.md)"
        else:
            cell = f"not generated: `python benchmarks/{name}.py`"
        lines.append(f"| `{name}` | {summary} | {cell} |")
    extra = sorted(present - set(scripts))
    for name in extra:
        lines.append(f"| `{name}` | (no script of this name) | [{name}]({name}.md) |")
    lines += [
        "",
        "Run a script from the repository root with the project's environment, e.g.",
        "`.venv/bin/python benchmarks/table1.py`; it prints its table, writes its raw",
        "output (JSON and text) to its `--out`, and writes `docs/results/<name>.md`.",
        "Then rebuild the site.",
    ]
    return "\n".join(lines) + "\n"


# --- Examples ---------------------------------------------------------------------


def notebooks() -> dict[str, str]:
    """`{file name: title}` of the notebooks, the title from their first heading."""
    import json

    out = {}
    for path in sorted(NOTEBOOKS.glob("*.ipynb")):
        title = path.stem
        for cell in json.loads(path.read_text())["cells"]:
            if cell["cell_type"] == "markdown":
                first = "".join(cell["source"]).strip().splitlines()
                if first and first[0].startswith("# "):
                    title = first[0][2:].strip()
                break
        out[path.name] = title
    return out


def examples_index() -> str:
    lines = [
        "# Examples",
        "",
        "The notebooks of `notebooks/`, rendered as committed (without outputs; set",
        "`PUSHJAX_DOCS_EXECUTE=true` to execute them during the build, a few minutes).",
        "The test suite runs each one top to bottom (`tests/test_notebooks.py`), with",
        "CI-sized settings and only the public API. To run them yourself:",
        "",
        "```bash",
        '.venv/bin/pip install -e ".[notebooks]" && .venv/bin/jupyter lab notebooks/',
        "```",
        "",
    ]
    lines += [f"- [{t}](../notebooks/{n})" for n, t in notebooks().items()]
    return "\n".join(lines) + "\n"


# --- MkDocs events ----------------------------------------------------------------


def _expand_nav(nav, sections: dict[str, list[tuple[str, str]]]):
    out = []
    for item in nav:
        if isinstance(item, dict):
            ((title, value),) = item.items()
            if isinstance(value, str) and value in sections:
                item = {title: [value, *({t: p} for t, p in sections[value])]}
            elif isinstance(value, list):
                item = {title: _expand_nav(value, sections)}
        out.append(item)
    return out


def on_config(config):
    api = [
        (_layer_title(layer), f"api/{_layer_slug(layer)}.md")
        for layer in public_api()
        if layer != "_version"
    ]
    results = []
    for name in result_pages():
        title = _front_matter(RESULTS / f"{name}.md").get("title") or name
        results.append((str(title), f"results/{name}.md"))
    examples = [(t, f"notebooks/{n}") for n, t in notebooks().items()]
    sections = {"api/index.md": api, "examples/index.md": examples, "results/index.md": results}
    if config.nav:
        config.nav = _expand_nav(config.nav, sections)
    return config


@event_priority(100)  # before mkdocs-jupyter, which must see the notebooks
def on_files(files, config):
    generated = {
        "cli.md": cli_page(),
        "examples/index.md": examples_index(),
        "results/index.md": results_index(),
        **api_pages(),
    }
    for uri, content in generated.items():
        old = files.get_file_from_path(uri)
        if old is not None:
            files.remove(old)
        files.append(File.generated(config, uri, content=content))
    # Real files under the repository root (not virtual ones): mkdocs-jupyter reads a
    # notebook through the file's source directory.
    for name in notebooks():
        uri = f"notebooks/{name}"
        if files.get_file_from_path(uri) is None:
            files.append(File(uri, str(ROOT), config.site_dir, config.use_directory_urls))
    return files
