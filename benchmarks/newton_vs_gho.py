"""Benchmark: Zimmer's Newton estimator against the GHO observer on Table 1's trials.

    python benchmarks/newton_vs_gho.py [--trials 30] [--rows 0,1,2,3,4,5] [--noise 0.5]
        [--offset 0] [--window 0.1] [--stride 0.02] [--sensors exact,noisy]
        [--inverse plain] [--skip-gho] [--out results/bench_newton] [--quick]

For every selected row of the paper's Table 1, the same random trials as
`pushjax.table1` builds them (u₀ and û₀ on the edge, ω̂₀ = 0, the same PRNG keys), run
side by side, noise-free and with the contact-angle sensor (`--noise` degrees per
sample at 2000 Hz, `--offset` degrees of bias):

- `gho`: the GHO observer (`pushjax.run_trials`, the row's λ, `--inverse`);
- `newton`: the Newton estimator with the initial-pose solve on its first window
  (`newton_trial`'s default, `initial="pose"`);
- `zimmer`: the moving-window Newton estimator alone, started from the same û₀ as
  the GHO (`initial="estimate"`).

Reports, per row and estimator: convergence rate (the TrialOutcome counts, with the
same tolerance for all), mean and median convergence time, the RMS error |û - u| over
the last third of the trials that converged and (`rms_all`) over every trial whose
plant stayed valid, and, for the Newton estimator, the initial-pose error. Wall
times per trial, compile included, are printed as the ratio Newton / GHO. The table is
written to `DIR/bench_newton.json` and `.txt`, and as a page of the documentation site,
`docs/results/newton_vs_gho.md`. The load average is recorded: timings on a shared
machine are upper bounds.

Target (a full run exits 1 when it misses it): with the exact sensor, the Newton
estimator (`newton`) converges in every trial whose plant stays valid, in every row
(docs: Observers and estimators, "On exact data the Newton estimator converges
wherever the plant stays valid"). Nothing is asserted of the noisy runs or of the GHO
(Table 1's counts are `benchmarks/table1.py`'s).

`--quick`: 2 trials of row 0 (frictionless), the exact sensor only; outputs and the
page to `--out` (default a temporary directory); the target is computed, not asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import _pushjax_cli

# The console script's XLA setting, before JAX starts (docs: "Compiling faster on CPU").
_pushjax_cli.configure_xla()

import jax  # noqa: E402

jax.config.update("jax_num_cpu_devices", os.cpu_count() or 1)

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from jax.sharding import Mesh, PartitionSpec  # noqa: E402

import pushjax  # noqa: E402
from pushjax._experiments._newton_trial import _trial  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _quick import Targets, add_quick, out_dir, page_dir  # noqa: E402
from _results_page import table, write_page  # noqa: E402


@eqx.filter_jit
def _newton_batch(config, trials, use_pose, settings):
    """Trials sharded over the devices, one after the other on each (`lax.map`).

    On CPU a `vmap` of the Newton trial runs several times slower than a loop over it.
    `use_pose` `(B,)` picks `initial="pose"` or `"estimate"` per trial; it is traced, so
    both variants share one compilation.
    """
    mesh = Mesh(np.array(jax.devices()), ("trials",))
    kwargs = dict(settings)

    def local(part):
        return jax.lax.map(lambda a: _trial(config, *a, **kwargs), part)

    spec = PartitionSpec("trials")
    run = jax.shard_map(local, mesh=mesh, in_specs=spec, out_specs=spec, check_vma=False)
    return run((trials, use_pose))


def _pad(tree, multiple):
    total = int(jax.tree.leaves(tree)[0].shape[0])
    padded = -(-total // multiple) * multiple
    if padded == total:
        return tree
    return jax.tree.map(
        lambda a: jnp.concatenate([a, jnp.broadcast_to(a[:1], (padded - total, *a.shape[1:]))]),
        tree,
    )


def _run_newton(config, trials, settings):
    """Both Newton variants on `trials`: `{"newton": (result, details), "zimmer": ...}`."""
    total = int(trials.lam.shape[0])
    both = jax.tree.map(lambda a: jnp.concatenate([a, a]), trials)
    use_pose = jnp.arange(2 * total) < total
    both, use_pose = _pad((both, use_pose), len(jax.devices()))
    start = time.perf_counter()
    out = _newton_batch(config, both, use_pose, tuple(sorted(settings.items())))
    out = jax.tree.map(np.asarray, out)
    wall = time.perf_counter() - start
    pick = {"newton": slice(0, total), "zimmer": slice(total, 2 * total)}
    return {k: jax.tree.map(lambda a, sl=sl: a[sl], out) for k, sl in pick.items()}, wall


def _run_gho(config, trials):
    start = time.perf_counter()
    result = pushjax.run_trials(config, trials)
    return {"gho": (result, None)}, time.perf_counter() - start


def _summary(result, details, trials):
    summary = pushjax.row_summary(result)
    outcome = np.asarray(result.outcome)
    completed = outcome <= pushjax.TrialOutcome.DIVERGED
    rms = np.asarray(result.rms_error)[completed]
    summary["rms_all"] = float(np.sqrt(np.mean(rms**2))) if rms.size else None
    plant = np.asarray(result.plant_valid, bool)
    summary["converged_valid"] = int(np.sum(np.asarray(result.converged, bool) & plant))
    if details is not None:
        err = np.abs(np.asarray(details.pose.u) - np.asarray(trials.state0[:, 1]))
        summary["pose_error_median"] = float(np.median(err))
        summary["pose_error_max"] = float(np.max(err))
        summary["pose_u_std_median"] = float(np.median(np.asarray(details.pose.u_std)))
        status = np.asarray(details.status)
        for flag in pushjax.NewtonStatus:
            if flag:
                summary[f"newton_{flag.label}"] = int(np.sum((status & flag) != 0))
    return summary


def _record(report, trials_per_row, idx, labels, trials, result, details):
    """Append one record per Table 1 row of a batch (rows `idx`, in order)."""
    for k, i in enumerate(idx):
        sl = slice(k * trials_per_row, (k + 1) * trials_per_row)
        part, det, tr = jax.tree.map(lambda a, sl=sl: np.asarray(a)[sl], (result, details, trials))
        row = pushjax.PAPER_TABLE1[i]
        report["rows"].append(
            {"row": i, "a_F": row.a_F, "lambda": row.lam, **labels, **_summary(part, det, tr)}
        )


def _fmt(x, spec=".3f"):
    return "-" if x is None else format(x, spec)


def _table(report):
    header = (
        f"{'row':>3} {'contact':12} {'a_F':>4} {'λ':>4} {'sensor':6} {'estimator':9} "
        f"{'ok':>5} {'mean t':>7} {'med t':>7} {'rms ok':>8} {'rms all':>8} {'pose err':>8} "
        f"{'diverged':>8} {'left':>4} {'sing':>4} {'fail':>4}"
    )
    lines = [header]
    for r in sorted(report["rows"], key=lambda r: (r["row"], r["sensor"], r["estimator"])):
        lines.append(
            f"{r['row']:>3} {r['contact']:12} {r['a_F']:>4g} {r['lambda']:>4g} {r['sensor']:6} "
            f"{r['estimator']:9} {r['successes']:>2}/{r['tests']:<2} "
            f"{_fmt(r['mean_time']):>7} {_fmt(r['median_time']):>7} "
            f"{_fmt(r['rms_error_converged'], '.1e'):>8} {_fmt(r['rms_all'], '.1e'):>8} "
            f"{_fmt(r.get('pose_error_median'), '.1e'):>8} {r['diverged']:>8} "
            f"{r['left_edge']:>4} {r['singular']:>4} {r['failed']:>4}"
        )
    lines.append("")
    lines += [f"{k}: {v:.3f}" for k, v in report["wall_s"].items()]
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, help="trials per row (default 30; quick 2)")
    p.add_argument("--rows", help="Table 1 rows (indices; default 0,1,2,3,4,5; quick 0)")
    p.add_argument("--noise", type=float, default=0.5, help="sensor noise, degrees")
    p.add_argument("--offset", type=float, default=0.0, help="sensor offset, degrees")
    p.add_argument("--stride", type=float, default=0.02, help="Newton stride, s")
    p.add_argument("--window", type=float, default=0.1, help="Newton window, s")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--skip-gho", action="store_true", help="run the Newton side only")
    p.add_argument("--sensors", help="exact and/or noisy (default exact,noisy; quick exact)")
    p.add_argument("--inverse", default="plain", help="the GHO inverse: plain or damped")
    p.add_argument("--out", help="output directory (default results/bench_newton)")
    add_quick(p, "2 trials of row 0, exact sensor")
    args = p.parse_args(argv)
    full = {"trials": 30, "rows": "0,1,2,3,4,5", "sensors": "exact,noisy"}
    quick = {"trials": 2, "rows": "0", "sensors": "exact"}
    for key, value in (quick if args.quick else full).items():
        if getattr(args, key) is None:
            setattr(args, key, value)
    out = out_dir(args, "results/bench_newton", "newton_vs_gho")
    rows = [int(i) for i in args.rows.split(",")]
    report = {
        "devices": [str(d) for d in jax.devices()],
        "cpu_count": os.cpu_count(),
        "load_average_start": os.getloadavg(),
        "settings": vars(args),
        "rows": [],
        "wall_s": {},
    }
    print(f"devices: {report['devices']}, load average {report['load_average_start']}")
    base = jax.random.PRNGKey(args.seed)
    noisy = pushjax.AngleSensor(noise=args.noise, offset=args.offset)
    sensors = {k: {"exact": None, "noisy": noisy}[k] for k in args.sensors.split(",")}
    newton = {"window": args.window, "stride": args.stride}
    runs = {"newton": lambda c, t: _run_newton(c, t, newton)}
    if not args.skip_gho:
        runs = {"gho": _run_gho, **runs}
    for contact in ("frictionless", "rolling"):
        idx = [i for i in rows if pushjax.PAPER_TABLE1[i].contact == contact]
        if not idx:
            continue
        for sensor_name, sensor in sensors.items():
            config = pushjax.table1_config(contact, sensor=sensor, inverse=args.inverse)
            parts = [
                pushjax.table1_trials(
                    config, pushjax.PAPER_TABLE1[i], args.trials, jax.random.fold_in(base, i)
                )
                for i in idx
            ]
            trials = jax.tree.map(lambda *a: jnp.concatenate(a), *parts)
            for run_name, run in runs.items():
                outputs, wall = run(config, trials)
                key = f"{contact} {sensor_name} {run_name}"
                report["wall_s"][key] = wall
                count = trials.lam.shape[0] * len(outputs)
                print(f"[{key}] {count} trials, {wall:.1f} s ({wall / count:.2f} s/trial)")
                for name, (result, details) in outputs.items():
                    labels = {"contact": contact, "sensor": sensor_name, "estimator": name}
                    _record(report, args.trials, idx, labels, trials, result, details)
            if not args.skip_gho:
                # The Newton run holds both variants: per trial, half its wall time.
                walls = report["wall_s"]
                prefix = f"{contact} {sensor_name}"
                ratio = 0.5 * walls[f"{prefix} newton"] / walls[f"{prefix} gho"]
                walls[f"ratio {contact} {sensor_name} newton/gho per trial"] = ratio
    report["load_average_end"] = os.getloadavg()
    goals = Targets(args.quick)
    for r in report["rows"]:
        if r["sensor"] == "exact" and r["estimator"] == "newton":
            goals.check(
                f"newton on exact data, row {r['row']}",
                r["converged_valid"] >= r["plant_valid"],
                f"converged in {r['converged_valid']} of {r['plant_valid']} valid plants",
                "docs: on exact data it converges wherever the plant stays valid",
            )
    report["targets"] = goals.rows()
    text = _table(report) + "\n\n" + goals.report()
    print(text)
    (out / "bench_newton.json").write_text(json.dumps(report, indent=2, default=str))
    (out / "bench_newton.txt").write_text(text + "\n")
    print(f"wrote {out}/bench_newton.json and .txt")
    _write_results_page(report, args, page_dir(args, out))
    return goals.exit_code()


def _write_results_page(report, args, directory=None):
    header = [
        "row",
        "contact",
        "a_F",
        "λ",
        "sensor",
        "estimator",
        "ok",
        "mean t (s)",
        "median t (s)",
        "rms ok (cm)",
        "rms all (cm)",
        "pose err (cm)",
        "diverged",
        "left edge",
        "singular",
        "failed",
    ]
    rows = [
        [
            r["row"],
            r["contact"],
            r["a_F"],
            r["lambda"],
            r["sensor"],
            r["estimator"],
            f"{r['successes']}/{r['tests']}",
            r.get("mean_time"),
            r.get("median_time"),
            r.get("rms_error_converged"),
            r.get("rms_all"),
            r.get("pose_error_median"),
            r.get("diverged"),
            r.get("left_edge"),
            r.get("singular"),
            r.get("failed"),
        ]
        for r in sorted(report["rows"], key=lambda r: (r["row"], r["sensor"], r["estimator"]))
    ]
    walls = table(["run", "wall (s) or ratio"], list(report["wall_s"].items()))
    write_page(
        "newton_vs_gho",
        "Newton estimator against the GHO observer",
        [
            ("Per row and estimator", table(header, rows)),
            ("Wall time", walls),
            ("Targets", table(["target", "measured", "met", "why"], report["targets"])),
        ],
        summary=f"{args.trials} trials per Table 1 row (rows {args.rows}), exact and with "
        f"the contact-angle sensor ({args.noise}° noise, {args.offset}° offset, 2000 Hz). "
        "`gho`: the GHO observer; `newton`: the Newton estimator with the initial-pose "
        "solve; `zimmer`: the moving window alone, started from the GHO's û₀. Wall times "
        "include compilation; the ratio rows are Newton / GHO per trial.",
        directory=directory,
    )


if __name__ == "__main__":
    raise SystemExit(main())
