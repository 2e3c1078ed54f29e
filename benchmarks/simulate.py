"""Throughput of batched `pushjax.simulate` against SciPy, at matched accuracy.

The scene is paper-like (docs: Model, "The paper's experiments"): a 7-gon pushed on
edge 0 by a finger of radius 1 cm, support friction μ = 0.3, the finger at 5 cm/s
north and accelerating at 10 cm/s² north for the first 0.5 s, for 1.5 s. The contact
starts at rest relative to the finger, at u₀ drawn uniformly (seeded) in the middle
half of the edge. Both frictionless (`contact_mu = 0`) and rolling (`contact_mu = inf`)
contact are run.

For each contact and each batch size N, `pushjax.simulate_batch` runs the batch
sharded over the machine's devices (on CPU, one JAX device per core:
`jax_num_cpu_devices`), each device `--chunk` trials at a time (`--chunk 0`: one
`jax.jit(jax.vmap(pushjax.simulate))` of the sharded batch); we report the compile
time and the throughput in simulated push-seconds per wall-second, counting only the
time actually integrated (each trial up to its `end_time`: leaving the edge or
separating ends a trial early).

The reference is `_scipy_reference.py`: the same reduced equations, a NumPy port of
pushjax's support friction, `scipy.integrate.solve_ivp` with the same terminal events
(contact leaving the edge, separation) and the same segments. SciPy runs on a subset
of the trials (its cost per push does not depend on N); its throughput is a rate, so
it is comparable with pushjax's at every N. Its fastest method runs twice, before and
after pushjax, and the ratios use both runs together (each run's ratio is logged too).

Matched accuracy: against a high-accuracy reference solve (SciPy DOP853,
rtol = atol = 1e-13), each code's error is `max |u - u_ref|` over 301 samples of a
few check trials (up to the earlier end time of the two) and `max |end_time - ref|`.
For each code, the loosest tolerance on a grid whose `u` error is below
`--target-error` is used for timing.

Run `python benchmarks/simulate.py` (full sizes 1, 100, 10 000) or `--quick` for a
smoke run (N = 4 only, SciPy on 2 trials, the accuracy check on 1 trial over 3
tolerances, one timed run each; outputs and the page to `--out`, default a temporary
directory); `--profile` adds measurements of what bounds pushjax's speed.

Check (exit code 1 when it fails, in quick runs too): at rtol = atol = 1e-12 pushjax
agrees with the high-accuracy SciPy solve, |u - u_ref| <= `--target-error` and the
same outcomes: the two codes integrate the same model.
`--previous REV` (a git revision of this repository, e.g. `HEAD~1`) also times that
version of pushjax in the same run, on the same trials at the same tolerance, and
prints the ratios: its `pushjax/` is exported (`git archive`) to a temporary
directory and this script runs again there, in a subprocess, with `--time-only`. Results go to
`--out` (default `benchmarks/results/`) as `simulate.json` and `simulate.txt`, and to a
page of the documentation site, `docs/results/simulate.md`.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import _pushjax_cli

# The console script's XLA setting, before JAX starts (a --previous run inherits it).
_pushjax_cli.configure_xla()

import jax  # noqa: E402

# One JAX CPU device per core, before JAX starts: the batch is sharded over them
# (`_on_devices`), each device running its share on its own thread.
jax.config.update("jax_num_cpu_devices", os.cpu_count() or 1)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from jax.sharding import NamedSharding  # noqa: E402
from jax.sharding import PartitionSpec as P  # noqa: E402

import pushjax  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _peak  # noqa: E402
from _quick import Targets, add_quick, page_dir  # noqa: E402
from _quick import out_dir as quick_out_dir  # noqa: E402
from _results_page import cpu_model, write_page  # noqa: E402
from _results_page import table as md_table  # noqa: E402

# The SciPy port (`_scipy_reference`) is imported where it is used: a `--time-only` run
# of a previous pushjax version must not need the current version's internals.

VERTICES = [[0, 0], [6, 0], [7, 2.5], [5.5, 5], [2.5, 5.5], [-0.5, 4], [-1, 1.5]]
EDGE = 0
FINGER_RADIUS = 1.0
SUPPORT_MU = 0.3
FINGER_VELOCITY = (0.0, 5.0)  # cm/s, north
FINGER_ACCELERATION = [[0.5, 0.0, 10.0]]  # 10 cm/s² north for 0.5 s
NORMAL_ANGLE = math.pi / 2  # n points north, into the edge
DURATION = 1.5
MIDDLE = 0.5  # u₀ is drawn in this central fraction of the edge
CONTACTS = {"frictionless": 0.0, "rolling": math.inf}
# Half-decade steps, so that the chosen tolerances give errors within ~3x of each other.
TOLERANCE_GRID = tuple(float(f"{10.0 ** (-k / 2):.0e}") for k in range(10, 23))
REFERENCE = {"method": "DOP853", "rtol": 1e-13, "atol": 1e-13}
NUM_SAMPLES = 16  # samples per trajectory in the timed runs
ERROR_SAMPLES = 301  # samples per trajectory for the accuracy check
SCIPY_METHODS = ("RK45", "DOP853")


def clocks() -> tuple[float, float]:
    """(wall, CPU) clocks. CPU time is all threads of this process: on a shared machine
    it is far less sensitive to other load than wall time."""
    return time.perf_counter(), time.process_time()


def log(msg: str) -> None:
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"[{time.strftime('%H:%M:%S')} load {load:4.1f}] {msg}", flush=True)


def _source_version() -> dict:
    """The pushjax commit, whether its tree is dirty, and hashes of the modules timed."""
    import hashlib
    import subprocess

    root = Path(pushjax.__file__).resolve().parent
    info = {}
    try:
        run = dict(cwd=root, capture_output=True, text=True, timeout=10)
        info["commit"] = subprocess.run(["git", "rev-parse", "HEAD"], **run).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "."], **run).stdout
        info["dirty"] = bool(dirty.strip())
    except (OSError, subprocess.SubprocessError):
        pass
    for name in ("_simulation/_simulate.py", "_model/_dynamics.py", "_model/_friction.py"):
        path = root / name
        if path.is_file():  # (older layouts kept the modules flat)
            info[name] = hashlib.sha256(path.read_bytes()).hexdigest()[:12]
    return info


def make_scene(contact_mu: float):
    system = pushjax.PushSystem(
        VERTICES,
        edge=EDGE,
        finger_radius=FINGER_RADIUS,
        support_mu=SUPPORT_MU,
        contact_mu=contact_mu,
    )
    push = pushjax.Push(FINGER_VELOCITY, FINGER_ACCELERATION)
    return system, push


def draw_initial_states(system, push, n: int, seed: int) -> np.ndarray:
    """`(n, 4)` initial states, u₀ uniform in the middle part of the edge."""
    lo, hi = float(system.u_lo), float(system.u_hi)
    margin = 0.5 * (1.0 - MIDDLE) * (hi - lo)
    u0 = np.random.default_rng(seed).uniform(lo + margin, hi - margin, n)
    # With ω₀ = 0 the object moves with the finger, so only u differs between trials;
    # build one validated state and set u (checked against initial_state on a few).
    template = np.asarray(pushjax.initial_state(system, push, u0[0], NORMAL_ANGLE))
    states = np.tile(template, (n, 1))
    states[:, 1] = u0
    for k in range(min(n, 3)):
        check = np.asarray(pushjax.initial_state(system, push, u0[k], NORMAL_ANGLE))
        assert np.array_equal(check, states[k])
    return states


def _on_devices(states, devices=None):
    """The batch of initial states on `devices` (default: all), sharded along the trial
    axis when it splits evenly (else on the first device). On CPU the devices are the
    cores: each runs its share of the vmapped batch on its own thread, which on 2
    cores ran 2.9x the push-seconds per second of one device at N = 2000 (one device
    spreads each small operation over both cores, at a cost that outweighs it)."""
    devices = jax.devices() if devices is None else devices
    x = jnp.asarray(states)
    if len(devices) > 1 and x.shape[0] % len(devices) == 0:
        mesh = jax.sharding.Mesh(np.array(devices), ("trials",))
        return jax.device_put(x, NamedSharding(mesh, P("trials")))
    return jax.device_put(x, devices[0])


def _one_push(system, push, *, rtol, atol, num_samples, max_steps):
    """`simulate` of one initial state (`one(x0)`); `rtol=None`: `one(x0, tol)`, the
    tolerance traced (rtol = atol = tol)."""

    def one(x0, tol=None):
        return pushjax.simulate(
            system,
            push,
            x0,
            DURATION,
            num_samples=num_samples,
            rtol=rtol if tol is None else tol,
            atol=atol if tol is None else tol,
            max_steps=max_steps,
        )

    return one


def batched_simulate(system, push, *, rtol, atol, num_samples, max_steps):
    """`jax.jit(jax.vmap(simulate))` over initial states; `rtol=None` makes tol traced."""
    one = _one_push(
        system, push, rtol=rtol, atol=atol, num_samples=num_samples, max_steps=max_steps
    )
    if rtol is None:
        return jax.jit(jax.vmap(one, in_axes=(0, None)))
    return jax.jit(jax.vmap(one))


def u_error(ts, u, valid, end_time, ref):
    """`max |u - u_ref|` over the samples before both trajectories ended."""
    from _scipy_reference import dense_u

    mask = valid & (ts <= min(end_time, ref.end_time))
    return float(np.max(np.abs(u[mask] - dense_u(ref, ts[mask])))) if mask.any() else 0.0


# ----------------------------------------------------------------------------- accuracy
def match_accuracy(name, system, push, states, args):
    """Errors of both codes on a tolerance grid; pick each one's tolerance for timing."""
    from _scipy_reference import NumpyPushModel

    ts = np.linspace(0.0, DURATION, ERROR_SAMPLES)
    model = NumpyPushModel(system, push)
    log(f"{name}: high-accuracy reference ({REFERENCE}) for {len(states)} check trials")
    refs = [
        model.simulate(
            x0,
            DURATION,
            ts,
            rtol=REFERENCE["rtol"],
            atol=REFERENCE["atol"],
            method=REFERENCE["method"],
            dense=True,
        )
        for x0 in states
    ]
    log(f"{name}: compiling pushjax for the accuracy sweep (traced tolerance)")
    fn = batched_simulate(
        system, push, rtol=None, atol=None, num_samples=ERROR_SAMPLES, max_steps=4096
    )
    x0 = jnp.asarray(states)
    compiled = fn.lower(x0, 1e-8).compile()
    tolerances = args.grid
    grid = [*tolerances, 1e-12]
    rows = {"pushjax": {}, **{m: {} for m in args.scipy_methods}}
    for tol in grid:
        traj = jax.tree.map(np.asarray, compiled(x0, tol))
        errs = [
            u_error(ts, traj.u[k], traj.valid[k], float(traj.end_time[k]), ref)
            for k, ref in enumerate(refs)
        ]
        rows["pushjax"][tol] = {
            "u_error": max(errs),
            "end_time_error": float(np.max(np.abs(traj.end_time - [r.end_time for r in refs]))),
            "outcomes_match": bool(np.all(traj.outcome == [r.outcome for r in refs])),
        }
    for method in args.scipy_methods:
        for tol in grid[:-1]:
            errs, end_errs, same = [], [], True
            for x0_k, ref in zip(states, refs):
                res = model.simulate(x0_k, DURATION, ts, rtol=tol, atol=tol, method=method)
                valid = np.isin(ts, res.t)
                u = np.zeros_like(ts)
                u[valid] = res.u
                errs.append(u_error(ts, u, valid, res.end_time, ref))
                end_errs.append(abs(res.end_time - ref.end_time))
                same &= res.outcome == ref.outcome
            rows[method][tol] = {
                "u_error": max(errs),
                "end_time_error": max(end_errs),
                "outcomes_match": bool(same),
            }
    chosen = {}
    for code, row in rows.items():
        ok = [t for t in tolerances if row[t]["u_error"] <= args.target_error]
        chosen[code] = max(ok) if ok else min(tolerances)
    agreement = rows["pushjax"][1e-12]
    log(
        f"{name}: model agreement, pushjax at tol 1e-12 vs reference: "
        f"max|du| = {agreement['u_error']:.2e} cm, "
        f"max|d end_time| = {agreement['end_time_error']:.2e} s, "
        f"outcomes match: {agreement['outcomes_match']}"
    )
    for code, tol in chosen.items():
        r = rows[code][tol]
        log(
            f"{name}: {code:8s} tol {tol:.0e}: max|du| = {r['u_error']:.2e} cm, "
            f"max|d end_time| = {r['end_time_error']:.2e} s"
        )
    return {
        "check_trials": len(states),
        "outcomes": [int(r.outcome) for r in refs],
        "grid": {code: {f"{t:.0e}": v for t, v in row.items()} for code, row in rows.items()},
        "chosen_tolerance": chosen,
        "errors_at_chosen": {code: rows[code][tol] for code, tol in chosen.items()},
        "agreement_at_1e-12": agreement,
    }


# ------------------------------------------------------------------------------ timing
def time_pushjax(name, system, push, states, tol, args):
    """Time pushjax on `states`: `pushjax.simulate_batch` (sharded over the devices,
    `--chunk` trials at a time) where this version has it and `--chunk` is set, else
    `jax.jit(jax.vmap(simulate))` of the batch sharded over the devices.

    simulate_batch compiles on its first call, so its compile time is that call's wall
    time less the fastest run's."""
    n = len(states)
    ndev = len(jax.devices())
    library = bool(args.chunk) and hasattr(pushjax, "simulate_batch")
    repeats = args.repeats if n <= 1000 else 1
    runs = []

    if library:
        log(f"{name}: pushjax N={n}: simulate_batch, chunks of {args.chunk}, {ndev} devices")

        def fn(x0):
            return pushjax.simulate_batch(
                system,
                push,
                x0,
                DURATION,
                num_samples=NUM_SAMPLES,
                rtol=tol,
                atol=tol,
                max_steps=args.max_steps,
                chunk=args.chunk,
            )

        x0 = np.asarray(states)
        _, first = _timed(fn, x0)
        temp = None
    else:
        fn = batched_simulate(
            system, push, rtol=tol, atol=tol, num_samples=NUM_SAMPLES, max_steps=args.max_steps
        )
        x0 = _on_devices(states)
        log(f"{name}: pushjax N={n}: compiling (one vmapped batch, {ndev} devices)")
        t0 = time.perf_counter()
        fn = fn.lower(x0).compile()
        first = (time.perf_counter() - t0, None)
        temp = int(fn.memory_analysis().temp_size_in_bytes)
    for k in range(repeats):
        traj, run = _timed(fn, x0)
        runs.append(run)
        log(f"{name}: pushjax N={n}: run {k + 1}/{repeats}: {run[0]:.3f} s wall, {run[1]:.3f} CPU")
    wall, cpu = min(r[0] for r in runs), min(r[1] for r in runs)
    compile_s = first[0] - wall if library else first[0]
    log(f"{name}: pushjax N={n}: compiled in {compile_s:.1f} s")
    end = np.asarray(traj.end_time)
    outcome = np.asarray(traj.outcome)
    push_seconds = float(end.sum())
    return {
        "N": n,
        "how": "simulate_batch" if library else "vmap",
        "chunk": args.chunk if library else None,
        "compile_s": compile_s,
        "temp_bytes": temp,
        "wall_s": wall,
        "cpu_s": cpu,
        "runs_wall_cpu_s": runs,
        "push_seconds": push_seconds,
        "throughput": push_seconds / wall,
        "throughput_cpu": push_seconds / cpu,
        "outcomes": {pushjax.Outcome(k).label: int(c) for k, c in enumerate(np.bincount(outcome))},
    }


def time_scipy(name, system, push, states, tol, method):
    from _scipy_reference import NumpyPushModel

    model = NumpyPushModel(system, push)
    ts = np.linspace(0.0, DURATION, NUM_SAMPLES)
    wall = cpu = push_seconds = 0.0
    nfev = []
    outcomes = []
    log(f"{name}: SciPy {method} tol {tol:.0e}: {len(states)} trials")
    for x0 in states:
        w0, c0 = clocks()
        res = model.simulate(x0, DURATION, ts, rtol=tol, atol=tol, method=method)
        w1, c1 = clocks()
        wall += w1 - w0
        cpu += c1 - c0
        push_seconds += res.end_time
        nfev.append(res.nfev)
        outcomes.append(res.outcome)
    return {
        "method": method,
        "tolerance": tol,
        "trials": len(states),
        "wall_s": wall,
        "cpu_s": cpu,
        "push_seconds": push_seconds,
        "throughput": push_seconds / wall,
        "throughput_cpu": push_seconds / cpu,
        "mean_nfev": float(np.mean(nfev)),
        "cpu_us_per_rhs_eval": 1e6 * cpu / float(np.sum(nfev)),
        "outcomes": {pushjax.Outcome(k).label: int(c) for k, c in enumerate(np.bincount(outcomes))},
    }


def _combined(before: dict, after: dict) -> dict:
    """Two `time_scipy` runs of the same trials as one: their times and push-seconds
    summed, with each run's throughput kept (`throughput_runs`)."""
    out = dict(before)
    for key in ("trials", "wall_s", "cpu_s", "push_seconds"):
        out[key] = before[key] + after[key]
    out["throughput"] = out["push_seconds"] / out["wall_s"]
    out["throughput_cpu"] = out["push_seconds"] / out["cpu_s"]
    out["throughput_runs"] = [before["throughput"], after["throughput"]]
    return out


def time_previous(rev, name, tol, sizes, args):
    """`time_pushjax` of pushjax at git revision `rev` (`_previous.run_previous`): the
    same trials (seed and draw), tolerance, sizes and repeats, in a subprocess."""
    from _previous import run_previous

    flags = [
        "--time-only",
        f"--tolerance={tol!r}",
        f"--contacts={name}",
        f"--sizes={','.join(map(str, sizes))}",
        f"--repeats={args.repeats}",
        f"--max-steps={args.max_steps}",
        f"--seed={args.seed}",
        f"--scipy-trials={args.scipy_trials}",
        f"--chunk={args.chunk}",
    ]
    run = run_previous(rev, __file__, flags, "simulate.json")
    return {**run, "runs": run.pop("report")["contacts"][name]["pushjax"]}


# ----------------------------------------------------------------------------- profile
def _timed(fn, *a):
    """`fn(*a)`, waited for, and its `(wall, CPU)` seconds."""
    w0, c0 = clocks()
    out = jax.block_until_ready(fn(*a))
    w1, c1 = clocks()
    return out, (w1 - w0, c1 - c0)


def _best_time(fn, *a, repeats=3) -> tuple[float, float]:
    """Best (wall, CPU) seconds of `fn(*a)` after a warm-up call."""
    jax.block_until_ready(fn(*a))
    return min(_timed(fn, *a)[1] for _ in range(repeats))


def _previous_far_field(poly, velocity, omega):
    """The far field of pushjax before the moment expansion: the collapsed fan Gauss rule
    (order 8: 64 nodes per edge, 448 on this 7-gon), one rsqrt per node."""
    from pushjax._model._geometry import _fan_rule

    q, w = (jnp.asarray(a) for a in _fan_rule(np.asarray(poly.ccw_vertices), 8))
    qx, qy = q[:, 0], q[:, 1]
    ax = velocity[0] - omega * qy
    ay = velocity[1] + omega * qx
    inv = jax.lax.rsqrt(ax * ax + ay * ay)
    hx, hy = ax * inv, ay * inv
    return jnp.stack([jnp.dot(w, hx), jnp.dot(w, hy)]), jnp.dot(w, qx * hy - qy * hx)


def _friction_costs(system, n):
    """Cost per evaluation of support friction and its parts, batched over n velocities."""
    from pushjax._model import _friction

    poly = system.polygon
    rng = np.random.default_rng(0)
    v = jnp.asarray(rng.normal(size=(n, 2)) * 5.0)
    w = jnp.asarray(rng.normal(size=n))
    repeat = 20

    def looped(one):
        batched = jax.vmap(one)

        def run(v, w):
            def body(i, acc):
                lin, ang = batched(v + 1e-30 * acc[:, :2], w)
                return acc + jnp.concatenate([lin, ang[:, None]], axis=1)

            return jax.lax.fori_loop(0, repeat, body, jnp.zeros((n, 3)))

        return jax.jit(run)

    parts = {
        "support_friction": lambda v, w: pushjax.support_friction(poly, v, w, SUPPORT_MU),
        "closed form only": lambda v, w: _friction._integrals_closed(poly, v, w),
        "far-field expansion only": lambda v, w: _friction._integrals_far_field(poly, v, w),
        "far-field quadrature only (previous version)": lambda v, w: _previous_far_field(
            poly, v, w
        ),
    }
    return {k: 1e6 * _best_time(looped(f), v, w)[1] / (repeat * n) for k, f in parts.items()}


def _inner_solves(system, push, tol):
    """A replica of simulate's inner diffrax solves alone (no dense output, no samples).

    Per trial: the two segments `[0, 0.5]`, `[0.5, 1.5]` with simulate's vector field,
    folded event and controller; returns the Tsit5 steps of each segment.
    """
    import diffrax

    from pushjax._simulation._events import segment_event
    from pushjax._simulation._simulate import IDLE_SPAN
    from pushjax._simulation._solve import solve_fixed_mode

    def field(t, y, args):
        mode, t_seg, v_seg, a_seg = args
        return pushjax.mode_vector_field(system, mode, y, v_seg + a_seg * (t - t_seg), a_seg)[0]

    event = segment_event(system)
    bounds = [0.0, float(pushjax.jump_times(push)[0]), DURATION]

    def one(x0):
        _, v0, a0 = pushjax.finger_motion(push, 0.0)
        mode = pushjax.select_mode(system, x0, v0, a0)
        y, stopped, steps = x0, jnp.array(False), []
        for t0, t1 in zip(bounds[:-1], bounds[1:]):
            # As simulate: velocity at the segment start, acceleration at its midpoint.
            v_seg = pushjax.finger_motion(push, t0)[1]
            a_seg = pushjax.finger_motion(push, 0.5 * (t0 + t1))[2]
            sol = solve_fixed_mode(
                diffrax.ODETerm(field),
                y,
                t0,
                jnp.where(stopped, t0 + IDLE_SPAN, t1),
                args=(mode, t0, v_seg, a_seg),
                save_t1=True,
                rtol=tol,
                atol=tol,
                event=event,
                max_steps=4096,
            )
            steps.append(jnp.where(stopped, 0, sol.stats["num_steps"]))
            stopped = stopped | (sol.result == diffrax.RESULTS.event_occurred)
            y = sol.ys[-1]
        return jnp.stack(steps)

    return jax.jit(jax.vmap(one))


def profile(name, system, push, states, tol, args):
    """What bounds pushjax: friction cost, step counts, lane efficiency, loop overhead.

    Times are CPU seconds (all threads) of one run after a warm-up run, on one device
    (the lane-step costs); then the wall time on one device against the vmapped batch
    sharded over all devices and against `pushjax.simulate_batch` (as the timed runs
    run it), and the arithmetic of the last as a fraction of the float64 peak.
    """

    n = len(states)
    x0 = _on_devices(states, jax.devices()[:1])
    out = {"contact": name, "N": n, "tolerance": tol}
    log(f"profile {name}: friction cost per evaluation (CPU us)")
    out["friction_us_per_eval_batched_1000"] = _friction_costs(system, 1000)
    out["friction_us_per_eval_single"] = _friction_costs(system, 1)
    for k, v in out["friction_us_per_eval_batched_1000"].items():
        log(
            f"profile {name}:   {k:33s} {v:7.2f} batched (1000), "
            f"{out['friction_us_per_eval_single'][k]:7.2f} single"
        )
    log(f"profile {name}: N={n}: simulate and its inner solves alone")
    sim = batched_simulate(
        system, push, rtol=tol, atol=tol, num_samples=NUM_SAMPLES, max_steps=args.max_steps
    )
    inner = _inner_solves(system, push, tol)
    one_device = _best_time(sim, x0, repeats=1)  # (wall, CPU) s on one device
    variants = {
        "pushjax": {
            "simulate_cpu_s": one_device[1],
            "inner_solves_cpu_s": _best_time(inner, x0, repeats=1)[1],
        }
    }
    steps = np.asarray(inner(x0))
    log(f"profile {name}:   {variants['pushjax']}")
    total = steps.sum(axis=1)
    lane_steps = steps.max(axis=0).sum() * n  # steps the vmapped loops actually run
    out["steps_per_trial_mean"] = float(total.mean())
    out["steps_per_trial_max"] = int(total.max())
    out["steps_per_segment_max"] = steps.max(axis=0).tolist()
    out["vmap_lane_efficiency"] = float(steps.sum() / lane_steps)
    out["variants"] = variants
    for label, v in variants.items():
        v["cpu_us_per_lane_step_simulate"] = 1e6 * v["simulate_cpu_s"] / lane_steps
        v["cpu_us_per_lane_step_inner"] = 1e6 * v["inner_solves_cpu_s"] / lane_steps
    log(
        f"profile {name}: Tsit5 steps/trial mean {total.mean():.0f}, max {total.max()}; "
        f"vmap lane efficiency {out['vmap_lane_efficiency']:.2f}"
    )
    # 7 field evaluations per Tsit5 step (6 stages, FSAL, and the folded event's one)
    # against the float64 matmul peak measured now (benchmarks/_peak.py).
    x_one = x0[0]
    _, v0, a0 = pushjax.finger_motion(push, 0.0)
    mode = pushjax.select_mode(system, x_one, v0, a0)
    field_flop = _peak.flops(lambda y: pushjax.mode_vector_field(system, mode, y, v0, a0)[0], x_one)
    peak = _peak.matmul_peak()
    wall_one = one_device[0]
    wall_vmap = _best_time(sim, _on_devices(states), repeats=1)[0]

    def batch(x):
        return pushjax.simulate_batch(
            system,
            push,
            x,
            DURATION,
            num_samples=NUM_SAMPLES,
            rtol=tol,
            atol=tol,
            max_steps=args.max_steps,
            chunk=args.chunk or None,
        )

    jax.block_until_ready(batch(np.asarray(states)))  # compiles
    wall = _best_time(batch, np.asarray(states), repeats=1)[0]
    log(
        f"profile {name}: N={n}: {wall_vmap:.2f} s wall for the vmap sharded over "
        f"{len(jax.devices())} devices, {wall:.2f} s for simulate_batch (chunk "
        f"{args.chunk or None}): {wall_one / wall:.2f}x one device"
    )
    useful, fraction = _peak.fraction_of_peak(field_flop, 7 * steps.sum(), wall, peak)
    out.update(
        wall_s_one_device=wall_one,
        wall_s_sharded=wall_vmap,
        wall_s_simulate_batch=wall,
        devices=len(jax.devices()),
        field_flop_per_evaluation=field_flop,
        matmul_peak_gflop_s=peak / 1e9,
        useful_gflop_s=useful / 1e9,
        fraction_of_peak=fraction,
    )
    log(
        f"profile {name}: the field is {field_flop:.0f} FLOP per evaluation; simulate does "
        f"{useful / 1e9:.3f} GFLOP/s of it, {100 * fraction:.2f}% of the float64 matmul peak "
        f"({peak / 1e9:.1f} GFLOP/s, measured now)"
    )
    friction = out["friction_us_per_eval_batched_1000"]["support_friction"]
    for label, v in variants.items():
        # A Tsit5 step evaluates the field 6 times (FSAL) and the folded event once.
        share = 7 * friction / v["cpu_us_per_lane_step_inner"]
        v["friction_share_of_inner_step"] = share
        log(
            f"profile {name}:   {label}: {v['cpu_us_per_lane_step_simulate']:.0f} CPU us per "
            f"lane-step in simulate, {v['cpu_us_per_lane_step_inner']:.0f} in the inner "
            f"solves alone, of which support friction (7 evaluations) ~{100 * share:.0f}%"
        )
    return out


# ------------------------------------------------------------------------------ report
def _gb(nbytes) -> str:
    """Bytes as GB for the table; "-" where not measured (simulate_batch's runs)."""
    return "-" if nbytes is None else f"{nbytes / 1e9:.2f}"


def table(results) -> str:
    lines = []
    for name, res in results["contacts"].items():
        acc = res["accuracy"]
        sp = res["scipy"]
        best = max(sp.values(), key=lambda r: r["throughput_cpu"])
        tol_j = acc["chosen_tolerance"]["pushjax"]
        err_j = acc["errors_at_chosen"]["pushjax"]
        lines.append(
            f"{name}: pushjax tol {tol_j:.0e} (max|du| {err_j['u_error']:.1e} cm, "
            f"max|d t_end| {err_j['end_time_error']:.1e} s)"
        )
        for m, r in sp.items():
            e = acc["errors_at_chosen"][m]
            lines.append(
                f"  SciPy {m} tol {r['tolerance']:.0e} (max|du| {e['u_error']:.1e} cm, "
                f"max|d t_end| {e['end_time_error']:.1e} s) on {r['trials']} trials: "
                f"{r['throughput']:.2f} push-s/s wall, {r['throughput_cpu']:.2f} per CPU-s; "
                f"{r['mean_nfev']:.0f} RHS evals/trial, {r['cpu_us_per_rhs_eval']:.0f} CPU us each"
                + (
                    " (runs before and after pushjax: "
                    + ", ".join(f"{x:.2f}" for x in r["throughput_runs"])
                    + " push-s/s)"
                    if "throughput_runs" in r
                    else ""
                )
            )
        lines.append(
            f"  {'N':>6} {'compile s':>9} {'temp GB':>7} {'wall s':>8} {'CPU s':>8} "
            f"{'push-s':>8} {'push-s/s':>9} {'/CPU-s':>8} {'x' + best['method']:>8} "
            f"{'x(CPU)':>7}  outcomes"
        )
        for r in res["pushjax"]:
            outcomes = ", ".join(f"{k} {v}" for k, v in r["outcomes"].items() if v)
            lines.append(
                f"  {r['N']:>6} {r['compile_s']:>9.1f} {_gb(r.get('temp_bytes')):>7} "
                f"{r['wall_s']:>8.3f} {r['cpu_s']:>8.3f} {r['push_seconds']:>8.1f} "
                f"{r['throughput']:>9.1f} {r['throughput_cpu']:>8.1f} "
                f"{r['throughput'] / best['throughput']:>8.1f} "
                f"{r['throughput_cpu'] / best['throughput_cpu']:>7.1f}  {outcomes}"
            )
        prev = res.get("previous")
        if prev:
            lines.append(
                f"  previous version {prev['revision']} ({prev['commit'][:10]}), same trials "
                "and tolerance:"
            )
            for r, p in zip(res["pushjax"], prev["runs"], strict=True):
                lines.append(
                    f"  {p['N']:>6} compile {p['compile_s']:.1f} s, {p['throughput']:.1f} "
                    f"push-s/s wall, {p['throughput_cpu']:.1f} per CPU-s; now "
                    f"{r['throughput'] / p['throughput']:.2f}x (wall), "
                    f"{r['throughput_cpu'] / p['throughput_cpu']:.2f}x (CPU)"
                )
    lines += [
        "push-s/s: simulated push-seconds (each trial up to its end_time) per wall-second;",
        "/CPU-s: per CPU-second of this process (all threads), less sensitive to other load.",
        "x<method>: pushjax over the faster SciPy method (wall and CPU). SciPy ran on a",
        "subset of the trials; its throughput is a rate per push-second, so it compares",
        "at every N. Load average during the run: "
        + ", ".join(f"{x:.1f}" for x in results.get("load_average", [])),
    ]
    return "\n".join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="1,100,10000", help="batch sizes N, comma-separated")
    parser.add_argument("--out", help="output directory (default benchmarks/results)")
    add_quick(parser, "N = 4, SciPy on 2 trials, 3 tolerances")
    parser.add_argument("--scipy-trials", type=int, default=30)
    parser.add_argument("--check-trials", type=int, default=5, help="trials for the accuracy check")
    parser.add_argument("--target-error", type=float, default=1e-7, help="max |u - u_ref|, cm")
    parser.add_argument("--scipy-methods", default=",".join(SCIPY_METHODS))
    parser.add_argument("--contacts", default=",".join(CONTACTS))
    parser.add_argument(
        "--max-steps",
        type=int,
        default=4096,
        help="simulate's max_steps in the timed runs (default 4096, simulate's own)",
    )
    parser.add_argument("--repeats", type=int, default=3, help="timed runs (N <= 1000)")
    parser.add_argument(
        "--chunk",
        type=int,
        default=500,
        help="trials each device runs at a time (pushjax.simulate_batch's chunk); 0: one "
        "vmapped batch (jax.vmap(simulate), sharded)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--profile", action="store_true", help="measure what bounds pushjax")
    parser.add_argument("--profile-n", type=int, default=1000, help="batch size to profile")
    parser.add_argument("--profile-contacts", default="frictionless")
    parser.add_argument(
        "--previous", metavar="REV", help="also time pushjax at this git revision (e.g. HEAD~1)"
    )
    # Internal, for --previous: time pushjax only, at this tolerance.
    parser.add_argument("--time-only", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--tolerance", type=float, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    from _previous import check_revision

    check_revision(parser, args.previous)
    sizes = [int(s) for s in args.sizes.split(",")]
    args.grid = TOLERANCE_GRID
    if args.quick:
        sizes = [4]
        args.scipy_trials, args.check_trials, args.profile_n = 2, 1, 8
        args.repeats, args.grid = 1, (1e-6, 1e-8, 1e-10)
    args.scipy_methods = args.scipy_methods.split(",")
    out_dir = quick_out_dir(args, Path(__file__).resolve().parent / "results", "simulate")

    results = {
        "scene": {
            "vertices": VERTICES,
            "edge": EDGE,
            "finger_radius": FINGER_RADIUS,
            "support_mu": SUPPORT_MU,
            "finger_velocity": FINGER_VELOCITY,
            "finger_acceleration": FINGER_ACCELERATION,
            "duration": DURATION,
            "u0": f"uniform in the middle {MIDDLE:.0%} of the edge, seed {args.seed}",
            "num_samples": NUM_SAMPLES,
            "max_steps": args.max_steps,
        },
        "target_error_cm": args.target_error,
        "reference": REFERENCE,
        "machine": {
            "platform": platform.platform(),
            "cpu_model": cpu_model(),
            "cpu_count": os.cpu_count(),
            "devices": len(jax.devices()),
            "jax": jax.__version__,
            "jax_backend": jax.default_backend(),
            "pushjax": pushjax.__file__,
            "pushjax_source": _source_version(),
        },
        "pushjax_file": pushjax.__file__,
        "contacts": {},
    }
    log(
        f"{cpu_model()}, {os.cpu_count()} cores; "
        f"devices: {len(jax.devices())} x {jax.devices()[0].device_kind} "
        f"({jax.default_backend()}), XLA_FLAGS {os.environ.get('XLA_FLAGS', '')!r}"
    )
    log(f"sizes {sizes}, SciPy on {args.scipy_trials} trials, target |du| {args.target_error}")
    # One draw for every use (a --time-only run of --previous makes the same one), so
    # the same trials everywhere.
    count = max(max(sizes), args.scipy_trials)
    if args.time_only:
        for name in args.contacts.split(","):
            system, push = make_scene(CONTACTS[name])
            states = draw_initial_states(system, push, count, args.seed)
            tol = args.tolerance
            runs = [time_pushjax(name, system, push, states[:n], tol, args) for n in sizes]
            results["contacts"][name] = {"pushjax": runs}
        (out_dir / "simulate.json").write_text(json.dumps(results, indent=1, default=float))
        return
    for name in args.contacts.split(","):
        system, push = make_scene(CONTACTS[name])
        states = draw_initial_states(system, push, count, args.seed)
        acc = match_accuracy(name, system, push, states[: args.check_trials], args)
        res = {"accuracy": acc, "scipy": {}, "pushjax": []}
        for method in args.scipy_methods:
            tol = acc["chosen_tolerance"][method]
            res["scipy"][method] = time_scipy(
                name, system, push, states[: args.scipy_trials], tol, method
            )
            r = res["scipy"][method]
            log(
                f"{name}: SciPy {method}: {r['throughput']:.2f} push-s/s wall, "
                f"{r['throughput_cpu']:.2f} per CPU-s"
            )
        best = max(res["scipy"].values(), key=lambda r: r["throughput_cpu"])
        tol = acc["chosen_tolerance"]["pushjax"]
        for n in sizes:
            res["pushjax"].append(time_pushjax(name, system, push, states[:n], tol, args))
        # SciPy's rate drifts with the machine (2x between runs here): time its best
        # method again after pushjax, and compare with both runs together.
        before = best
        after = time_scipy(
            name, system, push, states[: args.scipy_trials], before["tolerance"], before["method"]
        )
        best = _combined(before, after)
        res["scipy"][best["method"]] = best
        log(
            f"{name}: SciPy {best['method']}: {before['throughput']:.2f} push-s/s before "
            f"pushjax, {after['throughput']:.2f} after"
        )
        for r in res["pushjax"]:
            log(
                f"{name}: pushjax N={r['N']}: compile {r['compile_s']:.1f} s, "
                f"{r['throughput']:.1f} push-s/s wall = "
                f"{r['throughput'] / best['throughput']:.1f}x SciPy {best['method']} "
                f"({r['throughput'] / before['throughput']:.1f}x-"
                f"{r['throughput'] / after['throughput']:.1f}x of each run), "
                f"{r['throughput_cpu']:.1f} per CPU-s = "
                f"{r['throughput_cpu'] / best['throughput_cpu']:.1f}x"
            )
        if args.previous:
            res["previous"] = time_previous(args.previous, name, tol, sizes, args)
            for r, p in zip(res["pushjax"], res["previous"]["runs"], strict=True):
                log(
                    f"{name}: N={r['N']}: {r['throughput'] / p['throughput']:.2f}x the previous "
                    f"version (wall), {r['throughput_cpu'] / p['throughput_cpu']:.2f}x (CPU)"
                )
        if args.profile and name in args.profile_contacts.split(","):
            res["profile"] = profile(name, system, push, states[: args.profile_n], tol, args)
        results["contacts"][name] = res
        (out_dir / "simulate.json").write_text(json.dumps(results, indent=1, default=float))
    results["load_average"] = list(os.getloadavg())
    goals = Targets(args.quick)
    for name, res in results["contacts"].items():
        agreement = res["accuracy"]["agreement_at_1e-12"]
        goals.check(
            f"model agreement, {name}",
            agreement["u_error"] <= args.target_error and agreement["outcomes_match"],
            f"max |du| {agreement['u_error']:.2e} cm <= {args.target_error:g}, outcomes "
            f"match {agreement['outcomes_match']}",
            "pushjax at 1e-12 and SciPy DOP853 at 1e-13 integrate the same model",
            quick=True,
        )
    results["targets"] = goals.rows()
    text = table(results) + "\n\n" + goals.report()
    print(text, flush=True)
    (out_dir / "simulate.json").write_text(json.dumps(results, indent=1, default=float))
    (out_dir / "simulate.txt").write_text(text + "\n")
    log(f"wrote {out_dir / 'simulate.json'} and {out_dir / 'simulate.txt'}")
    _write_results_page(results, page_dir(args, out_dir))
    return goals.exit_code()


def _write_results_page(results, directory=None) -> None:
    sections = []
    for name, res in results["contacts"].items():
        acc, sp = res["accuracy"], res["scipy"]
        best = max(sp.values(), key=lambda r: r["throughput_cpu"])
        codes = ["pushjax", *sp]
        accuracy = md_table(
            ["code", "tolerance", "max |u - u_ref| (cm)", "max |t_end - ref| (s)", "push-s/s"],
            [
                [
                    c,
                    f"{acc['chosen_tolerance'][c]:.0e}",
                    acc["errors_at_chosen"][c]["u_error"],
                    acc["errors_at_chosen"][c]["end_time_error"],
                    None if c == "pushjax" else sp[c]["throughput"],
                ]
                for c in codes
            ],
        )
        runs = md_table(
            [
                "N",
                "compile (s)",
                "wall (s)",
                "CPU (s)",
                "push-s/s",
                "per CPU-s",
                f"× SciPy {best['method']} (wall)",
                "× (CPU)",
                "outcomes",
            ],
            [
                [
                    r["N"],
                    r["compile_s"],
                    r["wall_s"],
                    r["cpu_s"],
                    r["throughput"],
                    r["throughput_cpu"],
                    r["throughput"] / best["throughput"],
                    r["throughput_cpu"] / best["throughput_cpu"],
                    ", ".join(f"{k} {v}" for k, v in r["outcomes"].items() if v),
                ]
                for r in res["pushjax"]
            ],
        )
        body = f"Matched accuracy (each code at its loosest passing tolerance):\n\n{accuracy}"
        body += f"\n\nBatched `pushjax.simulate`:\n\n{runs}"
        profile = res.get("profile")
        if profile:
            scalars = [[k, v] for k, v in profile.items() if isinstance(v, int | float)]
            body += "\n\nWhat bounds it:\n\n" + md_table(["measure", "value"], scalars)
        sections.append((f"{name.capitalize()} contact", body))
    scene = results["scene"]
    write_page(
        "simulate",
        "Batched simulation against SciPy",
        sections,
        summary=(
            f"N vmapped pushes of {scene['duration']} s (the heptagon, support μ = "
            f"{scene['support_mu']}, finger at 5 cm/s north accelerating 10 cm/s² for 0.5 s) "
            "against a SciPy `solve_ivp` port of the same model "
            "(`benchmarks/_scipy_reference.py`), each at the loosest tolerance whose error "
            f"in u is below {results['target_error_cm']:g} cm against DOP853 at 1e-13. "
            "push-s/s: simulated push-seconds (each trial up to its end) per wall-second; "
            "per CPU-s: per CPU-second of this process, less sensitive to other load."
        ),
        directory=directory,
    )


if __name__ == "__main__":
    raise SystemExit(main())
