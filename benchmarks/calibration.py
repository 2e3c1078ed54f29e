"""Force-sensor calibration from pushes: the issue's target case, measured once.

Target (issue 5): from 20 pushes of 1.5 s at 2000 Hz, with noise giving about 0.5° of
angle scatter and offsets giving about 1-3° of bias, recover the rotation δ within
0.1° and the offset b within 5% of its size.

Scene: the paper-like 7-gon pushed on edge 0 by a 1 cm finger, support friction
μ = 0.3, mass 100 g, frictionless finger contact (so the force direction is exactly the
contact angle, as the paper's sensor assumes). Each push (seeded) starts with the
contact normal north, the finger at 4-6 cm/s within ±20° of north, half of them with an
extra 0.2-0.5 s of up to 4 cm/s² acceleration, u₀ uniform on (-2.5, 2.5) cm; a push
that would lose contact within 1.5 s is redrawn. True sensor: b = (-500, 300) dyn,
δ = 1°, unit gains; bridge noise σ = 0.5° × the median force, so the angle scatter
is about 0.5°. Recordings are written to CSV and read back, as a user's would be.

Rows:

- `pushjax`: `pushjax.calibrate` (u₀ unknown, from the 5-point grid; offset and
  rotation fitted), with its Gauss-Newton standard errors;
- `oracle`: the same sensor fit with the true noise-free forces known (so u₀ known),
  by `scipy.optimize.least_squares`, the best any method could do on this noise.

Run `python benchmarks/calibration.py` (the target case; about 10 min on 2 CPU cores)
or `--quick` (2 pushes of 0.5 s at 400 Hz: the same code, no statistical target asserted).
The table is printed and written to `--out` (a file, default
`results/calibration_benchmark.txt`, and `.json` beside it; a directory gets
`calibration_benchmark.txt` inside; a quick run without `--out` writes to a temporary
directory), and, in a full run, as a page of the documentation site,
`docs/results/calibration.md` (a quick run writes the page beside its output).

Targets (a full run exits 1 when it misses one): issue 5's, |δ̂ - δ| < 0.1° and
|b̂ - b| < 5% of |b|; and the Gauss-Newton fit converged.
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
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from scipy.optimize import least_squares  # noqa: E402

import pushjax  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _quick import Targets, add_quick, out_file  # noqa: E402
from _results_page import table, write_page  # noqa: E402

HEPTAGON = [[0.0, 0.0], [6.0, 0.0], [7.0, 2.5], [5.5, 5.0], [2.5, 5.5], [-0.5, 4.0], [-1.0, 1.5]]
TRUE_OFFSET = np.array([-500.0, 300.0])
TRUE_ROTATION_DEG = 1.0
ANGLE_SCATTER_DEG = 0.5

_angles = jax.jit(jax.vmap(pushjax.contact_angle, in_axes=(None, 0, 0)))
_forces = jax.jit(jax.vmap(pushjax.sensor_force, in_axes=(None, 0)))


def _draw_push(rng, duration):
    """A random push; segment times scale with `duration` (1.5 s in the target case)."""
    speed = rng.uniform(4.0, 6.0)
    heading = math.radians(rng.uniform(-20.0, 20.0))
    velocity = [speed * math.sin(heading), speed * math.cos(heading)]
    scale = duration / 1.5
    segments = [[scale * rng.uniform(0.1, 0.3), 0.0, 0.0]]
    if rng.uniform() < 0.5:
        a = rng.uniform(1.0, 4.0)
        turn = math.radians(rng.uniform(-30.0, 30.0))
        segments.append([scale * rng.uniform(0.2, 0.5), a * math.sin(turn), a * math.cos(turn)])
    return pushjax.Push(velocity, segments), float(rng.uniform(-2.5, 2.5))


def _make_recordings(system, count, duration, rate, seed, folder):
    """Clean and noisy recordings; the noisy ones are written to CSV and read back."""
    rng = np.random.default_rng(seed)
    sensor = pushjax.ForceSensor(TRUE_OFFSET, math.radians(TRUE_ROTATION_DEG))
    clean, contacts, redrawn = [], [], 0
    while len(clean) < count:
        push, u0 = _draw_push(rng, duration)
        x0 = pushjax.initial_state(system, push, u0, math.pi / 2)
        try:
            rec = pushjax.synthetic_recording(
                system, push, x0, duration, sensor, 0.0, jax.random.key(0), rate=rate
            )
        except ValueError:  # the push loses contact: draw another
            redrawn += 1
            continue
        clean.append(rec)
        contacts.append(u0)
    true_forces = [np.asarray(_forces(sensor, jnp.asarray(r.raw))) for r in clean]
    median_force = float(np.median(np.linalg.norm(np.concatenate(true_forces), axis=1)))
    noise = math.radians(ANGLE_SCATTER_DEG) * median_force
    paths = []
    for k, rec in enumerate(clean):
        raw = rec.raw + noise * rng.standard_normal(rec.raw.shape)
        path = Path(folder) / f"push{k:02d}.csv"
        pushjax.write_recording(path, pushjax.Recording(rec.t, rec.finger, raw))
        paths.append(path)
    noisy = [pushjax.read_recording(p) for p in paths]
    return clean, noisy, np.array(contacts), true_forces, noise, redrawn


def _angle_stats(clean, noisy, true_forces):
    """Angle scatter from noise and bias from the (uncorrected) sensor, in degrees."""
    true_sensor = pushjax.ForceSensor(TRUE_OFFSET, math.radians(TRUE_ROTATION_DEG))
    scatter, bias = [], []
    for c, n, f in zip(clean, noisy, true_forces, strict=True):
        truth = np.arctan2(-f[:, 1], -f[:, 0])
        ref = jnp.asarray(truth)
        read_true = np.asarray(_angles(true_sensor, jnp.asarray(n.raw), ref))
        read_naive = np.asarray(_angles(pushjax.ForceSensor(), jnp.asarray(c.raw), ref))
        scatter.append(read_true - truth)
        bias.append(read_naive - truth)
    scatter, bias = np.degrees(np.concatenate(scatter)), np.degrees(np.concatenate(bias))
    return float(scatter.std()), float(np.abs(bias).min()), float(np.abs(bias).max())


def _oracle(noisy, true_forces):
    """Least-squares (b, δ) with the true forces known (u₀ known), SciPy."""

    def residuals(x):
        b, d = x[:2], x[2]
        c, s = math.cos(d), math.sin(d)
        rot_t = np.array([[c, s], [-s, c]])  # R(δ)ᵀ
        return np.concatenate(
            [(f @ rot_t.T + b - n.raw).ravel() for n, f in zip(noisy, true_forces, strict=True)]
        )

    fit = least_squares(residuals, np.zeros(3), method="lm", xtol=1e-14, ftol=1e-14)
    jac = fit.jac
    sigma2 = float(fit.fun @ fit.fun) / (fit.fun.size - 3)
    se = np.sqrt(np.diag(sigma2 * np.linalg.inv(jac.T @ jac)))
    return fit.x[:2], fit.x[2], se[:2], se[2]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_quick(parser, "2 pushes of 0.5 s at 400 Hz")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--out", help="report file (default results/calibration_benchmark.txt) or directory"
    )
    args = parser.parse_args(argv)
    out = out_file(args, "results/calibration_benchmark.txt", "calibration_benchmark.txt")
    count, duration, rate = (2, 0.5, 400.0) if args.quick else (20, 1.5, 2000.0)
    system = pushjax.PushSystem(HEPTAGON, 0, finger_radius=1.0, support_mu=0.3, contact_mu=0.0)

    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as folder:
        clean, noisy, contacts, true_forces, noise, redrawn = _make_recordings(
            system, count, duration, rate, args.seed, folder
        )
    t_record = time.perf_counter() - start
    scatter, bias_lo, bias_hi = _angle_stats(clean, noisy, true_forces)
    print(
        f"[calibration] {count} pushes x {noisy[0].num_samples} samples ({duration} s at "
        f"{rate:g} Hz), {redrawn} redrawn, recorded in {t_record:.0f} s (incl. compile); "
        f"noise {noise:.1f} dyn -> angle scatter {scatter:.3f} deg; uncorrected sensor "
        f"bias {bias_lo:.2f}-{bias_hi:.2f} deg",
        file=sys.stderr,
        flush=True,
    )

    start = time.perf_counter()
    result = pushjax.calibrate(system, noisy, normal_angle=math.pi / 2)
    t_cal = time.perf_counter() - start
    b_or, d_or, b_or_se, d_or_se = _oracle(noisy, true_forces)

    b_size = float(np.linalg.norm(TRUE_OFFSET))
    rows = []
    for name, b, d, b_se, d_se in [
        (
            "pushjax",
            np.asarray(result.sensor.offset),
            float(result.sensor.rotation),
            result.stderr["offset"],
            result.stderr["rotation"],
        ),
        ("oracle", b_or, d_or, b_or_se, d_or_se),
    ]:
        b_err = float(np.linalg.norm(b - TRUE_OFFSET))
        rows.append(
            {
                "method": name,
                "offset": [float(x) for x in b],
                "offset_stderr": [float(x) for x in b_se],
                "offset_error": b_err,
                "offset_error_pct": 100 * b_err / b_size,
                "rotation_deg": math.degrees(d),
                "rotation_stderr_deg": math.degrees(d_se),
                "rotation_error_deg": math.degrees(d) - TRUE_ROTATION_DEG,
            }
        )
    u_err = result.contacts - contacts
    report = {
        "case": {"pushes": count, "duration_s": duration, "rate_hz": rate, "seed": args.seed},
        "truth": {"offset": TRUE_OFFSET.tolist(), "rotation_deg": TRUE_ROTATION_DEG},
        "noise_dyn": noise,
        "angle_scatter_deg": scatter,
        "uncorrected_bias_deg": [bias_lo, bias_hi],
        "rows": rows,
        "contacts_max_error_cm": float(np.abs(u_err).max()),
        "contacts_max_error_stderrs": float(np.abs(u_err / result.stderr["contacts"]).max()),
        "noise_estimate_dyn": result.noise,
        "iterations": result.iterations,
        "evaluations": result.evaluations,
        "converged": result.converged,
        "calibrate_wall_s": t_cal,
        "record_wall_s": t_record,
        "backend": jax.default_backend(),
    }
    met = abs(rows[0]["rotation_error_deg"]) < 0.1 and rows[0]["offset_error_pct"] < 5
    report["target_met"] = met
    goals = Targets(args.quick)
    goals.check(
        "rotation",
        abs(rows[0]["rotation_error_deg"]) < 0.1,
        f"|δ err| = {abs(rows[0]['rotation_error_deg']):.4f}°",
        "issue 5: δ within 0.1° from 20 pushes of 1.5 s at 0.5° scatter",
    )
    goals.check(
        "offset",
        rows[0]["offset_error_pct"] < 5,
        f"|b err| = {rows[0]['offset_error_pct']:.3f}% of |b|",
        "issue 5: b within 5% of its size",
    )
    goals.check(
        "converged",
        result.converged,
        f"converged {result.converged} after {result.iterations} iterations",
        "the Gauss-Newton fit must stop on its tolerance, not on max_iterations",
    )
    report["targets"] = goals.rows()
    lines = [
        f"calibration benchmark: {count} pushes of {duration} s at {rate:g} Hz "
        f"(backend {jax.default_backend()})",
        f"truth: b = ({TRUE_OFFSET[0]:g}, {TRUE_OFFSET[1]:g}) dyn, δ = {TRUE_ROTATION_DEG}°; "
        f"noise {noise:.1f} dyn = {scatter:.3f}° angle scatter; uncorrected bias "
        f"{bias_lo:.2f}-{bias_hi:.2f}°",
        "",
        f"{'method':8s} {'b_x':>9s} {'b_y':>9s} {'|b err|':>8s} {'% of |b|':>8s} "
        f"{'δ (deg)':>9s} {'δ err':>8s} {'δ s.e.':>7s}",
    ]
    for r in rows:
        lines.append(
            f"{r['method']:8s} {r['offset'][0]:9.2f} {r['offset'][1]:9.2f} "
            f"{r['offset_error']:8.2f} {r['offset_error_pct']:8.3f} {r['rotation_deg']:9.4f} "
            f"{r['rotation_error_deg']:+8.4f} {r['rotation_stderr_deg']:7.4f}"
        )
    lines += [
        "",
        f"target: |δ err| < 0.1° and |b err| < 5% of |b|: {'MET' if met else 'NOT MET'}",
        f"u0: max error {report['contacts_max_error_cm']:.2e} cm "
        f"({report['contacts_max_error_stderrs']:.1f} s.e.); noise estimate "
        f"{result.noise:.1f} dyn; {result.iterations} iterations, {result.evaluations} "
        f"evaluations, converged {result.converged}",
        f"wall: record {t_record:.0f} s, calibrate {t_cal:.0f} s",
    ]
    lines += ["", goals.report()]
    text = "\n".join(lines)
    print(text)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text + "\n")
    out.with_suffix(".json").write_text(json.dumps(report, indent=2) + "\n")
    _write_results_page(report, out.parent if args.quick else None)
    return goals.exit_code()


def _write_results_page(report, directory=None):
    case = report["case"]
    rows = [
        [
            r["method"],
            r["offset"][0],
            r["offset"][1],
            r["offset_error"],
            r["offset_error_pct"],
            r["rotation_deg"],
            r["rotation_error_deg"],
            r["rotation_stderr_deg"],
        ]
        for r in report["rows"]
    ]
    header = [
        "method",
        "b_x",
        "b_y",
        "|b err| (dyn)",
        "% of |b|",
        "δ (°)",
        "δ err (°)",
        "δ s.e. (°)",
    ]
    truth = report["truth"]
    summary = (
        f"{case['pushes']} pushes of {case['duration_s']} s at {case['rate_hz']:g} Hz "
        f"(seed {case['seed']}); true b = ({truth['offset'][0]:g}, {truth['offset'][1]:g}) "
        f"dyn, δ = {truth['rotation_deg']}°; bridge noise {report['noise_dyn']:.1f} dyn, "
        f"{report['angle_scatter_deg']:.3f}° of angle scatter; the uncorrected sensor is off "
        f"by {report['uncorrected_bias_deg'][0]:.2f}–{report['uncorrected_bias_deg'][1]:.2f}°. "
        "`pushjax` estimates u₀ too; `oracle` knows the true forces (SciPy least squares)."
    )
    details = [
        [
            "target (|δ err| < 0.1°, |b err| < 5% of |b|)",
            "met" if report["target_met"] else "NOT met",
        ],
        ["largest u₀ error (cm)", report["contacts_max_error_cm"]],
        ["largest u₀ error (standard errors)", report["contacts_max_error_stderrs"]],
        ["noise estimate σ̂ (dyn)", report["noise_estimate_dyn"]],
        ["iterations, evaluations", f"{report['iterations']}, {report['evaluations']}"],
        ["converged", report["converged"]],
        ["wall: record, including compilation (s)", report["record_wall_s"]],
        ["wall: calibrate (s)", report["calibrate_wall_s"]],
    ]
    write_page(
        "calibration",
        "Force-sensor calibration from pushes",
        [
            ("Estimates", table(header, rows)),
            ("Details", table(["measure", "value"], details)),
            ("Targets", table(["target", "measured", "met", "why"], report["targets"])),
        ],
        summary=summary,
        directory=directory,
    )


if __name__ == "__main__":
    sys.exit(main())
