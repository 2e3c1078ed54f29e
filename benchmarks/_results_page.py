"""Write a benchmark's results as a Markdown page of the documentation site.

Each benchmark script calls `write_page` at its end. The page goes to
`docs/results/<name>.md` (not committed; `mkdocs build` lists the pages present), with
the machine that produced it named: CPU model, core count, JAX device kind, date.
"""

from __future__ import annotations

import datetime
import os
import platform
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path

RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results"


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
