"""`pushjax estimate SCENARIO.toml RECORDING...`: pose and motion from recorded pushes."""

from __future__ import annotations

import csv
import json
import math
import sys
from pathlib import Path

import numpy as np

from ._main import CLIError

__all__ = ["register"]

FORMATS = ("auto", "pushjax", "mitpush")
ROBUST = {"huber": "huber", "cauchy": "cauchy", "none": "gaussian"}
#: trajectory.csv's columns (s, cm, rad, cm/s; `*_stderr` the standard errors).
TRAJECTORY_CSV_COLUMNS = (
    "t", "x", "y", "theta", "u", "s", "omega", "vx", "vy",
    "x_stderr", "y_stderr", "theta_stderr", "u_stderr",
)  # fmt: skip
#: Windows are padded to a multiple of this many samples, so that recordings of
#: similar lengths share one compiled fit.
PAD = 50


def _finite(x):
    x = float(x)
    return x if math.isfinite(x) else None


def estimate_summary(estimate, score=None, file=None) -> dict:
    """The JSON object of one recording's estimate (`estimate.json`)."""
    params = {
        name: {"value": _finite(v), "stderr": _finite(se)}
        for name, (v, se) in estimate.params.items()
        if name not in ("u0",)
    }
    u0, u0_se = estimate.params["u0"]
    x, y, theta = (float(v) for v in estimate.final_pose)
    out = {
        "file": None if file is None else str(file),
        "edge": estimate.edge,
        "edge_probabilities": None
        if estimate.edge_probabilities is None
        else {str(k): v for k, v in estimate.edge_probabilities.items()},
        "u0": float(u0),
        "u0_stderr": _finite(u0_se),
        "params": params,
        "final_pose": {"x": x, "y": y, "theta": theta},
        "final_time": float(estimate.t[-1]),
        "loss": float(estimate.loss),
        "samples_used": estimate.samples_used,
        "force_noise": estimate.force_noise,
        "status": list(estimate.status),
        "window": {"t_start": float(estimate.t[0]), "t_end": float(estimate.t[-1])},
    }
    if score is not None:
        out["score"] = score
    return out


def write_trajectory(path, estimate) -> None:
    """Write `trajectory.csv` (`TRAJECTORY_CSV_COLUMNS`, one row per window sample)."""
    cols = np.column_stack(
        [
            estimate.t,
            estimate.pose,
            estimate.states[:, 1],
            estimate.states[:, 0],
            estimate.states[:, 2],
            estimate.velocity,
            estimate.pose_std,
            estimate.u_std,
        ]
    )
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(TRAJECTORY_CSV_COLUMNS)
        for row in cols:
            w.writerow([repr(float(v)) if math.isfinite(v) else "inf" for v in row])


def _format(path: Path, fmt: str) -> str:
    if fmt != "auto":
        return fmt
    if path.suffix.lower() == ".json":
        return "mitpush"
    if path.suffix.lower() == ".csv":
        return "pushjax"
    raise CLIError(
        f"pushjax: error: {path}: cannot tell the format from the suffix; pass --format "
        "pushjax or mitpush"
    )


def _sensor(path):
    """The `ForceSensor` of a `pushjax calibrate` result (`calibration.json`), or None."""
    if path is None:
        return None
    from .._sensing import ForceSensor

    try:
        data = json.loads(Path(path).read_text())
        return ForceSensor(
            offset=data["offset"],
            rotation=math.radians(float(data["rotation_deg"])),
            gain=data["gain"],
        )
    except OSError as e:
        raise CLIError(f"pushjax: error: --sensor: cannot read {path} ({e.strerror})") from None
    except (ValueError, KeyError, TypeError) as e:
        raise CLIError(
            f"pushjax: error: --sensor: {path} is not a calibration.json of pushjax calibrate "
            f"(offset, rotation_deg, gain): {e}"
        ) from None


def _read(path: Path, fmt: str, system, sensor):
    from .._experiments._recorded_push import csv_push_recording, mitpush_recording
    from .._sensing import read_mitpush, read_recording

    if _format(path, fmt) == "mitpush":
        if sensor is not None:
            raise CLIError(
                f"pushjax: error: --sensor: {path.name} is an MIT Push file, whose forces are "
                "already in the base frame"
            )
        return mitpush_recording(read_mitpush(path), system)
    return csv_push_recording(read_recording(path), sensor)


def _edge(value: str):
    if value == "auto":
        return "auto"
    try:
        return int(value)
    except ValueError:
        raise CLIError(f"pushjax: error: --edge: expected an edge index or 'auto', got {value!r}")


def _run(args) -> int:
    from .._experiments._recorded_push import (
        ESTIMATE_PARAMETERS,
        fit_recording,
        prepare_recording,
        score_estimate,
    )
    from .._plotting import plot_estimate
    from ._output import save_figure
    from ._scenario import load_object

    fit = tuple(name.strip() for name in args.fit.split(",") if name.strip())
    bad = [name for name in fit if name not in ESTIMATE_PARAMETERS]
    if bad:
        raise CLIError(
            f"pushjax: error: --fit: {bad[0]!r} is not one of {','.join(ESTIMATE_PARAMETERS)}"
        )
    edge = None if args.edge is None else _edge(args.edge)
    system = load_object(args.scenario)
    paths = [Path(p) for p in args.recordings]
    sensor = _sensor(args.sensor)
    recordings = [_read(path, args.format, system, sensor) for path in paths]
    options = dict(edge=edge, fit=fit, loss=ROBUST[args.robust], contact=args.contact)
    problems = [prepare_recording(system, rec, **options) for rec in recordings]
    # One compiled fit for all: windows padded to a common length.
    longest = max(p.window[1] - p.window[0] + 1 for p in problems)
    size = PAD * -(-longest // PAD)
    problems = [prepare_recording(system, rec, num_samples=size, **options) for rec in recordings]
    results = []
    for k, (path, rec, problem) in enumerate(zip(paths, recordings, problems, strict=True)):
        print(
            f"[estimate] {k + 1}/{len(paths)} {path.name}: fitting "
            f"{problem.window[1] - problem.window[0] + 1} samples"
            + (" (the first compiles the fit: a few minutes)" if k == 0 else "")
            + " ...",
            file=sys.stderr,
            flush=True,
        )
        estimate = fit_recording(problem)
        score = score_estimate(estimate, rec, system)
        summary = estimate_summary(estimate, score, path)
        results.append(summary)
        if args.out:
            out = Path(args.out) / path.stem
            out.mkdir(parents=True, exist_ok=True)
            (out / "estimate.json").write_text(json.dumps(summary, indent=2) + "\n")
            write_trajectory(out / "trajectory.csv", estimate)
            save_figure(plot_estimate(estimate, rec), out / "estimate.png")
    if args.json:
        print(json.dumps({"recordings": results}, indent=2))
    else:
        for r in results:
            line = (
                f"{Path(r['file']).name}: edge {r['edge']}, u0 = {r['u0']:.4g} "
                f"± {r['u0_stderr'] if r['u0_stderr'] is None else format(r['u0_stderr'], '.2g')}"
                f" cm, final pose x = {r['final_pose']['x']:.4g} cm, y = "
                f"{r['final_pose']['y']:.4g} cm, theta = "
                f"{math.degrees(r['final_pose']['theta']):.4g} deg; {','.join(r['status'])}"
            )
            if "score" in r:
                s = r["score"]
                line += (
                    f"; final error {s['final_position_error_cm']:.3g} cm, "
                    f"{s['final_yaw_error_deg']:.3g} deg (object-does-not-move: "
                    f"{s['baseline']['final_position_error_cm']:.3g} cm, "
                    f"{s['baseline']['final_yaw_error_deg']:.3g} deg)"
                )
            print(line)
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "estimate",
        help="estimate the object's pose and motion from recorded pushes",
        description=(
            "Fit the push of each recording by maximum likelihood: the contact u0 (and "
            "the initial contact angle), with the parameters in --fit, on the raw force "
            "readings, with the scenario's object, finger and friction (its [push] and "
            "[initial] are not needed). RECORDING is pushjax's CSV (t, finger_x, finger_y, "
            "raw_x, raw_y) or an MIT Push JSON file. Recordings share one compiled fit and "
            "are each estimated on their own. Exit code 2 on a bad scenario, recording or "
            "option."
        ),
    )
    p.add_argument("scenario", metavar="SCENARIO.toml")
    p.add_argument("recordings", nargs="+", metavar="RECORDING")
    p.add_argument(
        "--format",
        choices=FORMATS,
        default="auto",
        help="recording format (default auto: .json is MIT Push, .csv pushjax)",
    )
    p.add_argument(
        "--edge",
        metavar="K|auto",
        help="the contact edge (default the scenario's), or auto: every pushable edge",
    )
    p.add_argument(
        "--fit",
        default="u0,bias",
        metavar="u0,mu,mu_c,pressure,bias,...",
        help="unknowns besides u0 (default u0,bias); from "
        + ",".join(("u0", "s0", "mu", "mu_c", "pressure", "bias", "rotation", "gain")),
    )
    p.add_argument(
        "--robust",
        choices=tuple(ROBUST),
        default="huber",
        help="loss of the force residuals (default huber)",
    )
    p.add_argument(
        "--contact",
        choices=("frictionless", "rolling", "coulomb"),
        help="contact model (default from the scenario's friction.contact)",
    )
    p.add_argument(
        "--sensor",
        metavar="calibration.json",
        help="the force sensor of pushjax CSV recordings, as pushjax calibrate wrote it "
        "(default: raw readings are the force on the finger)",
    )
    p.add_argument("--out", metavar="DIR", help="write DIR/<recording>/estimate.json, ...")
    p.add_argument("--json", action="store_true", help="print the results as JSON on stdout")
    p.set_defaults(run=_run)
