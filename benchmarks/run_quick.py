"""Run every benchmark's `--quick` mode, each in a fresh process (`--jobs N` at a time).

    python benchmarks/run_quick.py [--out DIR] [--cache DIR] [--only A,B] [--timeout S]
                                   [--jobs N]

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

#: The benchmarks, in the order they start: the longest first (quick-mode CPU seconds in
#: a clean-clone CI run of 8f4323b, 2 cores: estimate_mitpush 210, estimators 150,
#: simulate 80, theorem3 78, calibration 65, table1 56, newton_vs_gho 48,
#: newton_information 41, polygon_search 39, observability 7), so that with `--jobs 2`
#: no long one is left running alone at the end.
BENCHMARKS = (
    "estimate_mitpush",
    "estimate_mismatch",
    "estimators",
    "simulate",
    "theorem3",
    "calibration",
    "table1",
    "newton_vs_gho",
    "newton_information",
    "polygon_search",
    "observability",
)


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
    sys.path.insert(0, str(ROOT))
    import _pushjax_cli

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
    print(
        f"quick benchmarks: {', '.join(names)}; outputs in {out}, compile cache {cache}, "
        f"XLA_FLAGS {env.get('XLA_FLAGS', '')!r}",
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
