"""Run every benchmark's `--quick` mode, each in a fresh process (`--jobs N` at a time).

    python benchmarks/run_quick.py [--out DIR] [--cache DIR] [--only A,B] [--timeout S]
                                   [--jobs N] [--optimize quick|default]

What CI runs so that a benchmark that broke is noticed: each script in `benchmarks/`
that is a benchmark (not a `_` helper) runs as `python benchmarks/NAME.py --quick
--out DIR/NAME` with this interpreter (the project's virtual environment), from the
repository root. The environment: `EQX_ON_ERROR=nan` (as the console script sets it,
so that programs can enter JAX's persistent compilation cache), XLA's classic CPU
fusion emitters (`_pushjax_cli.configure_xla`, as the benchmarks set them), and one
compilation cache shared by all of them (`JAX_COMPILATION_CACHE_DIR`, `--cache`,
default a temporary directory removed at the end; `PUSHJAX_CACHE_DIR` the same), so
programs two benchmarks share compile once. A quick run writes its outputs and its
results page under `DIR/NAME` (default: a temporary directory), never to
`docs/results/`.

`--optimize quick` (the default) compiles with most of XLA's optimisations off
(`_pushjax_cli.QUICK_COMPILE_ENV`, JAX's `jax_disable_most_optimizations`): the same
programs, compiled faster, run slower, and the same compiled programs as the test files
that compile that way (`tests/conftest.py`, `QUICK_COMPILE_FILES`), so with the tests'
cache (`--cache`, as CI runs it) a program both use is loaded, not compiled again;
`--optimize default` keeps XLA's own level, as the full runs do.

`--jobs N` runs N of them at once (CI: 2, one per core; nearly all of a quick run is
XLA compiling on one thread). Prints each benchmark's wall time, CPU time (its own
process: on a shared machine the wall time is an upper bound) and exit code, the
total, and exits 1 if any failed (or ran past `--timeout` seconds), 0 otherwise. Each run's output goes to
`DIR/NAME/output.txt` as it runs; a failed run's last lines are printed.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

#: The benchmarks, in the order they start: the longest first (quick-mode CPU seconds,
#: `--jobs 2 --optimize quick` on 2 cores at e0b1996: estimators 89, estimate_mitpush 58,
#: simulate 42, theorem3 39, calibration 41, newton_vs_gho 31, estimate_mismatch 28,
#: table1 28, polygon_search 20, newton_information 19, observability 5), so that with
#: `--jobs 2` no long one is left running alone at the end.
BENCHMARKS = (
    "estimators",
    "estimate_mitpush",
    "simulate",
    "theorem3",
    "calibration",
    "newton_vs_gho",
    "estimate_mismatch",
    "table1",
    "polygon_search",
    "newton_information",
    "observability",
)


#: Quick runs compile with most of XLA's optimisations off
#: (`_pushjax_cli.QUICK_COMPILE_ENV`): a quick run is nearly all compiling, and its
#: numbers mean nothing. The programs (the HLO) are the same, so the code paths are;
#: the machine code is unoptimised: it compiles faster and runs slower, and round-off
#: may differ. Every benchmark passes both ways (`--optimize default`).
sys.path.insert(0, str(ROOT))
import _pushjax_cli  # noqa: E402


def _run_one(name: str, out: Path, env: dict, args) -> tuple:
    """One benchmark's quick mode in its own process: (name, wall s, CPU s of that
    process, exit code or "timeout", its output)."""
    folder = out / name
    folder.mkdir(parents=True, exist_ok=True)
    command = [args.python, str(HERE / f"{name}.py"), "--quick", "--out", str(folder)]
    log = folder / "output.txt"  # written as it runs
    start = time.perf_counter()
    with log.open("w") as stream:
        proc = subprocess.Popen(command, cwd=ROOT, env=env, stdout=stream, stderr=subprocess.STDOUT)
        timer = threading.Timer(args.timeout, proc.kill)
        timer.start()
        try:
            _, status, usage = os.wait4(proc.pid, 0)
        finally:
            timed_out = not timer.is_alive()
            timer.cancel()
        proc.returncode = os.waitstatus_to_exitcode(status)
    wall, cpu = time.perf_counter() - start, usage.ru_utime + usage.ru_stime
    rc = "timeout" if timed_out and proc.returncode != 0 else proc.returncode
    return name, wall, cpu, rc, log.read_text(errors="replace")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", help="outputs under OUT/<benchmark> (default: a temporary directory)")
    p.add_argument("--cache", help="JAX compilation cache directory (default: a temporary one)")
    p.add_argument("--only", default="", help="comma-separated benchmarks to run (default: all)")
    p.add_argument("--timeout", type=float, default=600.0, help="seconds per benchmark")
    p.add_argument("--python", default=sys.executable, help="the interpreter to run them with")
    p.add_argument("--jobs", type=int, default=1, help="benchmarks run at once (default 1)")
    p.add_argument(
        "--optimize",
        choices=("quick", "default"),
        default="quick",
        help="quick (default): compile with most of XLA's optimisations off "
        f"({_pushjax_cli.QUICK_COMPILE_ENV}); default: XLA's own level, as the full runs",
    )
    args = p.parse_args(argv)
    names = [n for n in args.only.split(",") if n] or list(BENCHMARKS)
    unknown = sorted(set(names) - set(BENCHMARKS))
    if unknown:
        p.error(f"unknown benchmark(s): {', '.join(unknown)}")
    missing = sorted(
        {
            path.stem
            for path in HERE.glob("*.py")
            if not path.name.startswith("_") and path.stem != "run_quick"
        }
        - set(BENCHMARKS)
    )
    if missing:  # a new benchmark must get a quick mode and a line here
        print(f"benchmarks not in run_quick.BENCHMARKS: {', '.join(missing)}", flush=True)
        return 1

    temporary = []
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="pushjax-quick-"))
    if not args.out:
        temporary.append(out)
    cache = Path(args.cache) if args.cache else Path(tempfile.mkdtemp(prefix="pushjax-jax-cache-"))
    if not args.cache:
        temporary.append(cache)
    _pushjax_cli.configure_xla()  # sets XLA_FLAGS in this environment, inherited below
    env = {
        **os.environ,
        "EQX_ON_ERROR": "nan",
        "JAX_COMPILATION_CACHE_DIR": str(cache),
        "PUSHJAX_CACHE_DIR": str(cache),
        "MPLBACKEND": "Agg",
        "PYTHONUNBUFFERED": "1",
    }
    env.pop("PUSHJAX_NO_CACHE", None)
    if args.optimize == "quick":
        for name, value in _pushjax_cli.QUICK_COMPILE_ENV.items():
            env.setdefault(name, value)  # unless the environment chose already
    print(
        f"quick benchmarks: {', '.join(names)}; outputs in {out}, compile cache {cache}, "
        f"XLA_FLAGS {env.get('XLA_FLAGS', '')!r}, "
        f"JAX_DISABLE_MOST_OPTIMIZATIONS={env.get('JAX_DISABLE_MOST_OPTIMIZATIONS', '')!r}",
        flush=True,
    )
    results = []
    total_start = time.perf_counter()
    try:
        with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
            runs = [pool.submit(_run_one, name, out, env, args) for name in names]
            for run in runs:  # reported in the order of BENCHMARKS
                name, wall, cpu, rc, text = run.result()
                results.append((name, wall, cpu, rc))
                print(f"{name:20s} {wall:7.1f} s wall {cpu:7.1f} s CPU  exit {rc}", flush=True)
                if rc != 0:
                    tail = "\n".join(text.rstrip().splitlines()[-25:])
                    print(f"--- {name}: last lines of its output ---\n{tail}\n---", flush=True)
    finally:
        for path in temporary:
            shutil.rmtree(path, ignore_errors=True)
    total = time.perf_counter() - total_start
    failed = [name for name, _, _, rc in results if rc != 0]
    print(
        f"{'all':20s} {total:7.1f} s wall {sum(r[2] for r in results):7.1f} s CPU  "
        f"{len(results) - len(failed)} of {len(results)} passed"
        + (f"; failed: {', '.join(failed)}" if failed else ""),
        flush=True,
    )
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
