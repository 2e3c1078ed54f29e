"""`pushjax estimate` on synthetic MIT Push recordings, against the Cramér–Rao bound.

Pushes of a 9 cm steel square (rect1, 837.4 g) by the MIT probe (r = 4.75 mm) at
10 cm/s with a ramp start, written as MIT Push files by `pushjax.synthetic_mitpush`:
250 Hz streams, contact friction μ_c = 0.15 (sliding and sticking), support friction
μ = 0.25 unknown to the estimator (its scenario says 0.4), a force bias of up to
1.5 N per file (unknown), clock offsets of a few ms, a 0.2 s motion-capture dropout,
14 Hz force oscillation of 20%, and force noise such that the force direction
scatters by about 5°. Each file is read back, estimated (`estimate_recording`,
unknowns s₀, u₀, μ, bias; Huber loss), and scored against the simulated truth.

The Cramér–Rao bound is that of the same data under the estimator's noise model
(white Gaussian force noise and a vibration along the force, `force_vibration` κ =
0.2/√2, the oscillation's relative standard deviation, taken as white) and forward
model (the fixed grid, `forward="grid"`, as the recording fit runs), at the true
parameters (`pushjax.mle_information`); the oscillation is a 14 Hz sine, correlated
in time, which the white vibration model only approximates. The baseline is "the
object does not move".

    python benchmarks/estimate_mitpush.py [--trials 10] [--out results/bench_estimate_mitpush]

Written to `DIR/bench_estimate_mitpush.json` and `.txt` and, in a full run, as a page
of the documentation site, `docs/results/estimate_mitpush.md`. `--quick`: 2 trials,
the same code; the page goes to `--out` (default a temporary directory).

Targets (a full run exits 1 when it misses one), each against the baseline "the object
does not move" (its u₀ is the middle of the edge), which an estimate of the motion
must beat to be worth anything: the RMS over the trials of the final position error,
of the final yaw error and of the u₀ error are each below the baseline's. The u₀ error
over its Cramér–Rao bound is reported but not asserted: the bound takes the 14 Hz
oscillation as white vibration, so no factor of the bound is promised (docs:
Recordings, "Limits").
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import _pushjax_cli

# The console script's XLA setting, before JAX starts (docs: "Compiling faster on CPU").
_pushjax_cli.configure_xla()

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import pushjax  # noqa: E402
from pushjax._estimators._mle._model import _model  # noqa: E402
from pushjax._estimators._mle._parameters import _rest_state  # noqa: E402
from pushjax._experiments._recorded_push import (  # noqa: E402
    estimate_recording,
    mitpush_recording,
    prepare_recording,
    score_estimate,
)

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _quick import Targets, add_quick, out_dir, page_dir  # noqa: E402
from _results_page import code, cpu_model, table, write_page  # noqa: E402

R = 0.475
SQUARE = [[-4.5, -4.5], [4.5, -4.5], [4.5, 4.5], [-4.5, 4.5]]
MASS, MU, MU_C = 837.4, 0.25, 0.15
#: The force oscillation of the recordings: (relative amplitude, Hz).
OSCILLATION = (0.2, 14.0)


def trial(seed: int, tmp: Path):
    rng = np.random.default_rng(seed)
    system = pushjax.PushSystem(
        pushjax.Polygon(SQUARE), edge=0, finger_radius=R, support_mu=MU, contact_mu=MU_C, mass=MASS
    )
    angle = rng.uniform(-0.35, 0.35)
    u0 = rng.uniform(-2.5, 2.5)
    v = 10.0 * np.array([math.sin(angle), math.cos(angle)])
    v0 = 0.05 * v
    push = pushjax.Push(
        v0, [[0.1, *((v - v0) / 0.1)], [0.6, 0, 0], [0.1, *(-v / 0.1)]], position=(0, -4.5 - R)
    )
    est0 = pushjax.MLEEstimator(system, push, measurement="force", contact="coulomb")
    x0 = np.asarray(_rest_state(est0, jnp.asarray(R * math.pi / 2), jnp.asarray(u0)))
    # 5° direction scatter: σ = tan 5° of the steady force's size (μ m g, roughly).
    noise = math.tan(math.radians(5.0)) * MU * MASS * 981.0
    bias = rng.uniform(-1.0, 1.0, 2) * 1.0e5
    mit, truth = pushjax.synthetic_mitpush(
        system, push, x0, 0.8, key=jax.random.PRNGKey(seed), force_bias=bias,
        force_noise=noise, oscillation=OSCILLATION, clock_offsets=(0.003, -0.002),
        dropouts=[(0.3, 0.2)], pose_noise=(0.05, 0.002), tip_noise=0.005,
    )  # fmt: skip
    path = tmp / f"push{seed}.json"
    pushjax.write_mitpush(path, mit)
    guess = pushjax.PushSystem(
        pushjax.Polygon(SQUARE), edge=0, finger_radius=R, support_mu=0.4, contact_mu=MU_C, mass=MASS
    )
    rec = mitpush_recording(pushjax.read_mitpush(path), guess)
    t = time.perf_counter()
    e = estimate_recording(guess, rec, fit=("mu", "bias"), num_samples=200)
    cost = time.perf_counter() - t
    score = score_estimate(e, rec, guess)
    # The bound at the truth, on the same window and noise model.
    problem = prepare_recording(guess, rec, fit=("mu", "bias"), num_samples=200)
    est = pushjax.MLEEstimator(
        system, problem.estimator.push, measurement="force", contact="coulomb",
        forward=problem.estimator.forward, fit=("support_mu", "force_offset"),
        force_sensor=pushjax.ForceSensor(offset=bias),
        force_noise=noise, force_vibration=OSCILLATION[0] / math.sqrt(2.0),
        sample_rate=problem.estimator.sample_rate,
        offset_prior=None if problem.estimator.offset_prior is None else np.asarray(
            problem.estimator.offset_prior),
    )  # fmt: skip
    i_s = problem.window[0]
    tau_s = rec.t0 + rec.t[i_s] - truth.t0_unix
    tr = truth.trajectory
    k = int(np.searchsorted(np.asarray(tr.t), tau_s))
    theta = jnp.array([float(tr.s[k]), float(tr.u[k]), MU, *bias])
    info, _ = pushjax.mle_information(est, problem.data, theta)
    cov = np.linalg.inv(np.asarray(info))
    last = problem.window[1] - i_s

    def final_position(q):
        states = _model(est, q, problem.data.times, problem.data.times[-1])[0]
        p_F = pushjax.finger_motion(est.push, problem.data.times[last])[0]
        return pushjax.world_pose(system, states[last], p_F)[:2]

    G = np.asarray(jax.jacfwd(final_position)(theta))
    crlb_final = float(np.sqrt(np.trace(G @ cov @ G.T)))
    return score, e, float(np.sqrt(cov[1, 1])), crlb_final, float(tr.u[k]), cost


def _rms(x) -> float:
    return float(np.sqrt(np.mean(np.asarray(x, float) ** 2)))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, help="recordings (default 10; 2 with --quick)")
    p.add_argument("--out", help="output directory (default results/bench_estimate_mitpush)")
    add_quick(p, "2 recordings")
    args = p.parse_args(argv)
    if args.trials is None:
        args.trials = 2 if args.quick else 10
    out = out_dir(args, "results/bench_estimate_mitpush", "estimate_mitpush")
    print(
        f"{cpu_model()}, {jax.device_count()} device(s), {jax.devices()[0].device_kind}",
        flush=True,
    )
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(args.trials):
            score, e, crlb_u0, crlb_final, u_true, cost = trial(seed, Path(tmp))
            rows.append((score, e, crlb_u0, u_true, cost, crlb_final))
            print(
                f"trial {seed}: u0 {e.params['u0'][0]:+.3f} (true {u_true:+.3f}, CRLB "
                f"{crlb_u0:.3g}) final {score['final_position_error_cm']:.3f} cm "
                f"{score['final_yaw_error_deg']:.2f} deg (still: "
                f"{score['baseline']['final_position_error_cm']:.3f} cm) {cost:.1f} s",
                file=sys.stderr,
                flush=True,
            )
    u_err = np.array([r[1].params["u0"][0] - r[3] for r in rows])
    crlb = np.array([r[2] for r in rows])
    final = np.array([r[0]["final_position_error_cm"] for r in rows])
    yaw = np.array([r[0]["final_yaw_error_deg"] for r in rows])
    still = np.array([r[0]["baseline"]["final_position_error_cm"] for r in rows])
    still_yaw = np.array([r[0]["baseline"]["final_yaw_error_deg"] for r in rows])
    # u₀'s error as the score takes it (the true u₀ at the window's first pose sample),
    # for the estimate and the baseline alike.
    u0_score = np.array([r[0]["u0_error_cm"] for r in rows], float)
    still_u0 = np.array([r[0]["baseline"]["u0_error_cm"] for r in rows], float)
    crlb_final = np.array([r[5] for r in rows])
    ratio = np.abs(u_err) / crlb
    summary = {
        "trials": len(rows),
        "u0_rmse_cm": _rms(u_err),
        "u0_median_error_over_crlb": float(np.median(ratio)),
        "u0_within_2_crlb": int(np.sum(ratio <= 2)),
        "u0_median_crlb_cm": float(np.median(crlb)),
        "u0_score_rmse_cm": _rms(u0_score),
        "u0_rmse_still_cm": _rms(still_u0),
        "final_position_rmse_cm": _rms(final),
        "final_position_median_error_over_crlb": float(np.median(final / crlb_final)),
        "final_position_median_crlb_cm": float(np.median(crlb_final)),
        "final_position_rmse_still_cm": _rms(still),
        "final_yaw_rmse_deg": _rms(yaw),
        "final_yaw_rmse_still_deg": _rms(still_yaw),
        "median_cost_s": float(np.median([r[4] for r in rows])),
    }
    sm = summary
    lines = [
        f"trials                     {len(rows)}",
        f"u0 |error| / CRLB          median {sm['u0_median_error_over_crlb']:.2f}; within 2 "
        f"CRLB in {sm['u0_within_2_crlb']}/{len(rows)}; RMSE {sm['u0_rmse_cm']:.3g} cm, "
        f"median CRLB {sm['u0_median_crlb_cm']:.3g} cm (middle of the edge: "
        f"{sm['u0_rmse_still_cm']:.3g} cm)",
        f"final position RMSE        {sm['final_position_rmse_cm']:.3g} cm, median |error| / "
        f"CRLB {sm['final_position_median_error_over_crlb']:.2f} (median CRLB "
        f"{sm['final_position_median_crlb_cm']:.3g} cm; object does not move: "
        f"{sm['final_position_rmse_still_cm']:.3g} cm)",
        f"final yaw RMSE             {sm['final_yaw_rmse_deg']:.3g} deg "
        f"(object does not move: {sm['final_yaw_rmse_still_deg']:.3g} deg)",
        f"cost per recording         {sm['median_cost_s']:.1f} s (median, "
        "the first includes compiling)",
    ]
    goals = Targets(args.quick)
    why = "an estimate of the motion must beat 'the object does not move'"
    goals.check(
        "final position",
        sm["final_position_rmse_cm"] < sm["final_position_rmse_still_cm"],
        f"RMSE {sm['final_position_rmse_cm']:.3g} cm < {sm['final_position_rmse_still_cm']:.3g}",
        why,
    )
    goals.check(
        "final yaw",
        sm["final_yaw_rmse_deg"] < sm["final_yaw_rmse_still_deg"],
        f"RMSE {sm['final_yaw_rmse_deg']:.3g}° < {sm['final_yaw_rmse_still_deg']:.3g}°",
        why,
    )
    goals.check(
        "u0",
        sm["u0_score_rmse_cm"] < sm["u0_rmse_still_cm"],
        f"RMSE {sm['u0_score_rmse_cm']:.3g} cm < {sm['u0_rmse_still_cm']:.3g} (middle of "
        "the edge), as scored",
        "the contact must be located better than by the middle of the edge",
    )
    goals.check(
        "finite",
        np.all(np.isfinite(u_err)) and np.all(np.isfinite(crlb)) and np.all(crlb > 0),
        "u0 errors and bounds finite, bounds > 0",
        "a failed fit or a singular information matrix is a bug",
        quick=True,
    )
    lines += ["", goals.report()]
    text = "\n".join(lines)
    print(text)
    per_trial = [
        {
            "seed": k,
            "u0_true_cm": r[3],
            "u0_hat_cm": float(r[1].params["u0"][0]),
            "status": list(r[1].status),
            "u0_crlb_cm": r[2],
            "final_position_error_cm": r[0]["final_position_error_cm"],
            "final_position_crlb_cm": r[5],
            "final_position_error_still_cm": r[0]["baseline"]["final_position_error_cm"],
            "final_yaw_error_deg": r[0]["final_yaw_error_deg"],
            "final_yaw_error_still_deg": r[0]["baseline"]["final_yaw_error_deg"],
            "cost_s": r[4],
        }
        for k, r in enumerate(rows)
    ]
    doc = {"summary": summary, "trials": per_trial, "targets": goals.rows()}
    (out / "bench_estimate_mitpush.json").write_text(json.dumps(doc, indent=2, default=float))
    (out / "bench_estimate_mitpush.txt").write_text(text + "\n")
    print(f"wrote {out}/bench_estimate_mitpush.json and .txt")
    header = list(per_trial[0]) if per_trial else ["seed"]
    write_page(
        "estimate_mitpush",
        "pushjax estimate on synthetic MIT Push recordings",
        [
            ("Per recording", table(header, [list(t.values()) for t in per_trial])),
            ("Targets", table(["target", "measured", "met", "why"], goals.rows())),
            ("Report", code(text)),
        ],
        summary=f"{len(rows)} synthetic MIT Push files of the 9 cm steel square (rect1) "
        "pushed at 10 cm/s, with unknown support friction and force bias, a 14 Hz force "
        "oscillation of 20% and noise of about 5° in the force direction; each estimated "
        "by `estimate_recording` (u₀, s₀, μ, bias; Huber loss) and scored against the "
        "simulated truth, beside the Cramér–Rao bound of white noise and the baseline "
        "'the object does not move'.",
        directory=page_dir(args, out),
    )
    return goals.exit_code()


if __name__ == "__main__":
    raise SystemExit(main())
