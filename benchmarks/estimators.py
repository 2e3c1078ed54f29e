"""Benchmark: the estimators under the paper's sensor noise, against the Cramér–Rao bound.

    python benchmarks/estimators.py [--trials 30] [--noises 0.1,0.25,0.5,1,2]
        [--estimators mle,ekf,gho,newton] [--edge-trials 4] [--out results/bench_estimators]
        [--quick]

On Table 1's trials (`pushjax.table1`: the same seeds, plant records and readings for
every estimator; the GHO with its damped inverse), at each sensor noise σ (degrees,
2000 Hz), per row and estimator:

- converged trials, and those whose plant stayed valid (the count the targets use);
- the RMSE of û at 1.5 s over the valid plants, beside the RMS of the trials' own
  Cramér–Rao standard deviations (`crlb_u`: u₀ and s₀ unknown, at rest at t = 0), and
  their ratio; the RMSE of θ̂ (= (ŝ - s)/r) at 1.5 s;
- the coverage of the 95% intervals, for estimators that give them;
- the cost per trial (wall time of the noise levels after the first, which compiles).

Then the MLE's targets at 0.5° (below), the real-time factor of one on-line MLE run
(1.5 s of data at 2000 Hz, divided by its compute time) with `online="refit"` and
`"linearised"` (run under `taskset -c 0` for one core), and the unknown
edge: a confusion matrix of `pushjax.mle_edge_bank` over random trials on every
pushable edge of `TABLE1_HEPTAGON` (`--edge-trials` per edge, pushes of
`--edge-duration` s, default 1.5: the target is the edge "by 1.5 s"), with the
posterior the bank gave the edge it chose and the true one, and the accuracy among the
trials where it was confident (chosen edge's posterior ≥ 0.9). A plot of
RMSE against noise with the bound is written to `DIR/rmse_vs_noise.png`; the numbers
to `DIR/bench_estimators.json` and `.txt` and the documentation page
`docs/results/estimators.md`.

Targets, asserted in a full run (exit code 1 when one is missed), for the MLE at 0.5°
in every Table 1 row, over the trials whose plant stayed valid (n of them):

- converged: at least ⌈29 n / 30⌉ (issue 10: "29 of 30");
- RMSE of û at 1.5 s ≤ 1.25 × the RMS of the trials' Cramér–Rao bounds (issue 10);
- coverage of the 95% intervals: the count of covering trials inside the two-sided
  acceptance region of Binomial(n, 0.95) at level 1% / (rows checked) (`_quick`).
  This replaces issue 10's "90–98%", which at n = 30 fails 30 of 30 (21% likely for
  exact intervals) and passes only 27–29.

And for the edge bank: among the trials where it is confident (chosen edge's posterior
≥ 0.9), the count it got right is at least the 1% lower point of Binomial(m, 0.9): a
posterior of 0.9 or more promises at least 90% right. The EKF, GHO and Newton rows are
reported beside the bound, not asserted (the EKF's intervals are known to be too narrow
in frictionless contact; docs: Observers and estimators).

`--quick`: 2 trials per row at 0.5° only, in the frictionless rows, the MLE only
(`--estimators`, `--contacts` to change), the real-time factor of the linearised
on-line MLE on 0.2 s of data once, the edge bank with one 0.5 s push on one true edge;
outputs and the page to `--out` (default a temporary directory); the targets are
computed and printed, not asserted. The MLE's programs take most of its time, compiling.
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

# The console script's XLA setting, before JAX starts (docs: "Compiling faster on CPU").
_pushjax_cli.configure_xla()

import jax  # noqa: E402

jax.config.update("jax_num_cpu_devices", os.cpu_count() or 1)

import numpy as np  # noqa: E402

import pushjax  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from _quick import (  # noqa: E402
    ALPHA,
    Targets,
    add_quick,
    binomial_lower,
    binomial_region,
    out_dir,
    page_dir,
)
from _results_page import code, cpu_model, table, write_page  # noqa: E402

#: The edge bank is "confident" when its chosen edge has at least this posterior.
CONFIDENT = 0.9

LABELS = {"gho": "gho (damped)", "mle": "mle", "ekf": "ekf", "newton": "newton"}


def _theta_rmse(result, plant_valid) -> float | None:
    """RMSE of θ̂ at the last valid sample, rad: θ = s / r - const, so δθ = δs / r."""
    if not plant_valid.any():
        return None
    last = np.maximum(np.sum(np.asarray(result.valid), axis=-1) - 1, 0)
    ds = np.take_along_axis(np.asarray(result.s_hat) - np.asarray(result.s), last[:, None], -1)
    return float(np.sqrt(np.mean(ds[plant_valid, 0] ** 2)))  # r = 1 cm


def _rms_z(result, plant_valid) -> float | None:
    """RMS over the valid plants of each trial's error in û at 1.5 s over its own
    Cramér–Rao standard deviation: 1 for an efficient estimator. Unlike `rmse_u /
    crlb_u` (RMS over RMS), it weighs every trial alike; that ratio is ruled by the few
    trials whose bound is largest (u₀ near an end of the edge)."""
    if not plant_valid.any():
        return None
    z = np.asarray(result.final_error)[plant_valid] / np.asarray(result.crlb_u)[plant_valid]
    return float(np.sqrt(np.mean(z**2)))


def run_noise_levels(args, estimators):
    rows = []
    timing = {}
    for k, noise in enumerate(args.noises):
        sensor = pushjax.AngleSensor(rate=2000.0, noise=noise)
        for name in estimators:
            start = time.perf_counter()
            last = [start]

            def progress(label, done, total, last=last, noise=noise):
                now = time.perf_counter()
                if done == total or now - last[0] > 20:
                    last[0] = now
                    print(f"  [{noise}°] {label}: {done}/{total} ({now - start:.0f} s)", flush=True)

            records, raw = pushjax.table1(
                args.trials,
                args.seed,
                estimators=(name,),
                inverses=("damped",),
                sensor=sensor,
                progress=progress,
                contacts=tuple(args.contacts),
            )
            wall = time.perf_counter() - start
            timing.setdefault(name, []).append((k, wall, len(records) * args.trials))
            for rec in records:
                i = next(
                    j
                    for j, r in enumerate(pushjax.PAPER_TABLE1)
                    if (r.contact, r.a_F, r.lam) == (rec["contact"], rec["a_F"], rec["lambda"])
                )
                result = next(v for key, v in raw.items() if key[0] == i and key[1] == name)
                plant = np.asarray(result.plant_valid, bool)
                converged_valid = int(np.sum(np.asarray(result.converged) & plant))
                ratio = (
                    rec["rmse_u"] / rec["crlb_u"]
                    if rec["rmse_u"] is not None and rec["crlb_u"]
                    else None
                )
                rows.append(
                    {
                        "noise": noise,
                        "estimator": name,
                        "contact": rec["contact"],
                        "a_F": rec["a_F"],
                        "lambda": rec["lambda"],
                        "successes": rec["successes"],
                        "plant_valid": rec["plant_valid"],
                        "converged_valid": converged_valid,
                        "rmse_u": rec["rmse_u"],
                        "crlb_u": rec["crlb_u"],
                        "rmse_over_crlb": ratio,
                        "rms_z": _rms_z(result, plant),
                        "rmse_theta": _theta_rmse(result, plant),
                        "coverage": rec["coverage"],
                    }
                )
            print(f"{name} at {noise}°: {wall:.1f} s", flush=True)
    cost = {}
    for name, runs in timing.items():
        later = [w / n for k, w, n in runs if k > 0]
        cost[name] = {
            "first_run_s_per_trial": runs[0][1] / runs[0][2],
            "s_per_trial": float(np.mean(later)) if later else None,
        }
    return rows, cost


def targets(rows, goals: Targets):
    """The MLE's targets at 0.5° (module docs), each row's checked into `goals`; the
    rows of the page's targets table."""
    mle = [r for r in rows if r["estimator"] == "mle" and r["noise"] == 0.5]
    alpha = ALPHA / max(len(mle), 1)  # every row at once: 1% in all
    out = []
    for r in mle:
        name = f"{r['contact']} a_F={r['a_F']:g} λ={r['lambda']:g}"
        n = r["plant_valid"]
        # "At least 29 of 30 of the trials where the plant stays valid", as a fraction.
        need = math.ceil(n * 29 / 30)
        converged_ok = goals.check(
            f"mle converged, {name}",
            r["converged_valid"] >= need,
            f"{r['converged_valid']}/{n} (need {need})",
            "issue 10: 29 of 30 valid plants converged",
        )
        ratio = r["rmse_over_crlb"]
        rmse_ok = goals.check(
            f"mle RMSE, {name}",
            ratio is not None and ratio <= 1.25,
            "rmse/crlb " + ("-" if ratio is None else f"{ratio:.3f}") + " <= 1.25",
            "issue 10: within 25% of the Cramér–Rao bound",
        )
        covered = None if r["coverage"] is None else round(r["coverage"] * n)
        lo, hi = binomial_region(n, 0.95, alpha)
        coverage_ok = goals.check(
            f"mle coverage, {name}",
            covered is not None and lo <= covered <= hi,
            f"{covered}/{n} in [{lo}, {hi}]",
            f"95% intervals: Binomial({n}, 0.95), two-sided, level {alpha:.2g}",
        )
        out.append(
            {
                "row": name,
                "converged/valid": f"{r['converged_valid']}/{n}",
                "converged_ok": converged_ok,
                "rmse/crlb": ratio,
                "rmse_ok": rmse_ok,
                "rms_z": r["rms_z"],
                "coverage": r["coverage"],
                "coverage_region": f"{lo}-{hi} of {n}",
                "coverage_ok": coverage_ok,
            }
        )
    return out


def edge_targets(edges, goals: Targets):
    """The edge bank's target (module docs) into `goals`."""
    confident = [t for t in edges["trials"] if t["p_chosen"] >= CONFIDENT]
    right = sum(t["chosen"] == t["edge"] for t in confident)
    need = binomial_lower(len(confident), CONFIDENT)
    goals.check(
        "edge bank, confident picks",
        right >= need,
        f"{right}/{len(confident)} right (need {need})",
        f"a posterior >= {CONFIDENT} promises >= {CONFIDENT:.0%} right: Binomial lower "
        f"1% point",
    )


def real_time_factor(
    noise: float = 0.5, online: str = "refit", repeats: int = 3, duration: float = 1.5
):
    """Data time over compute time of one on-line MLE run (`duration` s at 2000 Hz), the
    best of `repeats` runs after compiling, with `MLEEstimator(online=online)`. Run
    under `taskset -c 0` for one core; `cores` says how many this process may use."""
    system = pushjax.table1_system("frictionless")
    push = pushjax.Push([0.0, 5.0], [[0.5, 0.0, 10.0]])
    x0 = pushjax.initial_state(system, push, contact=1.0, normal_angle=math.pi / 2)
    sensor = pushjax.AngleSensor(noise=noise)
    times = pushjax.sample_times(sensor, duration)
    traj = pushjax.simulate(system, push, x0, duration, num_samples=times.shape[0])
    s = pushjax.measure_angles(sensor, 1.0, traj.s, jax.random.PRNGKey(0))
    data = pushjax.MLEData(times, s, traj.valid)
    est = pushjax.MLEEstimator(system, push, noise=noise, online=online)
    run = jax.jit(lambda d: pushjax.mle_estimate(est, d, x0.at[1].set(-1.0)))
    start = time.perf_counter()
    jax.block_until_ready(run(data))
    compile_s = time.perf_counter() - start
    times_s = []
    for _ in range(repeats):
        start = time.perf_counter()
        out = jax.block_until_ready(run(data))
        times_s.append(time.perf_counter() - start)
    run_s = min(times_s)
    return {
        "online": online,
        "cores": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "data_s": duration,
        "compile_s": compile_s,
        "run_s": run_s,
        "runs_s": times_s,
        "real_time_factor": duration / run_s,
        "model_solves": int(out.num_steps),
        "final_error_u": float(abs(out.states[-1, 1] - traj.u[-1])),
        "final_std_u": float(out.std[-1, 1]),
    }


def edge_confusion(
    trials_per_edge: int,
    duration: float = 1.5,
    noise: float = 0.5,
    seed: int = 1,
    max_edges: int | None = None,
):
    """Confusion matrix of the edge bank over random pushes on every pushable edge (the
    first `max_edges` of them, if given, as true edges; the bank weighs them all).

    Trials are Table 1's frictionless a_F = 10 draws (u₀ uniform on the edge), pushed
    for `duration` s; those whose plant leaves the model are skipped. Besides the
    matrix: each trial's posterior of the chosen and of the true edge, and the accuracy
    among trials whose chosen edge has posterior ≥ `CONFIDENT`.
    """
    base = pushjax.table1_system("frictionless")
    edges = pushjax.pushable_edges(base)
    row = pushjax.Table1Row("frictionless", 10.0, 10.0, 0, 0.0)
    sensor = pushjax.AngleSensor(noise=noise)
    confusion = np.zeros((len(edges), len(edges)), int)
    est = pushjax.MLEEstimator(base, pushjax.Push([0.0, 5.0], [[0.5, 0.0, 10.0]]), noise=noise)

    @jax.jit
    def bank(data):
        return jax.vmap(lambda d: pushjax.mle_edge_bank(est, d))(data)

    skipped = 0
    trials_out = []
    for a, e in enumerate(edges[:max_edges]):
        system = pushjax.PushSystem(
            base.polygon, edge=e, finger_radius=1.0, support_mu=0.3, contact_mu=0.0
        )
        config = pushjax.TrialConfig(
            system, contact="frictionless", sensor=sensor, duration=duration
        )
        trials = pushjax.table1_trials(
            config, row, trials_per_edge, jax.random.fold_in(jax.random.PRNGKey(seed), e)
        )
        records = jax.jit(jax.vmap(lambda t, c=config: pushjax.plant_record(c, t)))(trials)
        data = pushjax.MLEData(records.t, records.s_measured, records.valid)
        result = bank(data)
        ok = np.asarray(records.outcome) == 0
        skipped += int(np.sum(~ok))
        probabilities = np.asarray(result.probabilities)
        u0 = np.asarray(records.states)[:, 0, 1]
        for k in np.flatnonzero(ok):
            b = edges.index(int(np.asarray(result.best)[k]))
            confusion[a, b] += 1
            trials_out.append(
                {
                    "edge": e,
                    "u0": float(u0[k]),
                    "chosen": edges[b],
                    "p_chosen": float(probabilities[k, b]),
                    "p_true": float(probabilities[k, a]),
                }
            )
        print(f"  edge bank: edge {e} done", flush=True)
    accuracy = float(np.trace(confusion) / max(confusion.sum(), 1))
    confident = [t for t in trials_out if t["p_chosen"] >= CONFIDENT]
    return {
        "duration_s": duration,
        "edges": list(edges),
        "confusion": confusion.tolist(),
        "accuracy": accuracy,
        "confident_fraction": len(confident) / max(len(trials_out), 1),
        "confident_accuracy": (
            float(np.mean([t["chosen"] == t["edge"] for t in confident])) if confident else None
        ),
        "wrong": [t for t in trials_out if t["chosen"] != t["edge"]],
        "trials": trials_out,
        "skipped_invalid_plants": skipped,
    }


def plot(rows, path: Path):
    """RMSE of û (top, with the Cramér–Rao bound) and of θ̂ (bottom) at 1.5 s against
    the noise, in the a_F = 0, λ = 10 rows of each contact."""
    import matplotlib.figure

    fig = matplotlib.figure.Figure(figsize=(10, 7), layout="constrained")
    axes = fig.subplots(2, 2, sharex=True, sharey="row")
    for col, contact in enumerate(("frictionless", "rolling")):
        sel = [
            r for r in rows if r["contact"] == contact and r["a_F"] == 0.0 and r["lambda"] == 10.0
        ]
        for row, (key, label) in enumerate(
            (("rmse_u", "RMSE of û at 1.5 s (cm)"), ("rmse_theta", "RMSE of θ̂ at 1.5 s (rad)"))
        ):
            ax = axes[row, col]
            for name in sorted({r["estimator"] for r in sel}):
                pts = sorted(
                    (r["noise"], r[key]) for r in sel if r["estimator"] == name and r.get(key)
                )
                if pts:
                    ax.loglog(*zip(*pts), "o-", label=LABELS.get(name, name))
            if key == "rmse_u":
                bound = sorted({(r["noise"], r["crlb_u"]) for r in sel if r["crlb_u"]})
                if bound:
                    ax.loglog(*zip(*bound), "k--", label="Cramér–Rao bound")
                ax.set_title(f"{contact}, a_F = 0")
            ax.grid(True, which="both", alpha=0.3)
            if col == 0:
                ax.set_ylabel(label)
            if row == 1:
                ax.set_xlabel("angle noise σ (deg)")
    if axes[0, 0].get_legend_handles_labels()[0]:
        axes[0, 0].legend()
    fig.savefig(path, dpi=120)
    return path


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, help="trials per row (default 30; quick 2)")
    p.add_argument("--noises", help="sensor noise levels, degrees (default 0.1,0.25,0.5,1,2)")
    p.add_argument("--estimators", help="default mle,ekf,gho,newton; quick mle,gho")
    p.add_argument("--edge-trials", type=int, help="edge-bank trials per edge (4; quick 1)")
    p.add_argument("--edge-duration", type=float, help="edge-bank push duration, s (1.5)")
    p.add_argument("--contacts", help="Table 1's contact types (default both; quick frictionless)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", help="output directory (default results/bench_estimators)")
    add_quick(p, "2 frictionless trials per row at 0.5°, the MLE, short real-time and edge runs")
    args = p.parse_args(argv)
    full = {"trials": 30, "noises": "0.1,0.25,0.5,1,2", "estimators": "mle,ekf,gho,newton"}
    full.update(edge_trials=4, edge_duration=1.5, contacts="frictionless,rolling")
    quick = {"trials": 2, "noises": "0.5", "estimators": "mle"}
    quick.update(edge_trials=1, edge_duration=0.5, contacts="frictionless")
    for key, value in (quick if args.quick else full).items():
        if getattr(args, key) is None:
            setattr(args, key, value)
    args.noises = [float(x) for x in args.noises.split(",")]
    args.contacts = [c for c in args.contacts.split(",") if c]
    estimators = [e for e in args.estimators.split(",") if e]
    out = out_dir(args, "results/bench_estimators", "estimators")
    print(
        f"{cpu_model()}, {os.cpu_count()} cores; devices: {len(jax.devices())} x "
        f"{jax.devices()[0].device_kind} ({jax.default_backend()})",
        flush=True,
    )

    rows, cost = run_noise_levels(args, estimators)
    checks = Targets(args.quick)
    goals = targets(rows, checks)
    # Quick: the linearised on-line MLE only (Table 1's MLE runs the refit already).
    timing = {"repeats": 1, "duration": 0.2} if args.quick else {}
    modes = ("linearised",) if args.quick else ("refit", "linearised")
    rtf = (
        [real_time_factor(online=mode, **timing) for mode in modes]
        if "mle" in estimators
        else None
    )
    edges = (
        edge_confusion(args.edge_trials, args.edge_duration, max_edges=1 if args.quick else None)
        if args.edge_trials > 0
        else None
    )
    if edges:
        edge_targets(edges, checks)
    checks.check(
        "finite",
        all(r["rmse_u"] is None or math.isfinite(r["rmse_u"]) for r in rows),
        "every RMSE finite",
        "a NaN would be a failure the trial outcomes did not report",
        quick=True,
    )

    header = [
        "σ°",
        "estimator",
        "row",
        "ok",
        "valid",
        "conv/valid",
        "rmse_u",
        "crlb_u",
        "ratio",
        "rms z",
        "rmse_θ",
        "coverage",
    ]
    body = [
        [
            r["noise"],
            r["estimator"],
            f"{r['contact']} {r['a_F']:g} {r['lambda']:g}",
            r["successes"],
            r["plant_valid"],
            r["converged_valid"],
            r["rmse_u"],
            r["crlb_u"],
            r["rmse_over_crlb"],
            r["rms_z"],
            r["rmse_theta"],
            r["coverage"],
        ]
        for r in rows
    ]
    lines = ["  ".join(f"{h:>10}" for h in header)]
    for b in body:
        lines.append(
            "  ".join(f"{x:>10.4g}" if isinstance(x, float) else f"{str(x):>10}" for x in b)
        )
    lines.append("")
    lines.append("cost per trial (s): " + json.dumps(cost))
    lines.append("targets at 0.5° (mle): " + json.dumps(goals, indent=1))
    for r in rtf or []:
        lines.append(f"real-time factor (online={r['online']}): " + json.dumps(r))
    if edges:
        lines.append(
            "edge bank: " + json.dumps({k: v for k, v in edges.items() if k != "trials"})
        )
    lines += ["", checks.report()]
    text = "\n".join(lines)
    print(text)
    doc = {"rows": rows, "cost": cost, "targets": goals, "real_time": rtf, "edges": edges}
    doc["checks"] = checks.rows()
    (out / "bench_estimators.json").write_text(json.dumps(doc, indent=2))
    (out / "bench_estimators.txt").write_text(text + "\n")
    figure = plot(rows, out / "rmse_vs_noise.png")
    print(f"wrote {figure}")
    sections = [
        ("Accuracy against the bound", table(header, body)),
        (
            "Targets at 0.5° (mle)",
            table(list(goals[0]) if goals else ["-"], [list(g.values()) for g in goals]),
        ),
        ("Every target", table(["target", "measured", "met", "why"], checks.rows())),
        ("Report", code(text)),
    ]
    write_page(
        "estimators",
        "Estimators under sensor noise, against the Cramér–Rao bound",
        sections,
        summary=f"Table 1's trials ({args.trials} per row, seed {args.seed}) with the "
        "contact-angle sensor at 2000 Hz; every estimator on the same readings.",
        directory=page_dir(args, out),
    )
    return checks.exit_code()


if __name__ == "__main__":
    raise SystemExit(main())
