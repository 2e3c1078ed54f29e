"""Benchmark: Table 1's GHO trials in pushjax against a NumPy/SciPy implementation.

    python benchmarks/table1.py [--sizes 30,180,1000] [--reference 2] [--out DIR] [--quick]

Measures, in one run:

- compile time of the Table 1 run as `pushjax table1` makes it (`pushjax.table1`,
  both contact types at once): its first call less its second, in one process;
- wall time of the 180 Table 1 trials after compilation (the second call);
- trials per second at each of `--sizes` (the paper's six rows, mixed);
- the same GHO trial in NumPy/SciPy (`benchmarks/_gho_reference.py`: SymPy-derived
  observer map, NumPy friction jets, `solve_ivp` RK45 at the same tolerances) on
  `--reference` trials per contact type, and the agreement of its outcomes;
- the paper's 100 s (rolling) / 600 s (frictionless) of computer time per simulated
  second;
- Table 1's outcome counts at rtol = atol = 1e-8 and 10× tighter, side by side;
- the compile cache: `pushjax table1 --json` twice, each in a fresh process, on an
  empty cache directory of its own (the process wall times, their ratio, and whether
  the rows are the same);
- a profile of what bounds the run: steps per trial, and the cost of one observer
  right-hand side (friction jet, Lie derivatives) against one plant evaluation.

With `--previous REV` (a git revision, e.g. `HEAD~1`), the same 180 trials also run
on pushjax at that revision, in a subprocess (`_previous.py`), and the compile and
after-compile times are printed side by side with their ratios; the outcome counts of
both versions are compared.

Ratios are printed and written to `DIR/bench_table1.json` and `.txt`, and as a page of
the documentation site, `docs/results/table1.md`. The machine's load average is
recorded too: timings on a shared machine are upper bounds. Nothing is asserted (the
timings are the machine's; the SciPy reference's outcomes are reported beside
pushjax's, and its stopping rules are not all pushjax's).

`--quick`: the same steps at 2 trials per row (12 trials): the throughput at that
size only, one SciPy trial per contact type, no tolerance or compile-cache check, the
profile on 16 states and the matmul peak at 256 × 256; outputs and the page to `--out`
(default a temporary directory).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import _pushjax_cli

# The console script's XLA setting, before JAX starts (a --previous run inherits it).
_pushjax_cli.configure_xla()

import jax  # noqa: E402

jax.config.update("jax_num_cpu_devices", os.cpu_count() or 1)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import pushjax  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
import _peak  # noqa: E402
from _quick import add_quick, out_dir, page_dir  # noqa: E402
from _results_page import cpu_model, table, write_page  # noqa: E402

# The SciPy reference (`_gho_reference`) is imported where it is used, so that a
# `--time-only` run of an earlier pushjax (`--previous`) needs none of its internals.

PAPER_SECONDS_PER_SIMULATED_SECOND = {"rolling": 100.0, "frictionless": 600.0}


def _table1_batches(num_per_row, seed, **options):
    """`{contact: (config, trials)}` for the six rows, as `pushjax.table1` builds them."""
    base = jax.random.PRNGKey(seed)
    out = {}
    for contact in ("frictionless", "rolling"):
        config = pushjax.table1_config(contact, **options)
        idx = [i for i, r in enumerate(pushjax.PAPER_TABLE1) if r.contact == contact]
        parts = [
            pushjax.table1_trials(
                config, pushjax.PAPER_TABLE1[i], num_per_row, jax.random.fold_in(base, i)
            )
            for i in idx
        ]
        out[contact] = (config, jax.tree.map(lambda *a: np.concatenate(a), *parts), idx)
    return out


def _timed(fn):
    """`(fn(), wall s, CPU s)`. On a shared machine (steal time) the process's CPU
    seconds move less than the wall time does."""
    start, start_cpu = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - start, time.process_time() - start_cpu


def _run(batches, block=None):
    """Run every batch; `(results, wall s, CPU s)` (`_timed`)."""
    return _timed(
        lambda: {c: pushjax.run_trials(cfg, tr, block=block) for c, (cfg, tr, _) in batches.items()}
    )


def _counts(batches, results, num_per_row):
    rows = []
    for contact, (config, _, idx) in batches.items():
        res = results[contact]
        for k, i in enumerate(idx):
            part = jax.tree.map(lambda a, k=k: a[k * num_per_row : (k + 1) * num_per_row], res)
            row = pushjax.PAPER_TABLE1[i]
            rows.append(
                {
                    "contact": contact,
                    "a_F": row.a_F,
                    "lambda": row.lam,
                    **pushjax.row_summary(part, config.estimator.flag_names()),
                }
            )
    return rows


def _outcome_counts(rows):
    """The integer fields of `_counts`'s rows (outcomes and flags counted): the floats
    beside them (mean times, steps, errors) differ at round-off between versions."""
    return [{k: v for k, v in row.items() if isinstance(v, int | str)} for row in rows]


def _simulated_seconds(results):
    return {c: float(np.sum(np.asarray(r.end_time))) for c, r in results.items()}


def _single_state_fields(contact):
    """Table 1's one-state functions of `contact` at a typical state: `(x, parts)`,
    `parts` the plant's field, the friction jet and the GHO observer's RHS by name."""
    config = pushjax.table1_config(contact)
    push = pushjax.Push([0.0, 5.0], [[0.5, 0.0, 10.0]])
    obs = pushjax.GHOObserver(config.system, push, 10.0)
    x = jnp.asarray([math.pi / 2, 0.3, 0.5, -0.2][: config.order])
    v_F, a_F = jnp.array([0.0, 6.0]), jnp.array([0.0, 10.0])
    field = (
        pushjax.frictionless_vector_field
        if contact == "frictionless"
        else pushjax.rolling_vector_field
    )
    parts = {
        "plant_field": lambda y: field(config.system, y, v_F, a_F),
        "friction_jet": lambda y: pushjax.friction_jet(
            config.system, y[-1], 5.0 - y[1] * y[2], y[2]
        ),
        "observer_rhs": lambda y: pushjax.gho_vector_field(obs, 0.1, y, y[0] + 0.01),
    }
    return x, parts


def _rhs_profile(n=512):
    """Seconds per evaluation (vmapped over n states) of the parts of one RHS."""
    out = {}
    for contact in ("frictionless", "rolling"):
        x1, parts = _single_state_fields(contact)
        rng = np.random.default_rng(0)
        x = np.tile(np.asarray(x1), (n, 1))
        x = jnp.asarray(x + rng.normal(scale=0.1, size=x.shape))
        timing = {}
        for name, fn in parts.items():
            f = jax.jit(jax.vmap(fn))
            jax.block_until_ready(f(x))
            best = math.inf
            for _ in range(5):
                t0 = time.perf_counter()
                jax.block_until_ready(f(x))
                best = min(best, time.perf_counter() - t0)
            timing[name] = best / n
        out[contact] = timing
    return out


def _flop_fraction(results, wall_s, peak_n=2048):
    """The run's useful arithmetic against the float64 matmul peak (`_peak`).

    Useful: per Tsit5 step of a trial's joint solve, 6 evaluations (FSAL) of the
    plant's field and the observer's, at the FLOP XLA counts for one state.
    """
    useful, per_eval = 0.0, {}
    for contact, result in results.items():
        x, parts = _single_state_fields(contact)
        flop = _peak.flops(lambda y: parts["plant_field"](y)[0], x) + _peak.flops(
            parts["observer_rhs"], x
        )
        per_eval[contact] = flop
        useful += flop * 6 * float(np.sum(np.asarray(result.num_steps)))
    peak = _peak.matmul_peak(peak_n)
    return {
        "flop_per_joint_evaluation": per_eval,
        "matmul_peak_gflop_s": peak / 1e9,
        "useful_gflop_s": useful / wall_s / 1e9,
        "fraction_of_peak": useful / wall_s / peak,
    }


def _reference(batches, results, count):
    """Run `count` trials per contact type in NumPy/SciPy; compare with pushjax."""
    from _gho_reference import ReferenceModel, reference_trial

    out = {}
    for contact, (config, trials, idx) in batches.items():
        t0 = time.perf_counter()
        model = ReferenceModel(pushjax.PAPER_HEPTAGON, contact=contact)
        setup = time.perf_counter() - t0
        runs = []
        step = max(1, trials.lam.shape[0] // count)
        for k in range(0, step * count, step):
            u0 = float(trials.state0[k, 1])
            u_hat0 = float(trials.estimate0[k, 1])
            lam = float(trials.lam[k])
            a_F = float(trials.push.accelerations[k, 0, 1])
            t1 = time.perf_counter()
            ref = reference_trial(model, u0, u_hat0, lam, a_F, rtol=config.rtol, atol=config.atol)
            wall = time.perf_counter() - t1
            mine = jax.tree.map(lambda a, k=k: np.asarray(a)[k], results[contact])
            label = pushjax.TrialOutcome(int(mine.outcome)).label
            runs.append(
                {
                    "trial": k,
                    "wall_s": wall,
                    "simulated_s": float(ref["t"][-1]),
                    "outcome_scipy": ref["outcome"],
                    "outcome_pushjax": label,
                    "convergence_time_scipy": ref["convergence_time"],
                    "convergence_time_pushjax": float(mine.convergence_time),
                    "rhs_evaluations": ref["evaluations"],
                }
            )
            print(
                f"  scipy {contact} trial {k}: {wall:.1f} s, {ref['outcome']} vs {label}",
                flush=True,
            )
        out[contact] = {"setup_s": setup, "runs": runs}
    return out


def _cache_check() -> dict:
    """`pushjax table1 --json` twice, each in a new process, sharing an empty compile
    cache: the first compiles and stores, the second loads. Wall times of the whole
    processes (start-up and import included), as a user waits for them."""
    import subprocess
    import tempfile

    times, rows = [], []
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "PUSHJAX_CACHE_DIR": str(Path(tmp) / "cache")}
        env.pop("PUSHJAX_NO_CACHE", None)
        # The console script's entry point (`_pushjax_cli.main`), on this checkout.
        root = str(Path(pushjax.__file__).resolve().parents[1])
        env["PYTHONPATH"] = os.pathsep.join([root, env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
        command = [sys.executable, "-c", "import sys, _pushjax_cli; sys.exit(_pushjax_cli.main())"]
        for run in range(2):
            start = time.perf_counter()
            done = subprocess.run(
                [*command, "table1", "--json", "--out", str(Path(tmp) / f"run{run}")],
                env=env,
                capture_output=True,
                text=True,
                check=True,
            )
            wall = time.perf_counter() - start
            doc = json.loads(done.stdout)
            times.append(
                {"process_wall_s": wall, **{k: doc[k] for k in ("wall_s", "compile_s", "run_s")}}
            )
            rows.append(doc["rows"])
    first, second = times
    return {
        "first": first,
        "second": second,
        "ratio": first["process_wall_s"] / second["process_wall_s"],
        "same_rows": rows[0] == rows[1],
    }


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", help="trial counts for throughput (default 30,180,1000)")
    p.add_argument("--reference", type=int, help="SciPy trials per contact type (default 2)")
    p.add_argument("--tighter", type=float, default=1e-9, help="rtol = atol of the check")
    p.add_argument("--skip-tolerance-check", action="store_true")
    p.add_argument("--skip-cache-check", action="store_true")
    p.add_argument("--out", help="output directory (default results/bench_table1)")
    p.add_argument(
        "--previous", metavar="REV", help="also run the 180 trials on pushjax at this revision"
    )
    p.add_argument("--time-only", action="store_true", help=argparse.SUPPRESS)  # for --previous
    add_quick(p, "2 trials per row, one SciPy trial per contact, no cache check")
    args = p.parse_args(argv)
    from _previous import check_revision

    check_revision(p, args.previous)
    per_row = 2 if args.quick else 30
    if args.sizes is None:
        args.sizes = str(6 * per_row) if args.quick else "30,180,1000"
    if args.reference is None:
        args.reference = 1 if args.quick else 2
    if args.quick:
        args.skip_tolerance_check = args.skip_cache_check = True
    out = out_dir(args, "results/bench_table1", "table1")
    report = {
        "devices": [str(d) for d in jax.devices()],
        "cpu_model": cpu_model(),
        "cpu_count": os.cpu_count(),
        "load_average_start": os.getloadavg(),
        "pushjax_file": pushjax.__file__,
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
    }
    print(
        f"{report['cpu_model']}, {os.cpu_count()} cores; "
        f"devices: {len(jax.devices())} x {jax.devices()[0].device_kind} {report['devices']}, "
        f"load average {report['load_average_start']}, XLA_FLAGS {report['xla_flags']!r}"
    )

    # 1. Table 1 as `pushjax table1` runs it (`pushjax.table1`: both contact types at
    # once, from two threads): the first call builds the trials, traces and compiles;
    # the second runs the compiled programs. Then the same batches through
    # `run_trials` (compiled by then) for the counts and steps.
    _, first, _ = _timed(lambda: pushjax.table1(per_row))
    _, second, second_cpu = _timed(lambda: pushjax.table1(per_row))
    batches = _table1_batches(per_row, 0)
    results, _, _ = _run(batches)
    report["table1"] = {
        "trials": 6 * per_row,
        "first_call_s": first,
        "wall_after_compile_s": second,
        "compile_s": first - second,
        "cpu_after_compile_s": second_cpu,
        "simulated_s": _simulated_seconds(results),
        "counts": _counts(batches, results, per_row),
        "mean_steps": {c: float(np.mean(np.asarray(r.num_steps))) for c, r in results.items()},
        "max_steps": {c: int(np.max(np.asarray(r.num_steps))) for c, r in results.items()},
    }
    t = report["table1"]
    print(
        f"Table 1 ({t['trials']} trials): compile {t['compile_s']:.1f} s, after compile "
        f"{t['wall_after_compile_s']:.2f} s ({t['cpu_after_compile_s']:.2f} CPU-s on "
        f"{os.cpu_count()} cores); mean steps {t['mean_steps']}",
        flush=True,
    )
    if args.time_only:
        (out / "bench_table1.json").write_text(json.dumps(report, indent=2, default=float))
        return
    if args.previous:
        from _previous import run_previous

        run = run_previous(args.previous, __file__, ["--time-only"], "bench_table1.json")
        p_t = run.pop("report")["table1"]
        run.update(
            compile_s=p_t["compile_s"],
            wall_after_compile_s=p_t["wall_after_compile_s"],
            compile_ratio=p_t["compile_s"] / t["compile_s"],
            run_ratio=p_t["wall_after_compile_s"] / t["wall_after_compile_s"],
            cpu_ratio=p_t["cpu_after_compile_s"] / t["cpu_after_compile_s"],
            same_counts=_outcome_counts(p_t["counts"]) == _outcome_counts(t["counts"]),
        )
        report["previous"] = run
        print(
            f"previous version {args.previous} ({run['commit'][:10]}): compile "
            f"{run['compile_s']:.1f} s, after compile {run['wall_after_compile_s']:.2f} s; "
            f"now {run['compile_ratio']:.2f}x faster to compile, {run['run_ratio']:.2f}x "
            f"faster to run ({run['cpu_ratio']:.2f}x in CPU-s); same outcome counts: "
            f"{run['same_counts']}",
            flush=True,
        )

    # 2. Throughput at several sizes (mixed rows, N/6 per row).
    throughput = []
    for size in [int(s) for s in args.sizes.split(",") if s]:
        per_row = max(1, -(-size // 6))
        b = _table1_batches(per_row, 1)
        _, warm, _ = _run(b)
        res, wall, _ = _run(b)
        total = 6 * per_row
        sim = sum(_simulated_seconds(res).values())
        throughput.append(
            {
                "trials": total,
                "first_call_s": warm,
                "wall_s": wall,
                "trials_per_s": total / wall,
                "simulated_s_per_wall_s": sim / wall,
            }
        )
        print(f"  {total} trials: {wall:.1f} s, {total / wall:.1f} trials/s", flush=True)
    report["throughput"] = throughput

    # 3. SciPy reference on the same trials.
    ref = _reference(batches, results, args.reference) if args.reference > 0 else {}
    report["scipy"] = ref
    ratios = {}
    for contact, info in ref.items():
        wall = sum(r["wall_s"] for r in info["runs"])
        sim = sum(r["simulated_s"] for r in info["runs"])
        scipy_per_sim = wall / sim
        mine_per_sim = t["wall_after_compile_s"] / sum(t["simulated_s"].values())
        scipy_trials_per_s = len(info["runs"]) / wall
        ratios[contact] = {
            "scipy_s_per_simulated_s": scipy_per_sim,
            "scipy_trials_per_s": scipy_trials_per_s,
            "pushjax_s_per_simulated_s": mine_per_sim,
            "speedup_vs_scipy_trials_per_s": (t["trials"] / t["wall_after_compile_s"])
            / scipy_trials_per_s,
            "paper_s_per_simulated_s": PAPER_SECONDS_PER_SIMULATED_SECOND[contact],
            "speedup_vs_paper": PAPER_SECONDS_PER_SIMULATED_SECOND[contact] / mine_per_sim,
        }
    report["ratios"] = ratios

    # 4. Solver convergence of the counts: the same trials 10× tighter.
    if not args.skip_tolerance_check:
        tight = _table1_batches(30, 0, rtol=args.tighter, atol=args.tighter)
        res_tight, wall_tight, _ = _run(tight)
        report["tolerance_check"] = {
            "rtol_atol": [1e-8, args.tighter],
            "counts_default": t["counts"],
            "counts_tighter": _counts(tight, res_tight, 30),
            "first_call_s_tighter": wall_tight,
        }

    # 5. The persistent compile cache, through the command line.
    if not args.skip_cache_check:
        report["cache_check"] = c = _cache_check()
        print(
            f"pushjax table1, fresh processes on an empty cache: first "
            f"{c['first']['process_wall_s']:.1f} s (compile_s {c['first']['compile_s']:.1f}), "
            f"second {c['second']['process_wall_s']:.1f} s (compile_s "
            f"{c['second']['compile_s']:.1f}): {c['ratio']:.2f}x; same rows: {c['same_rows']}",
            flush=True,
        )

    # 6. What bounds it.
    report["rhs_profile_s_per_state"] = _rhs_profile(16 if args.quick else 512)
    report["peak"] = _flop_fraction(results, second, 256 if args.quick else 2048)
    report["load_average_end"] = os.getloadavg()
    runs = [r for info in ref.values() for r in info["runs"]]
    same = sum(r["outcome_scipy"] == r["outcome_pushjax"] for r in runs)
    report["scipy_outcomes_agree"] = [same, len(runs)]

    lines = [
        f"{report['cpu_model']}: devices {report['devices']} (cpu_count {report['cpu_count']}), "
        "load average "
        f"{report['load_average_start']} -> {report['load_average_end']}",
        f"Table 1, {t['trials']} trials: compile {t['compile_s']:.1f} s, wall after compile "
        f"{t['wall_after_compile_s']:.2f} s (targets 10 s, 1 s), "
        f"{t['cpu_after_compile_s']:.2f} CPU-s",
        "throughput: "
        + ", ".join(f"{r['trials']} trials {r['trials_per_s']:.1f}/s" for r in throughput),
    ]
    if "previous" in report:
        r = report["previous"]
        lines.append(
            f"previous version {r['revision']} ({r['commit'][:10]}): "
            f"compile {r['compile_s']:.1f} s, after compile {r['wall_after_compile_s']:.2f} s "
            f"-> now {r['compile_ratio']:.2f}x "
            f"(compile), {r['run_ratio']:.2f}x (run), {r['cpu_ratio']:.2f}x (CPU-s); "
            f"same counts: {r['same_counts']}"
        )
    for contact, r in ratios.items():
        lines.append(
            f"{contact}: pushjax {r['pushjax_s_per_simulated_s']:.3g} s per simulated s; "
            f"SciPy {r['scipy_s_per_simulated_s']:.3g}; paper {r['paper_s_per_simulated_s']:g}; "
            f"speedup vs SciPy (trials/s) {r['speedup_vs_scipy_trials_per_s']:.1f}x (target 30x), "
            f"vs paper {r['speedup_vs_paper']:.0f}x"
        )
    if "tolerance_check" in report:
        lines.append("outcome counts at rtol=atol=1e-8 | 10x tighter:")
        for a, b in zip(
            report["tolerance_check"]["counts_default"],
            report["tolerance_check"]["counts_tighter"],
            strict=True,
        ):
            keys = (
                "successes",
                "diverged",
                "left_edge",
                "separated",
                "singular",
                "failed",
                "near_singular",
            )
            lines.append(
                f"  {a['contact']:12s} a_F={a['a_F']:<4g} lam={a['lambda']:<4g} "
                + " ".join(f"{k}={a[k]}|{b[k]}" for k in keys)
            )
    if "cache_check" in report:
        c = report["cache_check"]
        lines.append(
            f"compile cache: pushjax table1 in a fresh process, empty cache "
            f"{c['first']['process_wall_s']:.1f} s, then again {c['second']['process_wall_s']:.1f}"
            f" s ({c['ratio']:.2f}x); same rows: {c['same_rows']}"
        )
    lines.append(f"RHS profile (s per state): {report['rhs_profile_s_per_state']}")
    peak = report["peak"]
    lines.append(
        f"arithmetic: {peak['useful_gflop_s']:.3f} GFLOP/s of plant and observer fields "
        f"({peak['flop_per_joint_evaluation']} FLOP per joint evaluation), "
        f"{100 * peak['fraction_of_peak']:.2f}% of the float64 matmul peak "
        f"{peak['matmul_peak_gflop_s']:.1f} GFLOP/s measured in this run"
    )
    lines.append(f"SciPy reference: same outcome as pushjax in {same} of {len(runs)} trials")
    text = "\n".join(lines)
    print(text)
    (out / "bench_table1.txt").write_text(text + "\n")
    (out / "bench_table1.json").write_text(json.dumps(report, indent=2, default=float))
    print(f"wrote {out}/bench_table1.json, bench_table1.txt")
    _write_results_page(report, page_dir(args, out))
    return 0


_COUNT_KEYS = (
    "diverged",
    "left_edge",
    "separated",
    "singular",
    "failed",
    "near_singular",
    "cone_broken",
)


def _count_rows(counts):
    rows = []
    for c in counts:
        paper = next(
            r
            for r in pushjax.PAPER_TABLE1
            if r.contact == c["contact"] and r.a_F == c["a_F"] and r.lam == c["lambda"]
        )
        rows.append(
            [
                c["contact"],
                c["a_F"],
                c["lambda"],
                f"{paper.paper_successes} ({paper.paper_mean_time:.2f})",
                f"{c['successes']}/{c['tests']}"
                + ("" if c.get("mean_time") is None else f" ({c['mean_time']:.2f})"),
                *(c.get(k) for k in _COUNT_KEYS),
            ]
        )
    return rows


def _write_results_page(report, directory=None):
    t = report["table1"]
    header = ["contact", "a_F (cm/s²)", "λ", "paper ok (t s)", "pushjax ok (t s)", *_COUNT_KEYS]
    sections = [
        (
            f"Table 1 (plain GHO inverse, exact measurements, seed 0, {t['trials']} trials)",
            table(header, _count_rows(t["counts"])),
        ),
        (
            "Speed",
            table(
                ["measure", "value"],
                [
                    [f"Table 1, {t['trials']} trials: compile (s)", t["compile_s"]],
                    [
                        f"Table 1, {t['trials']} trials: wall after compile (s)",
                        t["wall_after_compile_s"],
                    ],
                    *([f"mean solver steps per trial, {c}", v] for c, v in t["mean_steps"].items()),
                    *(
                        [f"throughput at {r['trials']} trials (trials/s)", r["trials_per_s"]]
                        for r in report["throughput"]
                    ),
                    ["useful arithmetic (GFLOP/s)", report["peak"]["useful_gflop_s"]],
                    [
                        "float64 matmul peak, this run (GFLOP/s)",
                        report["peak"]["matmul_peak_gflop_s"],
                    ],
                    ["fraction of the peak", report["peak"]["fraction_of_peak"]],
                    *(
                        [
                            [
                                f"`pushjax table1` in a fresh process, {which} (s)",
                                report["cache_check"][key]["process_wall_s"],
                            ]
                            for which, key in (
                                ("empty compile cache", "first"),
                                ("cache filled by the first", "second"),
                            )
                        ]
                        if "cache_check" in report
                        else []
                    ),
                ],
            ),
        ),
        (
            "Against the SciPy reference and the paper",
            "The SciPy reference is `benchmarks/_gho_reference.py` (SymPy-derived observer "
            "map, NumPy friction jets, `solve_ivp` RK45 at the same tolerances), on a few "
            "of the same trials. The paper reports 100 s (rolling) and 600 s "
            "(frictionless) of computer time per simulated second.\n\n"
            + table(
                [
                    "contact",
                    "pushjax s per simulated s",
                    "SciPy s per simulated s",
                    "speed-up vs SciPy (trials/s)",
                    "speed-up vs the paper",
                ],
                [
                    [
                        c,
                        r["pushjax_s_per_simulated_s"],
                        r["scipy_s_per_simulated_s"],
                        r["speedup_vs_scipy_trials_per_s"],
                        r["speedup_vs_paper"],
                    ]
                    for c, r in report["ratios"].items()
                ],
            )
            + "\n\n"
            + table(
                ["contact", "trial", "SciPy outcome", "pushjax outcome", "SciPy wall (s)"],
                [
                    [c, r["trial"], r["outcome_scipy"], r["outcome_pushjax"], r["wall_s"]]
                    for c, info in report["scipy"].items()
                    for r in info["runs"]
                ],
            ),
        ),
    ]
    check = report.get("tolerance_check")
    if check:
        tighter = check["rtol_atol"][1]
        sections.append(
            (
                f"Solver convergence: rtol = atol = 1e-8 against {tighter:g}",
                "Each cell is the count at the default tolerance | at the tighter one.\n\n"
                + table(
                    ["contact", "a_F", "λ", "successes", *_COUNT_KEYS],
                    [
                        [
                            a["contact"],
                            a["a_F"],
                            a["lambda"],
                            *(f"{a.get(k)} | {b.get(k)}" for k in ("successes", *_COUNT_KEYS)),
                        ]
                        for a, b in zip(
                            check["counts_default"], check["counts_tighter"], strict=True
                        )
                    ],
                ),
            )
        )
    profile = report["rhs_profile_s_per_state"]
    parts = sorted({k for v in profile.values() for k in v})
    sections.append(
        (
            "What bounds it: µs per state of one evaluation, vmapped",
            table(
                ["contact", *parts],
                [[c, *(1e6 * v[k] for k in parts)] for c, v in profile.items()],
            ),
        )
    )
    write_page(
        "table1",
        "Table 1: counts and speed",
        sections,
        summary=f"The paper's six Table 1 rows, {t['trials'] // 6} trials each, as `pushjax "
        "table1` runs them; then the same trials' speed against a SciPy port and the paper.",
        directory=directory,
    )


if __name__ == "__main__":
    raise SystemExit(main())
