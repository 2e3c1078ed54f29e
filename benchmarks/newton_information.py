"""How much one window of contact angles says about the state: the Cramér–Rao bound.

    python benchmarks/newton_information.py [--noise 0.5] [--windows 0.05,0.1,0.3]
        [--contacts frictionless,rolling] [--out results/bench_newton] [--quick]

For Table 1's object and push (5 cm/s north, no acceleration), starting at rest
relative to the finger at `u0`, the window problem of the Newton estimator at a
window start `t0` has the Fisher information `JᵀJ / σ²` (i.i.d. Gaussian noise of σ on
s, `J = ∂s(t_i)/∂x(t0)` from `jax.jacfwd` through the window solve). The standard
deviation `σ [(JᵀJ)⁻¹]^{1/2}` of any unbiased estimate from that window alone is printed
for `u` (cm) and `ω` (rad/s), for the full window state (the moving window) and, at
t0 = 0, for `u₀` alone with `s₀` (the initial-pose problem, at rest relative to the
finger). Written to `DIR/bench_newton_information.json` and `.txt`, and as a page of the
documentation site, `docs/results/newton_information.md`.

Checks (exit code 1 when one fails, in quick runs too): every standard deviation is
finite and positive (the window's information matrix is invertible: the state is
observable from one window), and none grows with the window length at the same u₀,
t₀ and problem (a longer window adds samples, so JᵀJ only grows, in the PSD order).

`--quick`: frictionless contact, one window of 0.05 s, u₀ = 1 cm; outputs and the page
to `--out` (default a temporary directory).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import _pushjax_cli

# The console script's XLA setting, before JAX starts (docs: "Compiling faster on CPU").
_pushjax_cli.configure_xla()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import pushjax  # noqa: E402
from pushjax._estimators._newton import rest_state, window_residual  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _quick import Targets, add_quick, out_dir, page_dir  # noqa: E402
from _results_page import table, write_page  # noqa: E402


def _std(jac, sigma):
    cov = sigma**2 * np.linalg.inv(np.asarray(jac.T @ jac))
    return np.sqrt(np.diag(cov))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--noise", type=float, default=0.5, help="sensor noise, degrees")
    p.add_argument("--windows", help="window lengths, s (default 0.05,0.1,0.3)")
    p.add_argument("--u0", help="initial contacts, cm (default 1.0,-2.0,2.0)")
    p.add_argument("--contacts", help="default frictionless,rolling")
    p.add_argument("--start", type=float, default=0.2, help="a later window start, s")
    p.add_argument("--out", help="output directory (default results/bench_newton)")
    add_quick(p, "frictionless, one 0.05 s window, u0 = 1 cm")
    args = p.parse_args(argv)
    full = {"windows": "0.05,0.1,0.3", "u0": "1.0,-2.0,2.0", "contacts": "frictionless,rolling"}
    quick = {"windows": "0.05", "u0": "1.0", "contacts": "frictionless"}
    for key, value in (quick if args.quick else full).items():
        if getattr(args, key) is None:
            setattr(args, key, value)
    out = out_dir(args, "results/bench_newton", "newton_information")
    push = pushjax.Push([0.0, 5.0])
    rows = []
    for contact in args.contacts.split(","):
        system = pushjax.table1_system(contact)
        sigma = float(system.finger_radius) * math.radians(args.noise)
        for window in (float(w) for w in args.windows.split(",")):
            est = pushjax.NewtonEstimator(system, push, window=window)
            m = est.window + 1
            valid = jnp.ones(m, bool)
            zeros = jnp.zeros(m)

            @jax.jit
            def jac_state(x, j, est=est, valid=valid, zeros=zeros):
                return jax.jacfwd(lambda y: window_residual(est, y, j, zeros, valid)[0])(x)

            @jax.jit
            def jac_pose(q, est=est, valid=valid, zeros=zeros):
                def r(q):
                    x = rest_state(est, q[0], q[1])
                    return window_residual(est, x, 0, zeros, valid)[0]

                return jax.jacfwd(r)(q)

            for u0 in (float(u) for u in args.u0.split(",")):
                x0 = pushjax.initial_state(system, push, contact=u0, normal_angle=math.pi / 2)
                j = round(args.start * est.sample_rate)
                traj = pushjax.simulate(system, push, x0, args.start, num_samples=j + 1)
                x_later = jnp.array([traj.s[-1], traj.u[-1], traj.omega[-1], traj.v_T[-1]])
                for t0, x in [(0.0, x0), (args.start, x_later)]:
                    std = _std(jac_state(x[: est.order], round(t0 * est.sample_rate)), sigma)
                    rows.append(
                        {
                            "contact": contact,
                            "window": window,
                            "u0": u0,
                            "t0": t0,
                            "problem": "window state",
                            "std_u": float(std[1]),
                            "std_omega": float(std[2]),
                        }
                    )
                std = _std(jac_pose(jnp.array([x0[0], u0])), sigma)
                rows.append(
                    {
                        "contact": contact,
                        "window": window,
                        "u0": u0,
                        "t0": 0.0,
                        "problem": "initial pose",
                        "std_u": float(std[1]),
                        "std_omega": None,
                    }
                )
    lines = [
        f"sensor noise {args.noise}° on a 1 cm finger; std of an unbiased estimate",
        f"{'contact':12} {'window':>6} {'u0':>5} {'t0':>4} {'problem':13} "
        f"{'std u (cm)':>10} {'std ω':>8}",
    ]
    for r in rows:
        om = "-" if r["std_omega"] is None else f"{r['std_omega']:.3f}"
        lines.append(
            f"{r['contact']:12} {r['window']:>6g} {r['u0']:>5g} {r['t0']:>4g} "
            f"{r['problem']:13} {r['std_u']:>10.3f} {om:>8}"
        )
    goals = Targets(args.quick)
    stds = [r[k] for r in rows for k in ("std_u", "std_omega") if r[k] is not None]
    goals.check(
        "finite",
        all(np.isfinite(stds)) and min(stds) > 0,
        f"{len(stds)} standard deviations, smallest {min(stds):.3g}",
        "one window's information matrix is invertible (observable from one window)",
        quick=True,
    )
    grows = []
    for r in rows:
        for q in rows:
            same = all(r[k] == q[k] for k in ("contact", "u0", "t0", "problem"))
            if same and q["window"] > r["window"]:
                for k in ("std_u", "std_omega"):
                    if r[k] is not None and q[k] > r[k] * (1 + 1e-9):
                        grows.append((r["contact"], r["u0"], r["t0"], r["problem"], k))
    goals.check(
        "monotone",
        not grows,
        "no std grows with the window" if not grows else f"grows at {grows}",
        "a longer window adds samples: JᵀJ grows in the PSD order",
        quick=True,
    )
    lines += ["", goals.report()]
    text = "\n".join(lines)
    print(text)
    (out / "bench_newton_information.json").write_text(json.dumps(rows, indent=2))
    (out / "bench_newton_information.txt").write_text(text + "\n")
    write_page(
        "newton_information",
        "Newton estimator: the Cramér–Rao bound of one window",
        [
            (
                "Standard deviation of an unbiased estimate",
                table(
                    [
                        "contact",
                        "window (s)",
                        "u₀ (cm)",
                        "t₀ (s)",
                        "problem",
                        "std u (cm)",
                        "std ω (rad/s)",
                    ],
                    [
                        [
                            r["contact"],
                            r["window"],
                            r["u0"],
                            r["t0"],
                            r["problem"],
                            r["std_u"],
                            r["std_omega"],
                        ]
                        for r in rows
                    ],
                ),
            )
        ],
        summary=f"Sensor noise {args.noise}° per sample at 2000 Hz on a 1 cm finger; Table "
        "1's object and push (5 cm/s north, no acceleration), starting at rest relative to "
        "the finger. `window state`: the full state at the window start; `initial pose`: "
        "u₀ and s₀ alone at t₀ = 0.",
        directory=page_dir(args, out),
    )
    return goals.exit_code()


if __name__ == "__main__":
    raise SystemExit(main())
