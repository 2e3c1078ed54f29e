"""Write a benchmark's results as a Markdown page of the documentation site.

Each benchmark script calls `write_page` at its end. The page goes to
`docs/results/<name>.md`, with the machine and the code that produced it named: CPU
model, core count, JAX device kind, date, and the git commit (`commit`). The pages are
committed when regenerated, never edited by hand; `mkdocs build` lists the pages
present.
"""

from __future__ import annotations

import datetime
import os
import platform
import shlex
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
#: What a result depends on: a change here that is not committed makes the page name
#: its commit "with uncommitted changes" (the results pages themselves do not count).
CODE_PATHS = ("pushjax", "benchmarks", "_pushjax_cli.py", "pyproject.toml", "constraints.txt")


def commit() -> str:
    """The checkout's commit (`git rev-parse --short=12 HEAD`), followed by "with
    uncommitted changes" when `CODE_PATHS` differ from it; "unknown" outside git."""

    def git(*args: str) -> str:
        done = subprocess.run(
            ["git", "-C", str(ROOT), *args], capture_output=True, text=True, check=True
        )
        return done.stdout.strip()

    try:
        head = git("rev-parse", "--short=12", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no", "--", *CODE_PATHS)
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return f"{head} with uncommitted changes" if dirty else head


def cpu_model() -> str:
    """The CPU's model name (`/proc/cpuinfo`), else what `platform` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def machine() -> dict[str, str]:
    """The machine and software a result was measured on."""
    import jax

    import pushjax

    devices = jax.devices()
    kinds = sorted({d.device_kind for d in devices})
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    return {
        "cpu": cpu_model(),
        "cores": str(os.cpu_count()),
        "device": f"{len(devices)} × {', '.join(kinds)} ({jax.default_backend()})",
        "date": datetime.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z"),
        "load": "" if load is None else ", ".join(f"{x:.1f}" for x in load),
        "commit": commit(),
        "software": (
            f"pushjax {pushjax.__version__}, jax {jax.__version__}, "
            f"Python {platform.python_version()}"
        ),
    }


def _cell(x) -> str:
    if x is None:
        return "–"
    if isinstance(x, float):
        return f"{x:.4g}"
    return str(x).replace("|", "\\|").replace("\n", " ")


def table(header: Sequence[str], rows: Sequence[Sequence]) -> str:
    """A Markdown table; floats get 4 significant digits, `None` is a dash."""
    lines = [
        "| " + " | ".join(_cell(h) for h in header) + " |",
        "|" + "---|" * len(header),
    ]
    lines += ["| " + " | ".join(_cell(x) for x in row) + " |" for row in rows]
    return "\n".join(lines)


def write_page(
    name: str,
    title: str,
    sections: Sequence[tuple[str, str]],
    *,
    summary: str = "",
    info: dict[str, str] | None = None,
    argv: Sequence[str] | None = None,
    directory: Path | None = None,
) -> Path:
    """Write `docs/results/<name>.md` and return its path.

    `sections` are `(heading, markdown)` pairs (tables from `table`, text, code
    blocks); `summary` is a paragraph under the title; `info` the `machine()` record
    (taken now if not given); `argv` the command line (default `sys.argv`);
    `directory` the folder to write to instead of `docs/results/` (a `--quick` run
    passes its output directory, so that its numbers never reach the site).
    """
    info = machine() if info is None else info
    argv = sys.argv if argv is None else argv
    command = " ".join(["python", f"benchmarks/{name}.py", *map(shlex.quote, argv[1:])])
    short = f"{info['cpu']}, {info['cores']} cores, {info['device']}"
    lines = [
        "---",
        f"title: {_yaml(title)}",
        f"benchmark: {name}",
        f"date: {_yaml(info['date'])}",
        f"machine: {_yaml(short)}",
        f"commit: {_yaml(info.get('commit', 'unknown'))}",
        "---",
        "",
        f"# {title}",
        "",
        "Written by `benchmarks/" + name + ".py`; do not edit (run the script again).",
        "",
        table(
            ["run", "value"],
            [
                ["command", f"`{command}`"],
                ["date", info["date"]],
                ["commit", info.get("commit", "unknown")],
                ["CPU", info["cpu"]],
                ["cores", info["cores"]],
                ["JAX devices", info["device"]],
                ["load average at the end", info["load"] or "–"],
                ["software", info["software"]],
            ],
        ),
        "",
    ]
    if summary:
        lines += [summary, ""]
    for heading, body in sections:
        lines += [f"## {heading}", "", body.rstrip(), ""]
    folder = RESULTS if directory is None else Path(directory)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.md"
    path.write_text("\n".join(lines))
    print(f"wrote {path}")
    return path


def _yaml(text: str) -> str:
    return '"' + str(text).replace("\\", "\\\\").replace('"', '\\"') + '"'


def code(text: str) -> str:
    """A fenced text block (for a benchmark's plain-text report)."""
    return "```text\n" + text.rstrip() + "\n```"
