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
(white Gaussian force noise, no oscillation), at the true parameters
(`pushjax.mle_information`); the oscillation is outside the model, so the estimator
cannot reach it. The baseline is "the object does not move".

    python benchmarks/estimate_mitpush.py --trials 10
"""

from __future__ import annotations

import argparse
import math
import platform
import sys
import tempfile
import time
from pathlib import Path

import jax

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

R = 0.475
SQUARE = [[-4.5, -4.5], [4.5, -4.5], [4.5, 4.5], [-4.5, 4.5]]
MASS, MU, MU_C = 837.4, 0.25, 0.15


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
        force_noise=noise, oscillation=(0.2, 14.0), clock_offsets=(0.003, -0.002),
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
        fit=("support_mu", "force_offset"), force_sensor=pushjax.ForceSensor(offset=bias),
        force_noise=noise, sample_rate=problem.estimator.sample_rate,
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


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=10)
    args = p.parse_args(argv)
    print(f"# {platform.processor() or platform.machine()}, {jax.device_count()} device(s), "
          f"{jax.devices()[0].device_kind}")  # fmt: skip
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
    print(f"trials                     {len(rows)}")
    ratio = np.abs(u_err) / crlb
    print(
        f"u0 |error| / CRLB          median {np.median(ratio):.2f}; within 2 CRLB in "
        f"{int(np.sum(ratio <= 2))}/{len(rows)}; RMSE {np.sqrt(np.mean(u_err**2)):.3g} cm, "
        f"median CRLB {np.median(crlb):.3g} cm"
    )
    crlb_final = np.array([r[5] for r in rows])
    print(
        f"final position RMSE        {np.sqrt(np.mean(final**2)):.3g} cm, median |error| / "
        f"CRLB {np.median(final / crlb_final):.2f} (median CRLB {np.median(crlb_final):.3g} cm; "
        f"object does not move: {np.sqrt(np.mean(still**2)):.3g} cm)"
    )
    print(
        f"final yaw RMSE             {np.sqrt(np.mean(yaw**2)):.3g} deg "
        f"(object does not move: {np.sqrt(np.mean(still_yaw**2)):.3g} deg)"
    )
    print(
        f"cost per recording         {np.median([r[4] for r in rows]):.1f} s (median, "
        "the first includes compiling)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
