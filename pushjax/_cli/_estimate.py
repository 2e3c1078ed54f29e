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
#: Windows are padded up to a multiple of this many samples: recordings whose windows
#: fall in the same bucket of `PAD` share one compiled fit, and a window is padded by
#: fewer than `PAD` samples (the padded samples are masked out of the fit).
PAD = 50


def _finite(x):
    x = float(x)
    return x if math.isfinite(x) else None


def estimate_summary(estimate, score=None, file=None, repairs=None) -> dict:
    """The JSON object of one recording's estimate (`estimate.json`).

    **Arguments:** `estimate` (a `PushEstimate`), `score` (its `score_estimate` block,
    or None where the recording has no true pose), `file` (the recording's path), and
    `repairs` (the reader's `pushjax.MITPushRepairs`, or None for a format without
    them).

    **Returns** the dict: the edge and its probabilities, u0 and every fitted parameter
    with their standard errors, the final pose, the loss, the samples used, the force
    noise, `status` (its labels) and `status_messages` (one sentence per flag),
    `stderr_inflation` and `residual_tau` (the standard errors' widening for the
    residuals' correlation), `alternatives` (other contacts the data cannot rule out:
    `u0`, `delta_cost`), `pressure_shift` (the unfitted support pressure's share of
    the standard errors: `PushEstimate.pressure_shift`, or null), the window, and
    `score` and `repairs` when given (`repairs_summary`).
    """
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
        "force_vibration": estimate.force_vibration,
        "status": list(estimate.status),
        "window": {"t_start": float(estimate.t[0]), "t_end": float(estimate.t[-1])},
    }
    out["status_messages"] = list(estimate.status_messages)
    out["stderr_inflation"] = float(estimate.stderr_inflation)
    out["residual_tau"] = float(estimate.residual_tau)
    out["alternatives"] = [{"u0": u, "delta_cost": d} for u, d in estimate.alternatives]
    shift = estimate.pressure_shift
    out["pressure_shift"] = None if shift is None else {
        "std": shift["std"],
        "delta": shift["delta"],
        "params": {name: _finite(d) for name, d in shift["params"].items()},
        "final_pose": dict(zip(("x", "y", "theta"), map(_finite, shift["final_pose"]))),
    }
    if score is not None:
        out["score"] = score
    if repairs is not None:
        out["repairs"] = repairs_summary(repairs)
    return out


def repairs_summary(repairs) -> dict:
    """The JSON of an MIT file's time-stamp repairs (`pushjax.MITPushRepairs`): per
    stream, the rows put back in order and by how much at most (s), the duplicates
    merged and the rows with a repeated stamp averaged."""
    return {
        key: {
            "rows_out_of_order": int(r.reordered),
            "largest_step_back_s": float(r.max_step_back),
            "duplicate_rows_merged": int(r.duplicates),
            "repeated_stamps_averaged": int(r.averaged),
        }
        for key, r in repairs._asdict().items()
    }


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
    """The recording at `path` as a `PushRecording`, and the MIT reader's repairs (None
    for a pushjax CSV)."""
    from .._experiments._recorded_push import csv_push_recording, mitpush_recording
    from .._sensing import read_mitpush, read_recording

    if _format(path, fmt) == "mitpush":
        if sensor is not None:
            raise CLIError(
                f"pushjax: error: --sensor: {path.name} is an MIT Push file, whose forces are "
                "already in the base frame"
            )
        push = read_mitpush(path)
        return mitpush_recording(push, system), push.repairs
    return csv_push_recording(read_recording(path), sensor), None


def _edge(value: str):
    if value == "auto":
        return "auto"
    try:
        return int(value)
    except ValueError:
        raise CLIError(f"pushjax: error: --edge: expected an edge index or 'auto', got {value!r}")


def _padded(window) -> int:
    """The fit's sample count for a window `(i_s, i_e)`: its length rounded up to `PAD`."""
    return PAD * -(-(window[1] - window[0] + 1) // PAD)


def _status_warning(name: str, summary: dict) -> str | None:
    """The stderr warning of a recording whose status is not `["ok"]`, or None."""
    if summary["status"] == ["ok"]:
        return None
    messages = summary.get("status_messages") or []
    return f"[estimate] warning: {name}: {', '.join(summary['status'])}" + (
        f": {'; '.join(messages)}" if messages else ""
    )


def _result_line(r: dict) -> str:
    """The printed line of one recording's summary."""
    se = r["u0_stderr"]
    line = (
        f"{Path(r['file']).name}: edge {r['edge']}, u0 = {r['u0']:.4g} "
        f"± {se if se is None else format(se, '.2g')} cm, final pose x = "
        f"{r['final_pose']['x']:.4g} cm, y = {r['final_pose']['y']:.4g} cm, theta = "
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
    return line


def _fit_program(problem):
    """What decides whether two problems run the same compiled fit: the estimator's tree
    structure (its static settings: the fitted names, the sample rate, ...) and the
    shapes of its arrays and of the data."""
    import jax

    leaves, treedef = jax.tree_util.tree_flatten((problem.estimator, problem.data))
    return treedef, tuple(np.shape(x) for x in leaves)


def _estimate_one(path: Path, k: int, args, system, sensor, options, seen: dict, out):
    """Read, prepare, fit, score and write one recording; returns its summary (the
    recording, the problem and the estimate are dropped on return).

    `seen` holds the last fit's program (`"program"`, `_fit_program`). JAX keeps every
    program it compiled for as long as the process runs, and a fit's program takes
    hundreds of MB; a recording whose fit differs from the last one's in a static
    setting (another sample rate, a window in another bucket of `PAD`)
    compiles its own. So JAX's in-memory caches are emptied before such a fit: memory
    holds the programs of one recording, and recordings in a row that share a program
    keep sharing it (a program dropped comes back from the persistent compilation cache
    when it is used again).
    """
    import jax

    from .._experiments._recorded_push import fit_recording, prepare_recording, score_estimate
    from .._plotting import plot_estimate
    from ._output import save_figure

    rec, repairs = _read(path, args.format, system, sensor)
    for text in () if repairs is None else repairs.describe():
        print(f"[estimate] {path.name}: {text}", file=sys.stderr, flush=True)
    # The window first (prepare_recording is cheap next to the fit), then the data
    # padded to its bucket.
    window = prepare_recording(system, rec, **options).window
    size = _padded(window)
    problem = prepare_recording(system, rec, num_samples=size, **options)
    program = _fit_program(problem)
    if seen.get("program") not in (None, program):
        jax.clear_caches()
    new = program != seen.get("program")
    seen["program"] = program
    print(
        f"[estimate] {k + 1}/{len(args.recordings)} {path.name}: fitting "
        f"{window[1] - window[0] + 1} samples (padded to {size})"
        + ("; compiling the fit (a minute or more; less from the compile cache)" if new else "")
        + " ...",
        file=sys.stderr,
        flush=True,
    )
    estimate = fit_recording(problem)
    del problem
    score = score_estimate(estimate, rec, system)
    summary = estimate_summary(estimate, score, path, repairs=repairs)
    if out is not None:
        folder = out / path.stem
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "estimate.json").write_text(json.dumps(summary, indent=2) + "\n")
        write_trajectory(folder / "trajectory.csv", estimate)
        save_figure(plot_estimate(estimate, rec), folder / "estimate.png")
    return summary


def _run(args) -> int:
    """`pushjax estimate`: one recording at a time, read, fitted, written and then
    printed, so that memory holds one recording and the summaries of the others."""
    from .._experiments._recorded_push import ESTIMATE_PARAMETERS
    from ._output import writable_directory
    from ._scenario import load_object

    fit = tuple(name.strip() for name in args.fit.split(",") if name.strip())
    bad = [name for name in fit if name not in ESTIMATE_PARAMETERS]
    if bad:
        raise CLIError(
            f"pushjax: error: --fit: {bad[0]!r} is not one of {','.join(ESTIMATE_PARAMETERS)}"
        )
    edge = None if args.edge is None else _edge(args.edge)
    out = None if args.out is None else writable_directory(args.out, "--out")
    system = load_object(args.scenario)
    sensor = _sensor(args.sensor)
    options = dict(edge=edge, fit=fit, loss=ROBUST[args.robust], contact=args.contact)
    if args.pressure_std is not None:
        if not 0.0 <= args.pressure_std <= 1.0:
            raise CLIError(
                f"pushjax: error: --pressure-std: must be in [0, 1], got {args.pressure_std:g}"
            )
        options["pressure_std"] = args.pressure_std
    results, seen = [], {}
    for k, path in enumerate(Path(p) for p in args.recordings):
        summary = _estimate_one(path, k, args, system, sensor, options, seen, out)
        results.append(summary)
        warning = _status_warning(path.name, summary)
        if warning is not None:
            print(warning, file=sys.stderr, flush=True)
        if not args.json:
            print(_result_line(summary), flush=True)
    if args.json:
        print(json.dumps({"recordings": results}, indent=2))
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
            "raw_x, raw_y) or an MIT Push JSON file (out-of-order motion-capture stamps put "
            "in order, as stderr reports). Recordings are estimated one after another, each "
            "on its own; those whose windows round up to the same multiple of 50 samples "
            "share one compiled fit. Exit code 2 on a bad scenario, recording or option, "
            "--out not writable included (checked first)."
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
        default="u0,mu,bias",
        metavar="u0,mu,mu_c,pressure,bias,...",
        help="unknowns besides u0 (default u0,mu,bias: the scenario's friction values are "
        "guesses); from "
        + ",".join(("u0", "s0", "mu", "mu_c", "pressure", "bias", "rotation", "gain")),
    )
    p.add_argument(
        "--pressure-std",
        type=float,
        metavar="SIGMA",
        help="the standard deviation of the scenario's support pressure (friction.pressure) "
        "where --fit leaves it out: the fit is repeated with the pressure moved by SIGMA "
        "and the shift is added to every standard error (default 1/sqrt(12) = 0.289: "
        "anywhere in [0, 1]; 0: the pressure is known)",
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
    p.add_argument(
        "--out",
        metavar="DIR",
        help="write DIR/<recording>/estimate.json, trajectory.csv and estimate.png (DIR is "
        "created and checked before anything is read)",
    )
    p.add_argument("--json", action="store_true", help="print the results as JSON on stdout")
    p.set_defaults(run=_run)
