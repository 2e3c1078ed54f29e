"""`pushjax estimate` on recordings from a simulator that is not pushjax's model.

The recordings are `../shared/data/mitpush-mismatch/`: 24 pushes of the MIT Push
dataset's rect1 (a 9 cm steel square, 837.4 g) written in the dataset's own JSON
format by an independent quasi-static simulator with uneven support pressure (the
centre of pressure 1–5 mm off the centre), friction that varies over the table
(±8 % about 0.30), Coulomb sliding at the probe (μ_c = 0.15), a ±40–90 % force
vibration of wandering frequency, force bias, tip jitter, motion-capture dropouts,
out-of-order stamps and clock offsets (its README). pushjax assumes none of this
beyond the bias. Each file is read as it is (`pushjax.read_mitpush` repairs the
stamps), estimated on its known side (`estimate_recording`: u₀, s₀, μ and the bias;
Huber loss; the scenario guesses μ = 0.3), and scored against `truth.json`.

Reported (issue 26, section 7): the pose error at the start of the window (the first
sample with a motion-capture pose), the median and 90th percentile of the final
position and yaw errors, the same for "the object does not move" and for pushjax's
model run open loop from the true start (`open_loop_from_truth`: what a perfect fit
of the start would reach with the scenario's friction), the u₀ error, how
often the status was `ok` when an error exceeded 3 standard errors or 2 cm, the u₀
error against its Cramér–Rao bound (`pushjax.mle_information` at the true start, with
the fit's μ, bias and noise model: what the readings' noise alone would allow; the
simulator's physics beyond pushjax's model is not in it), and the
time per recording with and without compiling.

    python benchmarks/estimate_mismatch.py [--files 24] [--data DIR] [--out DIR]

Written to `DIR/bench_estimate_mismatch.json` and `.txt` and, in a full run, as a
page of the documentation site, `docs/results/estimate_mismatch.md`. `--quick`: 2
files, the same code.

Targets of a full run (issue 26; exit 1 when one is missed): the initial and the
final pose error medians at most 3 mm and 3°, and no recording with a final error
above 2 cm reported `ok`. A quick run asserts only that every estimate is finite and
every flag comes with its sentence.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import _pushjax_cli

# The console script's XLA setting, before JAX starts (docs: "Compiling faster on CPU").
_pushjax_cli.configure_xla()

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import pushjax  # noqa: E402
import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from pushjax._estimators._mle._model import _model, _residual  # noqa: E402
from pushjax._estimators._mle._parameters import _rest_state, initial_theta  # noqa: E402
from pushjax._experiments._recorded_push import (  # noqa: E402
    _REPORT_NAMES,
    true_contact,
    mitpush_recording,
    prepare_recording,
    fit_recording,
    score_estimate,
)

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _quick import Targets, add_quick, out_dir, page_dir  # noqa: E402
from _results_page import code, cpu_model, table, write_page  # noqa: E402

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "mitpush-mismatch"
#: rect1 in the files' object frame (side i from vertex i to i + 1), cm; the
#: scenario's friction values are guesses (the truth: μ ≈ 0.30 varying, μ_c = 0.15).
VERTICES = [[4.5, 4.5], [-4.5, 4.5], [-4.5, -4.5], [4.5, -4.5]]
R, MASS, MU_GUESS, MU_C = 0.475, 837.4, 0.3, 0.15
#: The padded window (samples): every file's push fits, so one program serves all.
NUM_SAMPLES = 150


def _system():
    return pushjax.PushSystem(
        pushjax.Polygon(VERTICES), edge=0, finger_radius=R, support_mu=MU_GUESS,
        contact_mu=MU_C, mass=MASS,
    )  # fmt: skip


def _wrap_deg(a):
    return np.degrees(np.abs((np.asarray(a) + np.pi) % (2 * np.pi) - np.pi))


def true_start_pose(file_truth: dict, unix_time: float) -> np.ndarray:
    """The true pose (cm, cm, rad) at a tip-clock Unix time, from `truth.json`'s
    noise-free `pose_100hz` (m, tip clock, yaw unwrapped; the object frame's origin is
    rect1's centroid), linearly interpolated."""
    track = file_truth["pose_100hz"]
    t = np.asarray(track["t"], float)
    return np.array([
        100.0 * np.interp(unix_time, t, track["x"]),
        100.0 * np.interp(unix_time, t, track["y"]),
        np.interp(unix_time, t, track["yaw_unwrapped"]),
    ])  # fmt: skip


def open_loop_from_truth(problem, e, pose0, last: int, pose1):
    """The model alone: pushjax's forward model (the fit's, on the known side, with
    the scenario's friction guesses) run open loop along the recorded finger path from
    the true pose `pose0` at the window's start, and its final pose error (cm, degrees)
    against the pose `pose1` at sample `last`.

    The contact follows from the pose (`true_contact`: u₀ along the side; s₀ = r(θ +
    ∠n_b), `pushjax.world_pose` inverted, on the branch of the fitted s₀), and the
    model starts from it at rest relative to the finger, as the fit's does. What a fit
    of the start alone could reach: the rest is the model's own error.
    """
    est = problem.estimator
    system = est.system
    times = np.asarray(problem.data.times)
    p_F = np.asarray(pushjax.finger_motion(est.push, times[0])[0])
    _, u0, _ = true_contact(system, p_F, pose0)
    n_b = np.asarray(system.edge_normal)
    phi = float(pose0[2]) + math.atan2(n_b[1], n_b[0])
    r = float(system.finger_radius)
    phi += 2 * math.pi * round((float(e.params["s0"][0]) / r - phi) / (2 * math.pi))
    x0 = _rest_state(est, jnp.asarray(r * phi), jnp.asarray(u0))
    states, fitted, ok = _open_loop(est, initial_theta(est, x0), problem.data.times)
    if not bool(ok):
        return math.nan, math.nan, math.nan, math.nan
    p_last = pushjax.finger_motion(est.push, times[last])[0]
    pose = np.asarray(pushjax.world_pose(fitted, states[last], p_last))
    # The fit's cost at the true start (its own μ and bias) less its cost at the fit,
    # both at the final noise: < 0 means the search missed a better start.
    est = eqx.tree_at(lambda x: x.force_noise, est, jnp.asarray(e.force_noise))
    names = est.parameter_names()
    fitted_theta = np.array([e.params[_REPORT_NAMES.get(n, n)][0] for n in names])
    start_theta = fitted_theta.copy()
    start_theta[:2] = np.asarray(x0)[:2]
    extra = float(_cost(est, jnp.asarray(start_theta), problem.data)) - float(
        _cost(est, jnp.asarray(fitted_theta), problem.data)
    )
    # The Cramér–Rao bound of u₀ at the true start (the fit's μ, bias and noise model).
    info, _ = _information(est, problem.data, jnp.asarray(start_theta))
    crlb_u0 = float(np.sqrt(np.linalg.inv(np.asarray(info))[1, 1]))
    return (
        float(np.hypot(*(pose[:2] - pose1[:2]))),
        float(_wrap_deg(pose[2] - pose1[2])),
        extra,
        crlb_u0,
    )


@eqx.filter_jit
def _information(est, data, theta):
    """`pushjax.mle_information` at θ, compiled once."""
    return pushjax.mle_information(est, data, theta)


@eqx.filter_jit
def _cost(est, theta, data):
    """The fit's cost Σ r² at θ (`_residual`, every sample)."""
    r, _ = _residual(est, theta, data, jnp.ones(data.times.shape, bool), data.times[-1])
    return jnp.sum(r**2)


@eqx.filter_jit
def _open_loop(est, theta, times):
    """The fit's forward model at θ (`_model`): states, the system at θ, success."""
    states, _, fitted, _, ok = _model(est, theta, times, times[-1])
    return states, fitted, ok


def estimate_file(path: Path, side: int, file_truth: dict):
    """One file: the estimate, its score, the initial-pose errors, the time."""
    system = _system()
    t = time.perf_counter()
    push = pushjax.read_mitpush(path)
    rec = mitpush_recording(push, system)
    problem = prepare_recording(system, rec, edge=side, num_samples=NUM_SAMPLES)
    e = fit_recording(problem)
    cost = time.perf_counter() - t
    score = score_estimate(e, rec, system)
    i_s, i_e = e.window
    ok = np.asarray(rec.truth_valid, bool)[i_s : i_e + 1]
    first = int(np.flatnonzero(ok)[0])
    truth = np.asarray(rec.truth)[i_s + first]
    initial_cm = float(np.hypot(*(e.pose[first, :2] - truth[:2])))
    initial_deg = float(_wrap_deg(e.pose[first, 2] - truth[2]))
    last = int(np.flatnonzero(ok)[-1])
    final_truth = np.asarray(rec.truth)[i_s + last]
    d = e.pose[last] - final_truth
    # Final position error over its standard error (the larger of x, y).
    z_final = float(np.max(np.abs(d[:2]) / np.maximum(e.pose_std[last, :2], 1e-300)))
    pose0 = true_start_pose(file_truth, rec.t0 + float(np.asarray(rec.t)[i_s]))
    open_cm, open_deg, start_cost, crlb_u0 = open_loop_from_truth(
        problem, e, pose0, last, final_truth
    )
    u0, u0_se = e.params["u0"]
    z_u0 = None if score["u0_error_cm"] is None else score["u0_error_cm"] / u0_se
    return {
        "file": path.name,
        "side": side,
        "status": list(e.status),
        "messages": list(e.status_messages),
        "u0_cm": u0,
        "u0_stderr_cm": u0_se,
        "u0_error_cm": score["u0_error_cm"],
        "u0_error_still_cm": score["baseline"]["u0_error_cm"],
        "u0_crlb_cm": crlb_u0,
        "initial_position_error_cm": initial_cm,
        "initial_yaw_error_deg": initial_deg,
        "final_position_error_cm": score["final_position_error_cm"],
        "final_yaw_error_deg": score["final_yaw_error_deg"],
        "final_position_error_still_cm": score["baseline"]["final_position_error_cm"],
        "final_position_error_open_loop_cm": open_cm,
        "final_yaw_error_open_loop_deg": open_deg,
        "cost_at_true_start_minus_fit": start_cost,
        "final_yaw_error_still_deg": score["baseline"]["final_yaw_error_deg"],
        "final_z": z_final,
        "u0_z": z_u0,
        "residual_tau": e.residual_tau,
        "repairs": getattr(push, "repairs", None),
        "cost_s": cost,
    }


def _pct(x, q):
    """The q-th percentile of the finite values of x (NaN if none)."""
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return float(np.percentile(x, q)) if x.size else math.nan


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--files", type=int, help="recordings (default all 24; 2 with --quick)")
    p.add_argument("--data", default=str(DATA), help=f"the data directory (default {DATA})")
    p.add_argument("--out", help="output directory (default results/bench_estimate_mismatch)")
    add_quick(p, "2 recordings")
    args = p.parse_args(argv)
    data = Path(args.data)
    truth = {f["file"]: f for f in json.loads((data / "truth.json").read_text())["files"]}
    names = sorted(truth)
    if args.files is None:
        args.files = 2 if args.quick else len(names)
    # Spread over the sides: every len/files-th file.
    step = max(1, len(names) // args.files)
    names = names[::step][: args.files]
    out = out_dir(args, "results/bench_estimate_mismatch", "estimate_mismatch")
    print(
        f"{cpu_model()}, {jax.device_count()} device(s), {jax.devices()[0].device_kind}",
        flush=True,
    )
    rows = []
    for k, name in enumerate(names):
        row = estimate_file(data / name, int(truth[name]["side"]), truth[name])
        rows.append(row)
        print(
            f"[{k + 1}/{len(names)}] {name}: {','.join(row['status'])}; initial "
            f"{row['initial_position_error_cm']:.2f} cm {row['initial_yaw_error_deg']:.1f} deg, "
            f"final {row['final_position_error_cm']:.2f} cm {row['final_yaw_error_deg']:.1f} "
            f"deg (still {row['final_position_error_still_cm']:.2f} cm); u0 error "
            f"{row['u0_error_cm']:.2f} cm (se {row['u0_stderr_cm']:.2g}); {row['cost_s']:.1f} s",
            file=sys.stderr,
            flush=True,
        )
    col = {key: np.array([r[key] for r in rows], float) for key in rows[0] if key not in (
        "file", "status", "messages", "repairs", "u0_z")}  # fmt: skip
    is_ok = np.array([r["status"] == ["ok"] for r in rows])
    gross = col["final_position_error_cm"] > 2.0
    beyond = col["final_z"] > 3.0
    costs = col["cost_s"]
    summary = {
        "files": len(rows),
        "ok": int(is_ok.sum()),
        "initial_position_median_cm": _pct(col["initial_position_error_cm"], 50),
        "initial_yaw_median_deg": _pct(col["initial_yaw_error_deg"], 50),
        "initial_position_p90_cm": _pct(col["initial_position_error_cm"], 90),
        "initial_yaw_p90_deg": _pct(col["initial_yaw_error_deg"], 90),
        "final_position_median_cm": _pct(col["final_position_error_cm"], 50),
        "final_position_p90_cm": _pct(col["final_position_error_cm"], 90),
        "final_yaw_median_deg": _pct(col["final_yaw_error_deg"], 50),
        "final_yaw_p90_deg": _pct(col["final_yaw_error_deg"], 90),
        "still_position_median_cm": _pct(col["final_position_error_still_cm"], 50),
        "still_position_p90_cm": _pct(col["final_position_error_still_cm"], 90),
        "still_yaw_median_deg": _pct(col["final_yaw_error_still_deg"], 50),
        "still_yaw_p90_deg": _pct(col["final_yaw_error_still_deg"], 90),
        "open_loop_files": int(np.sum(np.isfinite(col["final_position_error_open_loop_cm"]))),
        "open_loop_position_median_cm": _pct(col["final_position_error_open_loop_cm"], 50),
        "open_loop_position_p90_cm": _pct(col["final_position_error_open_loop_cm"], 90),
        "open_loop_yaw_median_deg": _pct(col["final_yaw_error_open_loop_deg"], 50),
        "open_loop_yaw_p90_deg": _pct(col["final_yaw_error_open_loop_deg"], 90),
        "search_missed_better_start": int(np.sum(col["cost_at_true_start_minus_fit"] < 0)),
        "u0_error_median_cm": _pct(col["u0_error_cm"], 50),
        "u0_error_still_median_cm": _pct(col["u0_error_still_cm"], 50),
        "u0_crlb_median_cm": _pct(col["u0_crlb_cm"], 50),
        "u0_error_over_crlb_median": _pct(col["u0_error_cm"] / col["u0_crlb_cm"], 50),
        "u0_within_2_crlb": int(np.sum(col["u0_error_cm"] <= 2 * col["u0_crlb_cm"])),
        "gross_errors": int(gross.sum()),
        "gross_errors_reported_ok": int((gross & is_ok).sum()),
        "beyond_3_stderr": int(beyond.sum()),
        "beyond_3_stderr_reported_ok": int((beyond & is_ok).sum()),
        "first_cost_s": float(costs[0]),
        "median_later_cost_s": float(np.median(costs[1:])) if costs.size > 1 else math.nan,
    }
    sm = summary
    n = len(rows)
    lines = [
        f"files                      {n}, status ok in {sm['ok']}",
        f"initial pose error         median {sm['initial_position_median_cm']:.3g} cm "
        f"{sm['initial_yaw_median_deg']:.3g} deg; 90th percentile "
        f"{sm['initial_position_p90_cm']:.3g} cm {sm['initial_yaw_p90_deg']:.3g} deg",
        f"final pose error           median {sm['final_position_median_cm']:.3g} cm "
        f"{sm['final_yaw_median_deg']:.3g} deg; 90th percentile "
        f"{sm['final_position_p90_cm']:.3g} cm {sm['final_yaw_p90_deg']:.3g} deg",
        f"object does not move       median {sm['still_position_median_cm']:.3g} cm "
        f"{sm['still_yaw_median_deg']:.3g} deg; 90th percentile "
        f"{sm['still_position_p90_cm']:.3g} cm {sm['still_yaw_p90_deg']:.3g} deg",
        f"model open loop from truth median {sm['open_loop_position_median_cm']:.3g} cm "
        f"{sm['open_loop_yaw_median_deg']:.3g} deg; 90th percentile "
        f"{sm['open_loop_position_p90_cm']:.3g} cm {sm['open_loop_yaw_p90_deg']:.3g} deg "
        f"({sm['open_loop_files']} files)",
        f"true start cheaper         in {sm['search_missed_better_start']} of {n} files the "
        "cost at the true start (fitted mu, bias) is below the fit's",
        f"u0 error                   median {sm['u0_error_median_cm']:.3g} cm (middle of "
        f"the edge: {sm['u0_error_still_median_cm']:.3g} cm)",
        f"u0 error / CRLB            median {sm['u0_error_over_crlb_median']:.3g} (median "
        f"CRLB {sm['u0_crlb_median_cm']:.3g} cm); within 2 CRLB in {sm['u0_within_2_crlb']} "
        f"of {n}",
        f"final error > 2 cm         {sm['gross_errors']}, of them reported ok: "
        f"{sm['gross_errors_reported_ok']}",
        f"final error > 3 stderr     {sm['beyond_3_stderr']}, of them reported ok: "
        f"{sm['beyond_3_stderr_reported_ok']}",
        f"time per recording         first {sm['first_cost_s']:.1f} s (compiling), then "
        f"median {sm['median_later_cost_s']:.1f} s",
    ]
    goals = Targets(args.quick)
    goals.check(
        "initial pose",
        sm["initial_position_median_cm"] <= 0.3 and sm["initial_yaw_median_deg"] <= 3.0,
        f"median {sm['initial_position_median_cm']:.3g} cm, "
        f"{sm['initial_yaw_median_deg']:.3g}° (target 0.3 cm, 3°)",
        "issue 26: the final error follows the error of the start",
    )
    goals.check(
        "final pose",
        sm["final_position_median_cm"] <= 0.3 and sm["final_yaw_median_deg"] <= 3.0,
        f"median {sm['final_position_median_cm']:.3g} cm, "
        f"{sm['final_yaw_median_deg']:.3g}° (target 0.3 cm, 3°)",
        "issue 26: where the object is after the push",
    )
    goals.check(
        "honest status",
        sm["gross_errors_reported_ok"] == 0,
        f"{sm['gross_errors_reported_ok']} of {sm['gross_errors']} errors > 2 cm reported ok",
        "issue 26: a status that never says ok for a bad fit",
    )
    goals.check(
        "finite and explained",
        all(np.isfinite(r["final_position_error_cm"]) for r in rows)
        and all(len(r["messages"]) == (0 if r["status"] == ["ok"] else len(r["status"]))
                for r in rows),  # fmt: skip
        "every error finite; one sentence per flag",
        "a NaN or an unexplained flag is a bug",
        quick=True,
    )
    lines += ["", goals.report()]
    text = "\n".join(lines)
    print(text)
    doc = {"summary": summary, "files": rows, "targets": goals.rows()}
    (out / "bench_estimate_mismatch.json").write_text(json.dumps(doc, indent=2, default=float))
    (out / "bench_estimate_mismatch.txt").write_text(text + "\n")
    print(f"wrote {out}/bench_estimate_mismatch.json and .txt")
    keys = ["file", "status", "initial_position_error_cm", "initial_yaw_error_deg",
            "final_position_error_cm", "final_yaw_error_deg", "final_position_error_still_cm",
            "final_position_error_open_loop_cm", "final_yaw_error_open_loop_deg",
            "cost_at_true_start_minus_fit",
            "u0_error_cm", "u0_stderr_cm", "residual_tau", "cost_s"]  # fmt: skip
    per_file = [
        [",".join(r[k]) if k == "status" else r[k] for k in keys] for r in rows
    ]
    write_page(
        "estimate_mismatch",
        "pushjax estimate on recordings of an independent simulator",
        [
            ("Per recording", table(keys, per_file)),
            ("Targets", table(["target", "measured", "met", "why"], goals.rows())),
            ("Report", code(text)),
        ],
        summary=f"{n} MIT Push files of `../shared/data/mitpush-mismatch` (an independent "
        "simulator with uneven pressure, varying friction, sliding contact, vibration, "
        "bias, jitter, dropouts, out-of-order stamps and clock offsets), each estimated on "
        "its known side by `estimate_recording` (u₀, s₀, μ, bias; Huber loss) and scored "
        "against the files' truth, beside 'the object does not move'.",
        directory=page_dir(args, out),
    )
    return goals.exit_code()


if __name__ == "__main__":
    raise SystemExit(main())
