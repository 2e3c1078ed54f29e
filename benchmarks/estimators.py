"""Benchmark: the estimators under the paper's sensor noise, against the Cramér–Rao bound.

    python benchmarks/estimators.py [--trials 30] [--noises 0.1,0.25,0.5,1,2]
        [--estimators mle,ekf,gho,newton] [--edge-trials 4] [--out results/bench_estimators]

On Table 1's trials (`pushjax.table1`: the same seeds, plant records and readings for
every estimator; the GHO with its damped inverse), at each sensor noise σ (degrees,
2000 Hz), per row and estimator:

- converged trials, and those whose plant stayed valid (the count the targets use);
- the RMSE of û at 1.5 s over the valid plants, beside the RMS of the trials' own
  Cramér–Rao standard deviations (`crlb_u`: u₀ and s₀ unknown, at rest at t = 0), and
  their ratio; the RMSE of θ̂ (= (ŝ - s)/r) at 1.5 s;
- the coverage of the 95% intervals, for estimators that give them;
- the cost per trial (wall time of the noise levels after the first, which compiles).

Then the targets of issue 10 at 0.5° (mle: ≥ 29 of 30 valid plants converged in every
row; RMSE ≤ 1.25 × CRLB; coverage 90–98%), the real-time factor of one on-line MLE run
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
            )
            wall = time.perf_counter() - start
            timing.setdefault(name, []).append((k, wall, 6 * args.trials))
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


def targets(rows):
    """Issue 10's targets for the MLE at 0.5°."""
    out = []
    for r in rows:
        if r["estimator"] != "mle" or r["noise"] != 0.5:
            continue
        # "At least 29 of 30 of the trials where the plant stays valid", as a fraction.
        need = math.ceil(r["plant_valid"] * 29 / 30)
        out.append(
            {
                "row": f"{r['contact']} a_F={r['a_F']:g} λ={r['lambda']:g}",
                "converged/valid": f"{r['converged_valid']}/{r['plant_valid']}",
                "converged_ok": r["converged_valid"] >= need,
                "rmse/crlb": r["rmse_over_crlb"],
                "rmse_ok": r["rmse_over_crlb"] is not None and r["rmse_over_crlb"] <= 1.25,
                "rms_z": r["rms_z"],
                "coverage": r["coverage"],
                "coverage_ok": r["coverage"] is not None and 0.90 <= r["coverage"] <= 0.98,
            }
        )
    return out


def real_time_factor(noise: float = 0.5, online: str = "refit", repeats: int = 3):
    """Data time over compute time of one on-line MLE run (1.5 s at 2000 Hz), the best
    of `repeats` runs after compiling, with `MLEEstimator(online=online)`. Run under
    `taskset -c 0` for one core; `cores` says how many this process may use."""
    system = pushjax.table1_system("frictionless")
    push = pushjax.Push([0.0, 5.0], [[0.5, 0.0, 10.0]])
    x0 = pushjax.initial_state(system, push, contact=1.0, normal_angle=math.pi / 2)
    sensor = pushjax.AngleSensor(noise=noise)
    times = pushjax.sample_times(sensor, 1.5)
    traj = pushjax.simulate(system, push, x0, 1.5, num_samples=times.shape[0])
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
        "data_s": 1.5,
        "compile_s": compile_s,
        "run_s": run_s,
        "runs_s": times_s,
        "real_time_factor": 1.5 / run_s,
        "model_solves": int(out.num_steps),
        "final_error_u": float(abs(out.states[-1, 1] - traj.u[-1])),
        "final_std_u": float(out.std[-1, 1]),
    }


def edge_confusion(trials_per_edge: int, duration: float = 1.5, noise: float = 0.5, seed: int = 1):
    """Confusion matrix of the edge bank over random pushes on every pushable edge.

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
    for a, e in enumerate(edges):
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
    p.add_argument("--trials", type=int, default=30, help="trials per row")
    p.add_argument("--noises", default="0.1,0.25,0.5,1,2", help="sensor noise levels, degrees")
    p.add_argument("--estimators", default="mle,ekf,gho,newton")
    p.add_argument("--edge-trials", type=int, default=4, help="edge-bank trials per edge")
    p.add_argument("--edge-duration", type=float, default=1.5, help="edge-bank push duration, s")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="results/bench_estimators")
    args = p.parse_args(argv)
    args.noises = [float(x) for x in args.noises.split(",")]
    estimators = [e for e in args.estimators.split(",") if e]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print(
        f"{cpu_model()}, {os.cpu_count()} cores; devices: {len(jax.devices())} x "
        f"{jax.devices()[0].device_kind} ({jax.default_backend()})",
        flush=True,
    )

    rows, cost = run_noise_levels(args, estimators)
    goals = targets(rows)
    rtf = (
        [real_time_factor(online=mode) for mode in ("refit", "linearised")]
        if "mle" in estimators
        else None
    )
    edges = edge_confusion(args.edge_trials, args.edge_duration) if args.edge_trials > 0 else None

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
        lines.append("edge bank: " + json.dumps(edges))
    text = "\n".join(lines)
    print(text)
    doc = {"rows": rows, "cost": cost, "targets": goals, "real_time": rtf, "edges": edges}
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
        ("Report", code(text)),
    ]
    write_page(
        "estimators",
        "Estimators under sensor noise, against the Cramér–Rao bound",
        sections,
        summary=f"Table 1's trials ({args.trials} per row, seed {args.seed}) with the "
        "contact-angle sensor at 2000 Hz; every estimator on the same readings.",
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
