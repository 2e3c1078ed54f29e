"""`pushjax record SCENARIO.toml --out REC.csv`: a synthetic force-sensor recording."""

from __future__ import annotations

import json
import math
import sys

from ._main import CLIError

__all__ = ["register"]


def parse_pair(text: str, option: str) -> tuple[float, float]:
    """`"x,y"` → `(x, y)`, finite; a `CLIError` naming `option` otherwise."""

    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != 2 or not all(math.isfinite(v) for v in values):
        raise CLIError(f"pushjax: error: {option}: expected two numbers 'x,y', got {text!r}")
    return values  # type: ignore[return-value]


def _run(args) -> int:
    import jax

    from .._calibration import synthetic_recording
    from .._model import initial_state
    from .._sensing import ForceSensor, write_recording
    from ._scenario import load_scenario

    scenario = load_scenario(args.scenario)
    offset = parse_pair(args.offset, "--offset")
    gain = parse_pair(args.gain, "--gain")
    sensor = ForceSensor(offset, math.radians(args.rotation), gain)
    state0 = scenario.state0
    if args.contact is not None:
        ini = scenario.data["initial"]
        state0 = initial_state(
            scenario.system,
            scenario.push,
            contact=args.contact,
            normal_angle=math.radians(ini["normal_angle"]),
            velocity=ini.get("velocity"),
            omega=math.radians(ini.get("omega", 0.0)),
            where="--contact",
        )
    rec = synthetic_recording(
        scenario.system,
        scenario.push,
        state0,
        scenario.duration,
        sensor,
        args.noise,
        jax.random.key(args.seed),
        rate=args.rate,
    )
    truth = {
        "scenario": str(args.scenario),
        "offset": list(offset),
        "rotation_deg": args.rotation,
        "gain": list(gain),
        "noise": args.noise,
        "seed": args.seed,
        "rate": args.rate,
        "contact": float(state0[1]),
        "samples": rec.num_samples,
    }
    write_recording(args.out, rec, comments=[f"pushjax record: {json.dumps(truth)}"])
    if args.json:
        print(json.dumps(truth, indent=2))
    else:
        print(
            f"pushjax record: {rec.num_samples} samples at {args.rate:g} Hz, u0 = "
            f"{truth['contact']:.4g} cm -> {args.out}",
            file=sys.stderr,
        )
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "record",
        help="simulate a push and write a synthetic force-sensor recording (CSV)",
        description=(
            "Simulate the push in SCENARIO.toml and write what the finger's force sensor "
            "reads: CSV columns t, finger_x, finger_y, raw_x, raw_y (s, cm, dyn), with "
            "raw = diag(gain) R(rotation)^T f + offset + noise, f the contact force on "
            "the finger. The true parameters go in a '#' comment line. Exit code 2 on a "
            "bad scenario or a push that loses contact."
        ),
    )
    p.add_argument("scenario", metavar="SCENARIO.toml")
    p.add_argument("--out", required=True, metavar="REC.csv", help="recording to write")
    p.add_argument("--offset", default="0,0", metavar="BX,BY", help="bridge offsets, dyn")
    p.add_argument("--rotation", type=float, default=0.0, metavar="DEG", help="gauge rotation")
    p.add_argument("--gain", default="1,1", metavar="KX,KY", help="bridge gains (default 1,1)")
    p.add_argument("--noise", type=float, default=0.0, metavar="DYN", help="noise std, dyn")
    p.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    p.add_argument("--rate", type=float, default=2000.0, metavar="HZ", help="default 2000")
    p.add_argument(
        "--contact", type=float, default=None, metavar="U0", help="override [initial] contact"
    )
    p.add_argument("--json", action="store_true", help="print the true parameters as JSON")
    p.set_defaults(run=_run)
