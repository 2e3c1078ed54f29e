"""`pushjax demo --out DIR`: the paper's push, simulated in all three contact models."""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

__all__ = ["register"]


def _run(args) -> int:
    from .._model import PAPER_HEPTAGON, Push, PushSystem, initial_state
    from .._plotting import plot_push
    from .._simulation import simulate
    from ._output import save_figure
    from ._simulate import summarise, write_trajectory_csv

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    push = Push([0.0, 5.0], [[0.5, 0.0, 10.0]])
    results = {}
    for name, mu_c in [("frictionless", 0.0), ("rolling", math.inf), ("sliding", 0.3)]:
        system = PushSystem(
            PAPER_HEPTAGON, edge=0, finger_radius=1.0, support_mu=0.3, contact_mu=mu_c
        )
        x0 = initial_state(system, push, contact=args.contact, normal_angle=math.pi / 2)
        start = time.perf_counter()
        print(f"[demo] simulating {name} contact ...", file=sys.stderr, flush=True)
        traj = simulate(system, push, x0, args.duration)
        elapsed = time.perf_counter() - start
        summary = summarise(traj) | {"contact_mu": mu_c, "wall_s": elapsed}
        results[name] = summary
        with open(out / f"demo_{name}.csv", "w", newline="") as f:
            write_trajectory_csv(traj, f)
        title = f"{name} contact: {summary['outcome']} at t = {summary['end_time']:.3g} s"
        save_figure(plot_push(system, push, traj, title=title), out / f"demo_{name}.png")
        print(
            f"[demo] {name:12s} {summary['outcome']:10s} end t = {summary['end_time']:.3f} s  "
            f"switches = {summary['num_switches']}  ({elapsed:.1f} s wall)",
            flush=True,
        )
    (out / "demo.json").write_text(json.dumps(results, indent=2, default=str))
    print(f"[demo] wrote {out}/demo_*.csv, demo_*.png, demo.json", flush=True)
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "demo",
        help="simulate the paper's push (frictionless, rolling, sliding) and plot it",
        description="A disk of radius 1 cm pushes a 7-gon at 5 cm/s north with 10 cm/s² "
        "for 0.5 s, support friction 0.3. Writes CSV, PNG and a JSON summary.",
    )
    p.add_argument("--out", default="results/demo", help="output folder (default results/demo)")
    p.add_argument("--contact", type=float, default=0.7, help="initial contact u0 (cm)")
    p.add_argument("--duration", type=float, default=1.5, help="seconds (default 1.5)")
    p.set_defaults(run=_run)
