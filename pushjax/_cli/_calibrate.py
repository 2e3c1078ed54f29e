"""`pushjax calibrate SCENARIO.toml REC.csv ...`: force-sensor calibration from pushes."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

from ._main import CLIError

__all__ = ["register"]


def calibration_summary(result, sources=()) -> dict:
    """A JSON-ready summary of a `CalibrationResult` (degrees for the rotation)."""

    def listed(x):
        return None if x is None else [float(v) for v in np.atleast_1d(x)]

    se = result.stderr
    return {
        "offset": listed(result.sensor.offset),
        "rotation_deg": math.degrees(float(result.sensor.rotation)),
        "gain": listed(result.sensor.gain),
        "stderr": {
            "offset": listed(se["offset"]),
            "rotation_deg": None if se["rotation"] is None else math.degrees(se["rotation"]),
            "gain": listed(se["gain"]),
            "contacts": listed(se["contacts"]),
        },
        "contacts": listed(result.contacts),
        "loss": result.loss,
        "initial_loss": result.initial_loss,
        "noise": result.noise,
        "iterations": result.iterations,
        "evaluations": result.evaluations,
        "converged": result.converged,
        "fit": list(result.fit),
        "outcomes": list(result.outcomes),
        "recordings": [str(s) for s in sources],
    }


def _run(args) -> int:
    from .._calibration import CALIBRATION_PARAMETERS, calibrate
    from .._plotting import plot_calibration_residuals
    from .._sensing import read_recording
    from ._output import save_figure
    from ._scenario import load_scenario

    fit = tuple(name.strip() for name in args.fit.split(",") if name.strip())
    bad = [name for name in fit if name not in CALIBRATION_PARAMETERS]
    if bad or not fit:
        raise CLIError(
            f"pushjax: error: --fit: expected a comma-separated subset of "
            f"{','.join(CALIBRATION_PARAMETERS)}, got {args.fit!r}"
        )
    if args.max_iterations < 1:
        raise CLIError(f"pushjax: error: --max-iterations: must be >= 1, got {args.max_iterations}")
    if args.grid < 1:
        raise CLIError(f"pushjax: error: --grid: must be >= 1, got {args.grid}")
    scenario = load_scenario(args.scenario)
    recordings = [read_recording(path) for path in args.recordings]
    state0 = np.asarray(scenario.state0)
    normal_angle = float(state0[0]) / float(scenario.system.finger_radius)
    print(
        f"[calibrate] {len(recordings)} recording(s), fitting {', '.join(fit)} ...",
        file=sys.stderr,
        flush=True,
    )
    result = calibrate(
        scenario.system,
        recordings,
        normal_angle=normal_angle,
        omega=float(state0[2]),
        fit=fit,
        grid=args.grid,
        max_iterations=args.max_iterations,
    )
    summary = calibration_summary(result, args.recordings)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "calibration.json").write_text(json.dumps(summary, indent=2) + "\n")
        save_figure(plot_calibration_residuals(result, recordings), out / "residuals.png")
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        se = summary["stderr"]
        lines = [
            f"offset       = [{summary['offset'][0]:.6g}, {summary['offset'][1]:.6g}] dyn"
            + (f"  ± [{se['offset'][0]:.2g}, {se['offset'][1]:.2g}]" if se["offset"] else ""),
            f"rotation     = {summary['rotation_deg']:.6g} deg"
            + (f"  ± {se['rotation_deg']:.2g}" if se["rotation_deg"] is not None else ""),
            f"gain         = [{summary['gain'][0]:.6g}, {summary['gain'][1]:.6g}]"
            + (f"  ± [{se['gain'][0]:.2g}, {se['gain'][1]:.2g}]" if se["gain"] else ""),
            "contacts u0  = " + ", ".join(f"{u:.4g}" for u in summary["contacts"]) + " cm",
            f"loss         = {summary['loss']:.6g} dyn² (from {summary['initial_loss']:.6g}), "
            f"noise {summary['noise']:.4g} dyn, {summary['iterations']} iterations"
            + ("" if summary["converged"] else " (iteration limit, not converged)"),
        ]
        print("\n".join(lines))
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "calibrate",
        help="estimate the force sensor's offset, rotation and gain from recorded pushes",
        description=(
            "Fit the force-sensor offset, rotation (and optionally gains) shared by the "
            "recordings, and each recording's initial contact, by output error through "
            "the differentiable simulation. SCENARIO.toml gives the object (with its "
            "mass), the friction, the finger radius and [initial] normal_angle; each "
            "REC.csv has columns t, finger_x, finger_y, raw_x, raw_y (s, cm, dyn), and "
            "its push is read off the finger positions. Exit code 2 on a bad scenario "
            "or recording."
        ),
    )
    p.add_argument("scenario", metavar="SCENARIO.toml")
    p.add_argument("recordings", nargs="+", metavar="REC.csv")
    p.add_argument(
        "--fit",
        default="offset,rotation",
        metavar="offset,rotation[,gain]",
        help="parameters to estimate (default offset,rotation)",
    )
    p.add_argument("--out", metavar="DIR", help="write calibration.json and residuals.png")
    p.add_argument("--json", action="store_true", help="print the result as JSON on stdout")
    p.add_argument("--grid", type=int, default=5, help="initial contacts tried per recording")
    p.add_argument("--max-iterations", type=int, default=40, help="optimiser updates (40)")
    p.set_defaults(run=_run)
