"""`pushjax observability SCENARIO.toml --state s,u,omega,v_T --json`: the rank test.

The paper's frictionless 6-state system (`pushjax.frictionless_contact_system`) is
built from the scenario's object, edge, finger and support friction (its contact
friction is not used). The state is `--state` (cm, cm, rad/s, cm/s, the columns of
`pushjax simulate`'s CSV) or, by default, the scenario's initial state; `v_FT` and
`v_FN` are the scenario's initial finger velocity in the contact frame at `s`
(`N = -n`). The report gives the rank of the scaled codistribution, its singular
values and tolerance, and the conditioning of the GHO map. `--plot` draws
log10 condition numbers over (u, omega) (`pushjax.plot_observability_map`).
"""

from __future__ import annotations

import functools
import json
import math

import numpy as np

from ._main import CLIError

__all__ = ["register"]

_STATE_NAMES = ("s", "u", "omega", "v_T")
#: Orders tried by `--order auto`: the lowest whose codistribution has full rank.
_AUTO_ORDERS = (3, 4)


def _parse_state(text: str) -> list[float]:
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 4:
        raise CLIError(
            f"--state: expected 4 comma-separated numbers s,u,omega,v_T, got {len(parts)} "
            f"in {text!r}"
        )
    values = []
    for name, part in zip(_STATE_NAMES, parts, strict=True):
        try:
            value = float(part)
        except ValueError:
            raise CLIError(f"--state: {name} must be a number, got {part!r}") from None
        if not math.isfinite(value):
            raise CLIError(f"--state: {name} must be finite, got {part!r}")
        values.append(value)
    return values


def _parse_order(text: str):
    if text == "auto":
        return None
    try:
        order = int(text)
    except ValueError:
        raise CLIError(f'--order: must be "auto" or an integer 1..6, got {text!r}') from None
    if not 1 <= order <= 6:
        raise CLIError(f"--order: must be in 1..6, got {order}")
    return order


@functools.cache
def _jitted(name: str):
    """One `eqx.filter_jit` wrapper per entry point, so repeated runs in one process
    (tests, notebooks) compile once per system structure and order."""
    import equinox as eqx

    from .._observability import gho_conditioning, observability_map, observability_report

    fns = {
        "report": observability_report,
        "gho": gho_conditioning,
        "map": observability_map,
    }
    return eqx.filter_jit(fns[name])


def _jsonable(x):
    x = float(x)
    return x if math.isfinite(x) else None


def _floats(a) -> list:
    return [_jsonable(v) for v in np.asarray(a).ravel()]


def _run(args) -> int:
    import jax.numpy as jnp

    from .._model import contact_frame
    from .._observability import frictionless_contact_system
    from .._plotting import plot_observability_map
    from ._output import save_figure
    from ._scenario import load_scenario

    order = _parse_order(args.order)
    if args.grid < 2:
        raise CLIError(f"--grid: must be >= 2, got {args.grid}")
    if args.omega_max is not None and not (math.isfinite(args.omega_max) and args.omega_max > 0):
        raise CLIError(f"--omega-max: must be finite and > 0, got {args.omega_max}")
    scenario = load_scenario(args.scenario)
    system = scenario.system
    state4 = _parse_state(args.state) if args.state else [float(v) for v in scenario.state0]
    lo, hi = float(system.u_lo), float(system.u_hi)
    if not lo <= state4[1] <= hi:
        raise CLIError(
            f"--state: u = {state4[1]} is not on contact edge {int(system.edge)} "
            f"(u must be in [{lo:.6g}, {hi:.6g}])"
        )
    v_F = np.asarray(scenario.push.velocity)
    _, n, tangent = (np.asarray(a) for a in contact_frame(system, state4[0]))
    v_FT, v_FN = float(v_F @ tangent), float(-(v_F @ n))
    speed = float(np.linalg.norm(v_F))
    model = frictionless_contact_system(
        system, drift=args.drift, velocity_scale=speed if speed > 0 else 5.0
    )
    x = jnp.asarray([*state4, v_FT, v_FN])

    report_fn = _jitted("report")
    orders = _AUTO_ORDERS if order is None else (order,)
    for k in orders:
        report = report_fn(model, x, k)
        if int(report.rank) == model.num_states:
            break
    used = k
    gho = _jitted("gho")(model, x)
    names = (*_STATE_NAMES, "v_FT", "v_FN")
    summary = {
        "system": "frictionless",
        "drift": args.drift,
        "support_friction": bool(model.params.support_friction),
        "dimension": int(report.dimension),
        "order": used,
        "rank": int(report.rank),
        "full_rank": int(report.rank) == int(report.dimension),
        "singular_values": _floats(report.singular_values),
        "normalised_singular_values": _floats(report.normalised_singular_values),
        "tolerance": _jsonable(report.tolerance),
        "rtol": _jsonable(report.rtol),
        "tolerance_rule": "rank = #{sigma_i > rtol * sigma_max}, rtol = 1e3 * max(rows, n) * eps",
        "condition_number": _jsonable(report.condition_number),
        "state": dict(zip(names, map(float, x), strict=True)),
        "scales": {
            "states": dict(zip(names, _floats(model.state_scales), strict=True)),
            "time": _jsonable(model.time_scale),
            "acceleration": _jsonable(model.input_scales[0]),
        },
        "gho": {
            "states": list(_STATE_NAMES),
            "rank": int(gho.rank),
            "singular_values": _floats(gho.singular_values),
            "normalised_singular_values": _floats(gho.normalised_singular_values),
            "condition_number": _jsonable(gho.condition_number),
            "determinant": _jsonable(gho.determinant),
        },
    }
    if args.plot:
        omega_max = args.omega_max or 2.0 * float(model.state_scales[2])
        u_grid = np.linspace(lo, hi, args.grid)
        w_grid = np.linspace(-omega_max, omega_max, args.grid)
        omap = _jitted("map")(model, x, u_grid, w_grid, used)
        fig = plot_observability_map(
            omap,
            base_state=np.asarray(x),
            title=(
                f"{scenario.source}: s = {state4[0]:.3g} cm, v_T = {state4[3]:.3g} cm/s, "
                f"v_F = ({v_FT + 0.0:.3g}, {v_FN + 0.0:.3g}) cm/s (T, N), "
                f"order {used}, {args.drift} drift"
            ),
        )
        save_figure(fig, args.plot)
        summary["plot"] = str(args.plot)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        sv = ", ".join(f"{v:.3g}" for v in summary["normalised_singular_values"])
        print(
            f"pushjax observability: rank {summary['rank']} of {summary['dimension']} "
            f"(order {used}, {args.drift} drift, support friction "
            f"{'on' if summary['support_friction'] else 'off'})\n"
            f"  normalised singular values: {sv}\n"
            f"  tolerance {summary['tolerance']:.3g} (rtol {summary['rtol']:.3g})\n"
            f"  GHO map: rank {summary['gho']['rank']} of 4, condition number "
            f"{summary['gho']['condition_number'] or math.inf:.3g}"
            + (f"\n  plot -> {args.plot}" if args.plot else "")
        )
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "observability",
        help="rank of the observability codistribution at a state (Theorem 3)",
        description=(
            "Build the paper's frictionless 6-state system x = (s, u, omega, v_T, v_FT, "
            "v_FN) from SCENARIO.toml (same schema as `pushjax simulate`), with v_FT, v_FN "
            "from the scenario's finger velocity, and report the rank and singular values "
            "of the scaled observability codistribution at the state, and the conditioning "
            "of the GHO map. Exit code 2 on bad input."
        ),
    )
    p.add_argument("scenario", metavar="SCENARIO.toml")
    p.add_argument(
        "--state",
        metavar="s,u,omega,v_T",
        help="the state (cm, cm, rad/s, cm/s), e.g. --state=-1.5,0.7,0.3,4 (use '=' when "
        "s is negative); default: the scenario's initial state",
    )
    p.add_argument(
        "--order",
        default="auto",
        help="longest Lie-derivative word (1..6), or auto (default): 3, then 4 if rank < 6",
    )
    p.add_argument(
        "--drift",
        choices=("corrected", "printed"),
        default="corrected",
        help="drift field: corrected (default; the erratum in docs/model.md) or the paper's (9)",
    )
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--plot", metavar="OUT.png", help="draw log10 condition numbers over (u, omega)")
    p.add_argument("--grid", type=int, default=41, help="grid points per axis (default 41)")
    p.add_argument(
        "--omega-max",
        type=float,
        default=None,
        help="omega range of the plot, rad/s (default 2 V/rho, V the finger speed)",
    )
    p.set_defaults(run=_run)
