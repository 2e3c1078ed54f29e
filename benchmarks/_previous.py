"""Time an earlier version of pushjax in the same benchmark run (`--previous REV`).

`run_previous(rev, script, args)` exports `pushjax/` at git revision `rev` of this
repository (`git archive`) to a temporary directory, puts that directory first on
`PYTHONPATH`, and runs `script` (the calling benchmark, with its internal
`--time-only` flag among `args`) in a subprocess, so that `import pushjax` there loads
the earlier version while the benchmark code, the trials and the tolerance stay the
same. The subprocess writes a JSON report into `--out`; `run_previous` returns it with
the revision and its commit, after checking that the subprocess really imported the
exported package (the report's `pushjax_file`).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

__all__ = ["check_revision", "run_previous"]

_REPO = Path(__file__).resolve().parent.parent


def check_revision(parser, rev: str | None) -> None:
    """Fail at once, through `parser.error` (exit 2, one line), if `rev` is not a commit
    of this repository: before the benchmark spends minutes on the current version."""
    if rev is None:
        return
    try:
        found = subprocess.run(
            ["git", "rev-parse", "--verify", "--quiet", f"{rev}^{{commit}}"],
            cwd=_REPO,
            capture_output=True,
            text=True,
        )
    except OSError as exc:
        parser.error(f"--previous: cannot run git ({exc})")
    if found.returncode != 0:
        parser.error(f"--previous: {rev!r} is not a revision of {_REPO}")


def run_previous(rev: str, script: str, args: list[str], report_name: str) -> dict:
    """`{"revision", "commit", "report"}` of `script --out TMP args` at revision `rev`."""
    git = dict(cwd=_REPO, capture_output=True, check=True)
    commit = subprocess.run(["git", "rev-parse", "--verify", rev], text=True, **git).stdout.strip()
    with tempfile.TemporaryDirectory() as tmp:
        archive = subprocess.run(["git", "archive", commit, "pushjax"], **git).stdout
        subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
        out = Path(tmp) / "out"
        path = os.environ.get("PYTHONPATH", "")
        env = {**os.environ, "PYTHONPATH": tmp + (os.pathsep + path if path else "")}
        print(f"pushjax at {rev} ({commit[:10]}): timing in a subprocess", flush=True)
        subprocess.run([sys.executable, script, f"--out={out}", *args], env=env, check=True)
        report = json.loads((out / report_name).read_text())
        imported = report.get("pushjax_file", "")
        if not imported.startswith(tmp):
            raise RuntimeError(f"the run of {rev} imported pushjax from {imported!r}")
    return {"revision": rev, "commit": commit, "report": report}
