"""`pushjax table1`: the paper's Table 1, reproduced, beside the paper's numbers."""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from ._main import CLIError

__all__ = ["register"]

#: Every choice the paper leaves open, as printed with the table and written to JSON.
CHOICES = {
    "polygon": "pushjax.TABLE1_HEPTAGON (a seeded search over random 7-gons whose plant stays "
    "valid in >= 28 of 30 trials per row; --polygon paper: pushjax.PAPER_HEPTAGON), contact "
    "edge 0; --scenario: the file's object, edge, finger and friction",
    "finger": "disk of radius 1 cm; support friction mu = 0.3, g = 981 cm/s^2",
    "contact_friction": "frictionless rows: mu_c = 0; rolling rows: mu_c = inf (rolling only)",
    "push": "v_F(0) = 5 cm/s north; a_F north for 0.5 s, then 0",
    "initial_state": "true: u0 ~ U(edge shrunk by 0.75 cm at each end), omega0 = 0, object moving "
    "with the finger (v_T0 = v_F.T); s0 = r pi/2 (the edge faces the finger, theta0 = 0)",
    "initial_estimate": "u_hat0 ~ U(same interval), independent of u0 (|error| <= 4.5 cm); "
    "s_hat0 = s0, omega_hat0 = 0, v_T_hat0 = v_F.T",
    "convergence": "|u_hat - u| < tolerance from some time until t = 1.5 s; convergence time = "
    "that time (last crossing, interpolated between samples 1 ms apart)",
    "contact_leaves_edge": "own outcome 'left_edge' (the true contact reached an edge end before "
    "1.5 s); never a success",
    "separation": "own outcome 'separated' (true f_n reached 0 before 1.5 s); never a success",
    "rolling_cone": "the plant rolls (mu_c = inf); 'cone_broken' counts trials whose rolling "
    "force left the cone |f_t| <= cone_mu f_n at some time (a flag, reported beside successes)",
    "singular_set": "'singular': the plain observer reached sigma_min(B_hat) < 1e-3 (the scaled "
    "Jacobian block, see pushjax.GHOObserver) and stopped, since the observer ODE is undefined "
    "there; 'near_singular': trials whose sigma_min fell below 0.02 at some time (a flag)",
    "observer_map": "Phi from Lie derivatives of the drift with v_F(t) frozen and a_F = 0 inside "
    "Phi (the paper's (13)); the observer's own drift uses v_F(t), a_F(t)",
    "solver": "plant and observer in one diffrax solve: Tsit5, PID steps, rtol = atol as given, "
    "steps landing on the acceleration jump at 0.5 s",
    "other_estimators": "newton, mle and ekf run on the sampled readings (2000 Hz; exact unless "
    "--noise) of the same trials; mle: maximum likelihood over all samples so far with u0, s0 "
    "unknown (at rest), updated every 10 ms, Laplace intervals; ekf: continuous-discrete EKF "
    "on the full state; with exact readings both assume a nominal 0.5 deg noise",
    "accuracy": "over trials whose plant stays valid to 1.5 s (plant_valid): rmse_u of u_hat at "
    "1.5 s; crlb_u the RMS of each trial's Cramer-Rao bound from the same readings (u0, s0 "
    "unknown, at rest; 0 for exact s); coverage the fraction of 95% intervals containing u",
}


def _row_label(rec) -> str:
    est = rec["estimator"] + (f"/{rec['inverse']}" if rec.get("inverse") else "")
    return f"{rec['contact']:12s} {rec['a_F']:5g} {rec['lambda']:4g}  {est:12s}"


def _fmt_time(t) -> str:
    return "  -  " if t is None else f"{t:5.2f}"


def _fmt(value, spec: str, width: int) -> str:
    return f"{'-':>{width}}" if value is None else f"{value:{width}{spec}}"


def format_table(records, settings) -> str:
    """The printed table: the paper's successes and mean time beside ours, the outcomes,
    and the accuracy at the horizon over the trials whose plant stayed valid."""
    head = (
        "contact      a_F  lam   estimator    | paper ok  t(s) | ours ok  t(s) | diverged "
        "left_edge separated singular failed | cone near_sing | valid  rmse_u  crlb_u  cover"
    )
    lines = [head, "-" * len(head)]
    for rec in records:
        lines.append(
            f"{_row_label(rec)} | {rec['paper_successes']:3d}/{rec['paper_tests']:<3d}"
            f"{_fmt_time(rec['paper_mean_time'])} | {rec['successes']:3d}/{rec['tests']:<3d}"
            f"{_fmt_time(rec['mean_time'])} | {rec['diverged']:8d} {rec['left_edge']:9d} "
            f"{rec['separated']:9d} {rec['singular']:8d} {rec['failed']:6d} | "
            f"{rec['cone_broken']:4d} {_fmt(rec.get('near_singular'), 'd', 9)} | "
            f"{rec['plant_valid']:5d} {_fmt(rec['rmse_u'], '.4f', 7)} "
            f"{_fmt(rec['crlb_u'], '.4f', 7)} {_fmt(rec['coverage'], '.2f', 6)}"
        )
    lines.append("")
    lines.append(f"object: {settings['polygon']} {settings['vertices']}")
    lines.append("")
    lines.append(
        f"tolerance {settings['tolerance']} cm, rtol {settings['rtol']:g}, atol "
        f"{settings['atol']:g}, seed {settings['seed']}, "
        + (
            "exact s"
            if settings["noise"] is None
            else f"sensor {settings['rate']:g} Hz, noise {settings['noise']:g} deg, offset "
            f"{settings['offset']:g} deg, zero-order hold"
        )
        + f", cone_mu {settings['cone_mu']:g}"
    )
    return "\n".join(lines)


def _write_csv(records, path: Path) -> None:
    keys = list(records[0].keys())
    with open(path, "w", newline="") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(keys)
        for rec in records:
            writer.writerow(["" if rec[k] is None else rec[k] for k in keys])


def _configure_devices(requested) -> None:
    """Use one JAX CPU device per core (or `requested`), if JAX has not started yet."""
    import jax

    count = requested if requested is not None else (os.cpu_count() or 1)
    try:
        jax.config.update("jax_num_cpu_devices", int(count))
    except RuntimeError:
        if requested is not None:
            raise CLIError(
                "--devices: JAX is already running in this process; set "
                "XLA_FLAGS=--xla_force_host_platform_device_count=N instead"
            ) from None


#: `--estimator` names that stand for several estimators.
ESTIMATOR_SETS = {"both": ("gho", "newton"), "all": ("gho", "newton", "mle", "ekf")}


def _default_vertices():
    from .._model import TABLE1_HEPTAGON

    return TABLE1_HEPTAGON


def _base_system(args):
    """The object of `--scenario` or `--polygon paper`, or None for Table 1's default."""
    from .._model import PAPER_HEPTAGON, PushSystem

    if args.scenario:
        from ._scenario import load_scenario

        return load_scenario(args.scenario).system
    if args.polygon == "paper":
        return PushSystem(PAPER_HEPTAGON, edge=0, finger_radius=1.0, support_mu=0.3)
    return None


def run_table1(args) -> dict:
    """Run the table for parsed `args`; returns the JSON document."""
    if args.trials < 1:
        raise CLIError(f"--trials: must be >= 1, got {args.trials}")
    for name in ("rtol", "atol", "tolerance", "cone_mu", "rate"):
        value = getattr(args, name)
        if not (math.isfinite(value) and value > 0):
            raise CLIError(f"--{name.replace('_', '-')}: must be a number > 0, got {value}")
    if args.noise is not None and not (math.isfinite(args.noise) and args.noise >= 0):
        raise CLIError(f"--noise: must be a number of degrees >= 0, got {args.noise}")
    if args.block is not None and args.block < 1:
        raise CLIError(f"--block: must be >= 1, got {args.block}")
    _check_distributed(args)
    _configure_devices(args.devices)
    if args.distributed:
        from .._experiments import initialize_distributed

        initialize_distributed(args.coordinator, args.num_processes, args.process_id)
    import jax

    from .._experiments import table1
    from .._sensing import AngleSensor
    from ._timing import compile_timer

    estimators = ESTIMATOR_SETS.get(args.estimator, (args.estimator,))
    base = _base_system(args)
    inverses = ("plain", "damped") if args.inverse == "both" else (args.inverse,)
    sensor = None
    if args.noise is not None:
        sensor = AngleSensor(rate=args.rate, noise=args.noise, offset=args.offset)
    contacts = ("frictionless", "rolling") if args.contact == "both" else (args.contact,)
    settings = {
        "trials": args.trials,
        "contacts": list(contacts),
        "seed": args.seed,
        "tolerance": args.tolerance,
        "rtol": args.rtol,
        "atol": args.atol,
        "noise": args.noise,
        "offset": args.offset if args.noise is not None else None,
        "rate": args.rate if args.noise is not None else None,
        "cone_mu": args.cone_mu,
        "estimators": list(estimators),
        "edge": args.edge,
        "polygon": "scenario " + args.scenario if args.scenario else args.polygon,
        "vertices": np.asarray(
            base.polygon.vertices if base is not None else _default_vertices()
        ).tolist(),
        "inverses": list(inverses),
        "devices": [str(d) for d in jax.devices()],
    }
    if args.distributed:
        settings["processes"] = jax.process_count()
    main_process = jax.process_index() == 0
    start = time.perf_counter()
    last = [0.0]

    def progress(label, done, total):
        now = time.perf_counter() - start
        if main_process and (done == total or now - last[0] > 2.0):
            last[0] = now
            print(f"[table1] {label}: {done}/{total} trials ({now:.0f} s)", file=sys.stderr)

    if main_process:
        print(
            f"[table1] {args.trials} trials per row on {len(jax.devices())} device(s)"
            + (f" of {jax.process_count()} processes" if args.distributed else "")
            + "; tracing and compiling (on 2 CPU cores about 10 s for the GHO rows, up to a "
            "minute per contact type for the sampled estimators; less when the compile cache "
            "has them) ...",
            file=sys.stderr,
        )
    with _stdout_to_stderr(args.distributed), compile_timer() as compiling:
        records, _ = table1(
            args.trials,
            args.seed,
            contacts=contacts,
            estimators=estimators,
            inverses=inverses,
            progress=progress,
            block=args.block,
            tolerance=args.tolerance,
            rtol=args.rtol,
            atol=args.atol,
            sensor=sensor,
            cone_mu=args.cone_mu,
            base=base,
            edge=args.edge,
        )
    wall = time.perf_counter() - start
    compile_s = min(compiling.seconds, wall)
    return {
        "rows": records,
        "settings": settings,
        "choices": CHOICES,
        "wall_s": wall,
        # Tracing, lowering and compiling (or loading from the compile cache), and the
        # rest: `pushjax._cli._timing`.
        "compile_s": compile_s,
        "run_s": wall - compile_s,
    }


def _check_distributed(args) -> None:
    """The `--distributed` flags, checked before JAX starts anything."""
    from .._experiments._distributed import check_distributed

    if not args.distributed:
        for flag in ("coordinator", "num_processes", "process_id"):
            if getattr(args, flag) is not None:
                raise CLIError(f"--{flag.replace('_', '-')}: needs --distributed")
    check_distributed(args.coordinator, args.num_processes, args.process_id, cli=True)


@contextlib.contextmanager
def _stdout_to_stderr(active: bool):
    """Send what native code writes on stdout to stderr while `active` (Gloo prints
    a line on stdout when its processes connect), so stdout holds only the table or
    the JSON."""
    if not active:
        yield
        return
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def _run(args) -> int:
    """Run the table, write `--out`'s files, then print (a closed stdout loses no file)."""
    from ._output import writable_directory

    if args.out and not args.distributed:  # with --distributed, process 0 alone writes
        writable_directory(args.out, "--out")
    doc = run_table1(args)
    import jax

    if jax.process_index() != 0:  # --distributed: process 0 prints and writes
        return 0
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        _write_csv(doc["rows"], out / "table1.csv")
        (out / "table1.json").write_text(json.dumps(doc, indent=2))
        from .._plotting import plot_table1
        from ._output import save_figure

        save_figure(plot_table1(doc["rows"]), out / "table1.png")
        print(f"[table1] wrote {out}/table1.csv, table1.json, table1.png", file=sys.stderr)
    if args.json:
        print(json.dumps(doc, indent=2))
    else:
        print(format_table(doc["rows"], doc["settings"]))
        print("\nChoices the paper leaves open:")
        for key, value in CHOICES.items():
            print(f"  {key}: {value}")
        print(
            f"\nwall time {doc['wall_s']:.1f} s: compiling {doc['compile_s']:.1f} s "
            f"(tracing, lowering, compiling or loading from the cache), running "
            f"{doc['run_s']:.1f} s"
        )
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "table1",
        help="reproduce the paper's Table 1 (GHO observers on 180 random pushes)",
        description="Run the paper's six Table 1 rows (frictionless and rolling contact, "
        "a_F = 0 or 10 cm/s², λ = 5 or 10), N random trials each, as one vmapped run per "
        "contact type sharded over all local devices (or over several processes and "
        "machines with --distributed), and print our successes and mean convergence times "
        "beside the paper's, with every other outcome counted.",
    )
    p.add_argument("--trials", type=int, default=30, help="trials per row (default 30)")
    p.add_argument(
        "--contact",
        choices=("frictionless", "rolling", "both"),
        default="both",
        help="which rows to run (default both: all six)",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument(
        "--estimator",
        choices=("gho", "newton", "mle", "ekf", "both", "all"),
        default="gho",
        help="gho (default), newton (Zimmer-style, pushjax.NewtonEstimator), mle "
        "(maximum likelihood, pushjax.MLEEstimator), ekf (pushjax.EKFEstimator), both "
        "(gho and newton) or all, every one on the same trials",
    )
    p.add_argument(
        "--edge",
        choices=("known", "auto"),
        default="known",
        help="known (default): the estimators know the contact edge; auto: the mle "
        "estimator hypothesises every pushable edge and the rows add edge_accuracy",
    )
    p.add_argument(
        "--polygon",
        choices=("table1", "paper"),
        default="table1",
        help="the object: table1 (default, pushjax.TABLE1_HEPTAGON, from a seeded search) "
        "or paper (pushjax.PAPER_HEPTAGON, the earlier guess)",
    )
    p.add_argument(
        "--scenario",
        metavar="SCENARIO.toml",
        default=None,
        help="run Table 1's protocol on this file's object, contact edge, finger and "
        "support friction (its [push] and [initial] are not used)",
    )
    p.add_argument(
        "--inverse",
        choices=("plain", "damped", "both"),
        default="plain",
        help="GHO inverse of dPhi/dx: plain (default), damped (selective damping near the "
        "singular set) or both, measured side by side",
    )
    p.add_argument(
        "--noise",
        type=float,
        default=None,
        metavar="DEG",
        help="use the contact-angle sensor model with this noise (deg); default: exact s",
    )
    p.add_argument("--offset", type=float, default=0.0, metavar="DEG", help="sensor offset")
    p.add_argument("--rate", type=float, default=2000.0, metavar="HZ", help="sensor rate")
    p.add_argument("--tolerance", type=float, default=0.05, help="convergence tolerance, cm")
    p.add_argument("--rtol", type=float, default=1e-8, help="solver rtol (default 1e-8)")
    p.add_argument("--atol", type=float, default=1e-8, help="solver atol (default 1e-8)")
    p.add_argument("--cone-mu", type=float, default=1.0, help="nominal mu_c for the cone check")
    p.add_argument(
        "--block",
        type=int,
        default=None,
        help="trials per device and step: vmapped together on accelerators, one after another "
        "on CPU (default: the whole share on accelerators; on CPU 64 GHO trials, 8 otherwise)",
    )
    p.add_argument("--devices", type=int, default=None, help="CPU devices (default: cores)")
    p.add_argument(
        "--distributed",
        action="store_true",
        help="one of several processes (e.g. one per node of a SLURM job) that split the "
        "trials: jax.distributed from --coordinator, --num-processes and --process-id, or "
        "from the cluster (SLURM, Open MPI; JAX_COORDINATOR_ADDRESS); process 0 prints and "
        "writes, the others exit 0 quietly; see docs/scaling.md",
    )
    p.add_argument(
        "--coordinator",
        metavar="HOST:PORT",
        default=None,
        help="with --distributed: process 0's address and a free port, the same for all",
    )
    p.add_argument(
        "--num-processes",
        type=int,
        metavar="N",
        default=None,
        help="with --distributed: the number of processes",
    )
    p.add_argument(
        "--process-id",
        type=int,
        metavar="I",
        default=None,
        help="with --distributed: this process's id, 0 .. N-1",
    )
    p.add_argument("--out", metavar="DIR", help="write table1.csv, table1.json, table1.png")
    p.add_argument("--json", action="store_true", help="print the JSON document on stdout")
    p.set_defaults(run=_run)
