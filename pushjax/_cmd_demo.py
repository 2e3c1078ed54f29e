"""`pushjax demo --out DIR`: the paper's push, simulated in all three contact models."""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

__all__ = ["register", "PAPER_HEPTAGON"]

#: A 7-gon in the spirit of the paper's Figure 1 (the paper does not give its
#: polygon). Edge 0 is 6 cm long, so the paper's 4.5 cm initial errors fit on it.
PAPER_HEPTAGON = [
    [0.0, 0.0],
    [6.0, 0.0],
    [7.0, 2.5],
    [5.5, 5.0],
    [2.5, 5.5],
    [-0.5, 4.0],
    [-1.0, 1.5],
]


def _run(args) -> int:
    from ._cmd_simulate import summarise, write_trajectory_csv
    from ._plotting import plot_push
    from ._push import Push
    from ._simulate import initial_state, simulate
    from ._system import PushSystem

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
        plot_push(
            system,
            push,
            traj,
            out / f"demo_{name}.png",
            title=f"{name} contact: {summary['outcome']} at t = {summary['end_time']:.3g} s",
        )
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
