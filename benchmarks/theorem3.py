"""Theorem 3 checked on dense samples, and the singular set of the GHO map.

**Codistribution.** For several polygons (edge 0 pushed, finger radius 1 cm), support
friction off (μ = 0) and on (μ = 0.3), and the corrected and printed drift fields,
the paper's frictionless 6-state system is tested at `--states` random states
(default 20 000; 2 000 with friction): s ∈ [-π, π] cm, u on the edge, |ω| ≤ 2V/ρ,
|v_T|, |v_FT|, |v_FN| ≤ 2V with V = 5 cm/s, plus a structured set that contains the
states where words of length ≤ 3 lose rank (u ∈ {0, ±ρ} ∩ edge, ω = 0, v_T = v_FT,
with v_FT, v_FN ∈ {0, ±V}). The rank is taken at order 3 (words of length ≤ 3);
states where it is below 6 are retested at order 4. Reported: the rank counts, the
smallest normalised singular value σ_min/σ_max of the scaled codistribution (at the
order that gave full rank), and the state where it occurs.

**GHO map** (frictionless, n = 4, unknowns (s, u, ω, v_T)), on the demo heptagon:
for u at five points of the edge and w = v_T - v_FT ∈ {±V, ±V/2} (v_FT = 0,
v_FN = -V, the finger pushing along N), the values of ω in |ω| <= 4V/ρ where the
determinant of the scaled ∂Φ/∂x changes sign. For μ = 0 they are compared with the
closed form det ∝ ω² Q(u, ω, w) (docs: Observability, "The GHO map"): singular at
ω = 0 (a double root, no sign change) and on the two cones w = λ±(u) ω (in brackets). Also
the GHO rank at ω = 0, v_T = v_FT, where the paper's pushes start.

Results go to `--out` (default `benchmarks/results/theorem3.txt`) and to a page of the
documentation site, `docs/results/theorem3.md`.
Run: `python benchmarks/theorem3.py`. `--quick` (a smoke run): the demo heptagon only,
100 random states (20 with friction) plus the structured set, 400 values of ω in the
GHO survey; the report and the page go to `--out` (a directory; default a temporary
one).

Check (exit code 1 when it fails, in quick runs too): with the corrected drift, the
rank is 6 at every state sampled (Theorem 3), at order 3 or else 4. The printed drift
is reported, not asserted.
"""

from __future__ import annotations

import argparse
import functools
import math
import sys
import time
from pathlib import Path

import _pushjax_cli

# The console script's XLA setting, before JAX starts (docs: "Compiling faster on CPU").
_pushjax_cli.configure_xla()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import pushjax  # noqa: E402
from pushjax import PAPER_HEPTAGON  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _quick import Targets, add_quick, out_file  # noqa: E402
from _results_page import code, table, write_page  # noqa: E402

POLYGONS = {
    "heptagon (demo)": PAPER_HEPTAGON,
    "heptagon 2": [[0, 0], [4, -0.5], [5.5, 1.5], [5, 4], [2, 5], [-1, 3.5], [-1.5, 1]],
    "rectangle 6x2": [[0, 0], [6, 0], [6, 2], [0, 2]],
    "triangle": [[0, 0], [5, 0], [1.5, 3.5]],
}
V = 5.0


def sample_states(system, n, seed):
    rng = np.random.default_rng(seed)
    rho = float(system.rho)
    cols = [
        rng.uniform(-math.pi, math.pi, n),
        rng.uniform(float(system.u_lo), float(system.u_hi), n),
        rng.uniform(-2 * V / rho, 2 * V / rho, n),
        *(rng.uniform(-2 * V, 2 * V, n) for _ in range(3)),
    ]
    random = np.stack(cols, axis=-1)
    lo, hi = float(system.u_lo), float(system.u_hi)
    us = [u for u in (0.0, -rho, rho, lo, hi) if lo <= u <= hi]
    special = [
        [0.3, u, 0.0, vft, vft, vfn] for u in us for vft in (0.0, V, -V) for vfn in (0.0, V, -V)
    ]
    return np.concatenate([random, np.array(special)])


@functools.cache
def batched_report(order):
    return jax.jit(
        jax.vmap(lambda m, x: pushjax.observability_report(m, x, order), in_axes=(None, 0))
    )


@functools.cache
def single_report(order):
    return jax.jit(lambda m, x: pushjax.observability_report(m, x, order))


def survey_codistribution(name, vertices, mu, drift, n, lines, records=None):
    system = pushjax.PushSystem(vertices, edge=0, finger_radius=1.0, support_mu=mu)
    model = pushjax.frictionless_contact_system(system, drift=drift)
    states = sample_states(system, n, seed=1)
    t0 = time.perf_counter()
    rep = batched_report(3)(model, jnp.asarray(states))
    rank = np.asarray(rep.rank)
    nsv = np.asarray(rep.normalised_singular_values[:, -1])
    counts3 = np.bincount(rank, minlength=7)
    deficient = np.flatnonzero(rank < 6)
    final_rank, final_nsv = rank.copy(), nsv.copy()
    if deficient.size:
        # Order 4 only where needed: one compile, evaluated state by state (few states).
        fn = batched_report(4) if mu == 0 else single_report(4)
        if mu == 0:
            rep4 = fn(model, jnp.asarray(states[deficient]))
            final_rank[deficient] = np.asarray(rep4.rank)
            final_nsv[deficient] = np.asarray(rep4.normalised_singular_values[:, -1])
        else:
            for i in deficient:
                r4 = fn(model, jnp.asarray(states[i]))
                final_rank[i] = int(r4.rank)
                final_nsv[i] = float(r4.normalised_singular_values[-1])
    worst = int(np.argmin(final_nsv))
    elapsed = time.perf_counter() - t0
    where = ", ".join(
        f"{k}={v:.4g}" for k, v in zip(("s", "u", "omega", "v_T", "v_FT", "v_FN"), states[worst])
    )
    head = f"{name:16s} mu={mu:<4} {drift:9s} states={len(states):6d} "
    head += f"order-3 ranks {dict((k, int(c)) for k, c in enumerate(counts3) if c)}"
    if deficient.size:
        values, counts = np.unique(final_rank[deficient], return_counts=True)
        head += f"; rank<6 at order 3: {deficient.size} -> order 4 ranks "
        head += str({int(k): int(c) for k, c in zip(values, counts, strict=True)})
    lines.append(head)
    lines.append(
        f"{'':16s} min sigma_min/sigma_max = {final_nsv[worst]:.3g} at ({where}), "
        f"rho={float(system.rho):.4g}, d={float(system.d):.4g}, "
        f"edge u in [{float(system.u_lo):.4g}, {float(system.u_hi):.4g}]  ({elapsed:.0f} s)"
    )
    print("\n".join(lines[-2:]), flush=True)
    if records is not None:
        records.append(
            {
                "polygon": name,
                "mu": mu,
                "drift": drift,
                "states": len(states),
                "deficient_order3": int(deficient.size),
                "final_ranks": {int(k): int(c) for k, c in enumerate(np.bincount(final_rank)) if c},
                "min_nsv": float(final_nsv[worst]),
                "where": where,
            }
        )
    return bool(np.all(final_rank == 6))


def cone_slopes(u, c, rho):
    """Roots λ± of Q(u, ω, λω)/ω² = 0: the μ = 0 GHO map is singular on w = λ± ω."""
    a = -8 * rho**2 * (rho**2 + u**2)
    b = c * (10 * rho**4 + 20 * rho**2 * u**2 - 6 * u**4)
    q0 = -3 * c**2 * rho**4 - 8 * c**2 * rho**2 * u**2 + 3 * c**2 * u**4
    q0 = q0 + 8 * rho**2 * u**2 * (rho**2 + u**2)
    disc = np.sqrt(b**2 - 4 * a * q0)
    return (-b + disc) / (2 * a), (-b - disc) / (2 * a)


def survey_gho(name, vertices, mu, drift, lines, samples=4000):
    """Zero crossings in ω of det(scaled ∂Φ/∂x) at a few u and w = v_T - v_FT."""
    system = pushjax.PushSystem(vertices, edge=0, finger_radius=1.0, support_mu=mu)
    model = pushjax.frictionless_contact_system(system, drift=drift)
    rho, r, d = float(system.rho), float(system.finger_radius), float(system.d)
    w_max = 4 * V / rho
    omega = np.linspace(-w_max, w_max, samples)  # an even count: ω = 0 is not a node
    us = np.linspace(float(system.u_lo), float(system.u_hi), 5)
    ws = (-V, -0.5 * V, 0.5 * V, V)
    fn = jax.jit(jax.vmap(lambda m, x: pushjax.gho_conditioning(m, x), in_axes=(None, 0)))
    t0, first = time.perf_counter(), len(lines)
    lines.append(
        f"{name} mu={mu} {drift}: omega where det dPhi/dx changes sign, |omega| <= "
        f"{w_max:.3g} rad/s (v_FT = 0, v_FN = -{V:g}); omega = 0 is a double root for mu = 0"
    )
    for u in us:
        row = []
        for w in ws:
            x = np.zeros((samples, 6))
            x[:, 1], x[:, 2], x[:, 3], x[:, 5] = u, omega, w, -V
            out = fn(model, jnp.asarray(x))
            det = np.asarray(out.determinant)
            k = np.flatnonzero(np.sign(det[1:]) != np.sign(det[:-1]))
            roots = omega[k] - det[k] * (omega[k + 1] - omega[k]) / (det[k + 1] - det[k])
            cell = ",".join(f"{z:.3g}" for z in roots) or "-"
            if mu == 0 and drift == "corrected":
                ref = [w / lam for lam in cone_slopes(u, r + d, rho) if abs(w / lam) <= w_max]
                cell += " [" + ",".join(f"{z:.3g}" for z in sorted(ref)) + "]"
            row.append(f"w={w:+.3g}: {cell}")
        lines.append(f"  u={u:+.3f}  " + "; ".join(row))
    if mu == 0 and drift == "corrected":
        lam = np.array(
            [cone_slopes(u, r + d, rho) for u in np.linspace(system.u_lo, system.u_hi, 201)]
        )
        lines.append(
            f"  [closed form: w = lambda omega, lambda+ in [{lam[:, 0].min():.3g}, "
            f"{lam[:, 0].max():.3g}] cm, lambda- in [{lam[:, 1].min():.3g}, "
            f"{lam[:, 1].max():.3g}] cm]"
        )
    at_rest = np.zeros((len(us), 6))
    at_rest[:, 1], at_rest[:, 5] = us, -V
    out = fn(model, jnp.asarray(at_rest))
    lines.append(
        f"  at omega = 0, v_T = v_FT: GHO rank {np.asarray(out.rank).tolist()} over u = "
        f"{np.round(us, 3).tolist()}, min sigma_min/sigma_max "
        f"{float(np.min(out.normalised_singular_values[:, -1])):.3g}  "
        f"({time.perf_counter() - t0:.0f} s)"
    )
    print("\n".join(lines[first:]), flush=True)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--states", type=int, default=20_000)
    parser.add_argument("--friction-states", type=int, default=2_000)
    add_quick(parser, "the demo heptagon, 100 states")
    parser.add_argument("--gho-only", action="store_true", help="only the GHO-map survey")
    parser.add_argument(
        "--out", help="report file (default benchmarks/results/theorem3.txt) or directory"
    )
    args = parser.parse_args(argv)
    out = out_file(args, "benchmarks/results/theorem3.txt", "theorem3.txt")
    polygons = dict(list(POLYGONS.items())[:1]) if args.quick else POLYGONS
    n0, n1 = (100, 20) if args.quick else (args.states, args.friction_states)
    samples = 400 if args.quick else 4000
    lines = ["Theorem 3: rank of the observability codistribution (order 3, then 4 where needed)"]
    all_full = True
    records = []
    for name, vertices in {} if args.gho_only else polygons.items():
        for mu, drift, n in [(0.0, "corrected", n0), (0.0, "printed", n0), (0.3, "corrected", n1)]:
            all_full &= survey_codistribution(name, vertices, mu, drift, n, lines, records)
    lines += ["", f"rank 6 everywhere sampled: {all_full}", "", "GHO map singular set"]
    gho_start = len(lines)
    for mu, drift in [(0.0, "corrected"), (0.0, "printed"), (0.3, "corrected")]:
        survey_gho("heptagon (demo)", PAPER_HEPTAGON, mu, drift, lines, samples)
    gho_lines = lines[gho_start:]
    goals = Targets(args.quick)
    corrected = [r for r in records if r["drift"] == "corrected"]
    short = [
        f"{r['polygon']} mu={r['mu']}" for r in corrected if set(r["final_ranks"]) != {6}
    ]
    if records:
        goals.check(
            "rank 6 (corrected drift)",
            not short,
            "everywhere sampled" if not short else "short of 6 in " + ", ".join(short),
            "Theorem 3: the state is observable from the contact (order <= 4)",
            quick=True,
        )
    lines += ["", goals.report()]
    print("\n" + goals.report(), flush=True)
    text = "\n".join(lines)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text + "\n")
    print(f"-> {out}")
    sections = []
    if records:
        rows = [
            [
                r["polygon"],
                r["mu"],
                r["drift"],
                r["states"],
                r["deficient_order3"],
                ", ".join(f"rank {k}: {c}" for k, c in r["final_ranks"].items()),
                r["min_nsv"],
                r["where"],
            ]
            for r in records
        ]
        header = [
            "polygon",
            "μ",
            "drift",
            "states",
            "rank < 6 at order 3",
            "final ranks",
            "min σ_min/σ_max",
            "where",
        ]
        sections.append(
            (
                "Rank of the codistribution",
                f"Rank 6 everywhere sampled: **{all_full}**. Words of length 3, then 4 "
                "where the rank fell short; velocities in cm/s, ω in rad/s, u in cm.\n\n"
                + table(header, rows),
            )
        )
    sections.append(
        (
            "Singular set of the GHO map",
            "Values of ω where det ∂Φ/∂x changes sign on lines of constant u and "
            "w = v_T − v_FT (in brackets: the closed-form cones, μ = 0 and the corrected "
            "drift only).\n\n" + code("\n".join(gho_lines)),
        )
    )
    write_page(
        "theorem3",
        "Theorem 3 on dense samples, and the GHO map's singular set",
        sections,
        summary="The paper's frictionless 6-state system on several polygons, with support "
        "friction off (μ = 0) and on (μ = 0.3), with the corrected and the printed drift.",
        directory=out.parent if args.quick else None,
    )
    return goals.exit_code()


if __name__ == "__main__":
    raise SystemExit(main())
