"""`pushjax simulate SCENARIO.toml --out traj.csv`: one push, written as CSV."""

from __future__ import annotations

import csv
import io
import json
import sys
from typing import TYPE_CHECKING

import numpy as np

from ._main import CLIError

if TYPE_CHECKING:
    from .._simulation import Trajectory

__all__ = ["register", "summarise", "write_trajectory_csv"]


def trajectory_rows(traj: Trajectory) -> list[list]:
    """Valid rows of a single trajectory: `TRAJECTORY_COLUMNS` then `outcome`."""
    from .._simulation import TRAJECTORY_COLUMNS, Outcome

    cols = {k: np.asarray(v) for k, v in traj.columns().items()}
    valid = np.asarray(traj.valid)
    outcome = Outcome(int(traj.outcome)).label
    rows = []
    for i in np.flatnonzero(valid):
        row = [float(cols[k][i]) for k in TRAJECTORY_COLUMNS[:-1]]
        rows.append(row + [int(cols["mode"][i]), outcome])
    return rows


def write_trajectory_csv(traj: Trajectory, file) -> int:
    """Write the CSV (header, then one row per valid sample); returns the row count."""
    from .._simulation import TRAJECTORY_COLUMNS

    writer = csv.writer(file, lineterminator="\n")
    writer.writerow([*TRAJECTORY_COLUMNS, "outcome"])
    rows = trajectory_rows(traj)
    for row in rows:
        writer.writerow([f"{x:.12g}" if isinstance(x, float) else x for x in row])
    return len(rows)


def summarise(traj: Trajectory) -> dict:
    """A JSON-ready summary of one simulated push."""
    from .._simulation import Outcome

    final = np.asarray(traj.final_state)
    return {
        "outcome": Outcome(int(traj.outcome)).label,
        "end_time": float(traj.end_time),
        "num_switches": int(traj.num_switches),
        "final_state": dict(zip(("s", "u", "omega", "v_T"), map(float, final), strict=True)),
        "samples": int(np.sum(np.asarray(traj.valid))),
    }


def _run(args) -> int:
    from .._simulation import simulate
    from ._scenario import load_scenario

    scenario = load_scenario(args.scenario)
    if args.samples < 2:
        raise CLIError(f"--samples: must be >= 2, got {args.samples}")
    traj = simulate(
        scenario.system,
        scenario.push,
        scenario.state0,
        scenario.duration,
        num_samples=args.samples,
    )
    if args.out and args.out != "-":
        with open(args.out, "w", newline="") as f:
            write_trajectory_csv(traj, f)
    elif not args.json:
        buf = io.StringIO()
        write_trajectory_csv(traj, buf)
        sys.stdout.write(buf.getvalue())
    summary = summarise(traj)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(
            f"pushjax simulate: {summary['outcome']} at t = {summary['end_time']:.4g} s, "
            f"{summary['num_switches']} mode switches, {summary['samples']} rows"
            + (f" -> {args.out}" if args.out and args.out != "-" else ""),
            file=sys.stderr,
        )
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "simulate",
        help="simulate one push from a scenario file and write its trajectory as CSV",
        description=(
            "Simulate the push in SCENARIO.toml and write the trajectory as CSV with "
            "columns t, s, u, omega, v_T, x, y, theta, f_n, f_t, mode, outcome "
            "(cm, s, rad, dyn). Exit code 2 on a bad scenario."
        ),
    )
    p.add_argument("scenario", metavar="SCENARIO.toml")
    p.add_argument("--out", metavar="FILE.csv", help="CSV output file (default: stdout)")
    p.add_argument("--samples", type=int, default=301, help="number of samples (default 301)")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    p.set_defaults(run=_run)
