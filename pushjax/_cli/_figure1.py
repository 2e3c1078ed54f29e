"""`pushjax figure1 --out DIR`: the paper's Figures 1 and 4 from one rolling trial."""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

__all__ = ["register"]


def _run(args) -> int:
    from .._estimators import GHOStatus
    from .._experiments import TrialOutcome, figure1_trial
    from .._plotting import plot_figure1, plot_figure4, save_scene_gif
    from ._output import save_figure

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()

    def started():
        print("[figure1] running the trial (compiling first) ...", file=sys.stderr)

    config, push, result = figure1_trial(
        on_start=started,
        contact=args.contact,
        lam=args.lam,
        u0=args.u0,
        error=args.error,
        a_F=args.a_F,
        duration=args.duration,
        inverse=args.inverse,
    )
    outcome = TrialOutcome(int(result.outcome)).label
    conv = float(result.convergence_time)
    summary = {
        "contact": args.contact,
        "lambda": args.lam,
        "inverse": args.inverse,
        "u0": float(result.u[0]),
        "u_hat0": float(result.u_hat[0]),
        "initial_error": float(abs(result.u_hat[0] - result.u[0])),
        "duration": args.duration,
        "outcome": outcome,
        "observer_status": GHOStatus(int(result.flags)).label,
        "convergence_time": conv if math.isfinite(conv) else None,
        "final_error": float(result.final_error),
        "end_time": float(result.end_time),
    }
    caption = (
        f"{args.contact}, λ = {args.lam:g}, initial error {summary['initial_error']:.2f} cm: "
        f"{outcome}" + (f" at {conv:.2f} s" if math.isfinite(conv) else "")
    )
    save_figure(plot_figure1(config.system, push, result, title=caption), out / "figure1.png")
    save_figure(plot_figure4(result, title=caption), out / "figure4.png")
    files = ["figure1.png", "figure4.png"]
    if args.gif:
        save_scene_gif(config.system, push, result, out / "figure1.gif")
        files.append("figure1.gif")
    (out / "figure1.json").write_text(json.dumps(summary, indent=2))
    files.append("figure1.json")
    print(
        f"[figure1] {caption}; wrote {', '.join(f'{out}/{f}' for f in files)} "
        f"({time.perf_counter() - start:.0f} s)"
    )
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "figure1",
        help="draw the paper's Figures 1 and 4 (actual vs perceived scene, states vs estimates)",
        description="Run the paper's rolling example (1 cm disk at 5 cm/s pushing the 7-gon, "
        "estimate 4.5 cm off along the edge) and write figure1.png (actual and perceived "
        "scenes), figure4.png (u, ω, v_T against their estimates), figure1.json and, with "
        "--gif, an animation.",
    )
    p.add_argument("--out", default="results/figure1", help="output folder")
    p.add_argument("--contact", choices=("rolling", "frictionless"), default="rolling")
    p.add_argument("--lam", type=float, default=5.0, help="GHO λ (default 5)")
    p.add_argument("--u0", type=float, default=None, help="true initial contact u0 (cm)")
    p.add_argument("--error", type=float, default=4.5, help="u_hat0 - u0 (cm, default 4.5)")
    p.add_argument("--a-F", dest="a_F", type=float, default=0.0, help="north acceleration")
    p.add_argument("--duration", type=float, default=0.71, help="seconds (default 0.71)")
    p.add_argument("--inverse", choices=("plain", "damped"), default="plain")
    p.add_argument("--gif", action="store_true", help="also write figure1.gif")
    p.set_defaults(run=_run)
