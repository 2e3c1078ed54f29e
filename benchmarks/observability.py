"""The observability codistribution and its rank at 10⁵ states: pushjax against sympy.

The system is the paper's frictionless 6-state system with μ = 0 (support friction
off), on the heptagon of `pushjax demo`, with the corrected drift. The matrix is the
codistribution of all words of length <= `--order` (default 3: 120 rows × 6) at
`--states` random states (default 10⁵) on the contact edge, |ω| <= 4 rad/s,
velocities <= 10 cm/s.

- **pushjax**: `jax.jit(jax.vmap(...))` of `pushjax.observability_codistribution`
  and `pushjax.observability_rank` (scaled SVD), in one program. Compile time is
  reported apart from the run time.
- **reference**: sympy builds the same system from the Model page's equations, its Lie
  derivatives and their Jacobian symbolically, and `sympy.lambdify` (numpy, with
  common-subexpression elimination) evaluates the matrix on the same states; numpy's
  batched SVD gives the singular values and the rank with the same scaling and
  tolerance rule. The symbolic build and lambdify time is reported apart.

Both evaluate in chunks of `--chunk` states (default 10⁴) to bound memory. Printed:
times, the speed ratio (reference / pushjax), the largest absolute and relative
matrix difference, the largest difference of normalised singular values, and rank
agreement. Results go to `--out` (default `benchmarks/results/observability.txt`) and to
a page of the documentation site, `docs/results/observability.md`.

Checks (exit code 1 when one fails, in quick runs too): the ranks agree at every
state, and the matrices agree to 1e-8 relative to 1 + |entry| (both are float64
evaluations of the same closed form; the differences seen are round-off).

Run: `python benchmarks/observability.py` (or `--states 10000` for a shorter run);
`--quick`: 200 states in two chunks at order 2, outputs (the report and the page) to
`--out` (a directory; default a temporary one).
"""

from __future__ import annotations

import argparse
import itertools
import platform
import sys
import time
from pathlib import Path

import _pushjax_cli

# The console script's XLA setting, before JAX starts (docs: "Compiling faster on CPU").
_pushjax_cli.configure_xla()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import sympy as sp  # noqa: E402

import pushjax  # noqa: E402
from pushjax import PAPER_HEPTAGON  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _quick import Targets, add_quick, out_file  # noqa: E402
from _results_page import table, write_page  # noqa: E402

#: The largest matrix difference relative to 1 + |entry| the check accepts.
MATRIX_RTOL = 1e-8


def sympy_reference(r, d, rho, order):
    """Lambdified (states -> (R, 6) codistribution) of the Model page's μ = 0 system."""
    x = sp.symbols("s u omega v_T v_FT v_FN", real=True)
    s, u, w, vT, vFT, vFN = x
    D = u**2 + rho**2
    K0 = -2 * w * (vT - vFT) + (r + d) * w**2
    fields = [
        sp.Matrix(
            [r * w, vT - vFT - (r + d) * w, u * K0 / D, w * (u * w + vFN), w * vFN, -w * vFT]
        ),
        sp.Matrix([0, 0, 0, 0, 1, 0]),
        sp.Matrix([0, 0, -u / D, 0, 0, 1]),
    ]
    X = sp.Matrix(x)
    table = {(): [s, vFT, vFN]}
    rows = list(table[()])
    for k in range(1, order + 1):
        for word in itertools.product(range(3), repeat=k):
            table[word] = [
                (sp.Matrix([h]).jacobian(X) * fields[word[0]])[0] for h in table[word[1:]]
            ]
            rows.extend(table[word])
    matrix = sp.Matrix(rows).jacobian(X)
    flat = list(matrix)
    fn = sp.lambdify(x, flat, "numpy", cse=True)
    shape = matrix.shape

    def evaluate(states):
        cols = fn(*states.T)
        n = states.shape[0]
        out = np.empty((n, len(flat)))
        for k, c in enumerate(cols):
            out[:, k] = c  # constants broadcast
        return out.reshape(n, *shape)

    return evaluate


def numpy_rank(matrix, row_scales, col_scales):
    scaled = matrix * row_scales[None, :, None] * col_scales[None, None, :]
    sv = np.linalg.svd(scaled, compute_uv=False)
    rtol = 1e3 * max(scaled.shape[1:]) * np.finfo(float).eps
    return np.sum(sv > rtol * sv[:, :1], axis=1), sv / sv[:, :1]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--states", type=int, help="default 100000; quick 200")
    parser.add_argument("--chunk", type=int, help="default 10000; quick 100")
    parser.add_argument("--order", type=int, help="default 3; quick 2")
    parser.add_argument(
        "--out", help="report file (default benchmarks/results/observability.txt) or directory"
    )
    add_quick(parser, "200 states, order 2")
    args = parser.parse_args(argv)
    defaults = {"states": 200, "chunk": 100, "order": 2} if args.quick else {}
    defaults = {"states": 100_000, "chunk": 10_000, "order": 3, **defaults}
    for key, value in defaults.items():
        if getattr(args, key) is None:
            setattr(args, key, value)
    out = out_file(args, "benchmarks/results/observability.txt", "observability.txt")

    system = pushjax.PushSystem(PAPER_HEPTAGON, edge=0, finger_radius=1.0, support_mu=0.0)
    model = pushjax.frictionless_contact_system(system)
    r, d, rho = (float(a) for a in (system.finger_radius, system.d, system.rho))
    rng = np.random.default_rng(0)
    n = args.states
    states = np.stack(
        [
            rng.uniform(-3, 3, n),
            rng.uniform(float(system.u_lo), float(system.u_hi), n),
            rng.uniform(-4, 4, n),
            *(rng.uniform(-10, 10, n) for _ in range(3)),
        ],
        axis=-1,
    )
    chunk = min(args.chunk, n)
    chunks = [states[i : i + chunk] for i in range(0, n, chunk)]
    rows = pushjax.codistribution_row_scales(model, args.order)

    @jax.jit
    def run(m, xs):
        def one(x):
            matrix = pushjax.observability_codistribution(m, x, args.order)
            return matrix, pushjax.observability_rank(matrix, rows, m.state_scales)

        return jax.vmap(one)(xs)

    t0 = time.perf_counter()
    compiled = run.lower(model, jnp.asarray(chunks[0])).compile()
    t_compile = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax_out = [jax.block_until_ready(compiled(model, jnp.asarray(c))) for c in chunks]
    t_jax = time.perf_counter() - t0

    t0 = time.perf_counter()
    reference = sympy_reference(r, d, rho, args.order)
    t_build = time.perf_counter() - t0
    t0 = time.perf_counter()
    ref_out = []
    for c in chunks:
        m = reference(c)
        ref_out.append((m, *numpy_rank(m, np.asarray(rows), np.asarray(model.state_scales))))
    t_ref = time.perf_counter() - t0

    abs_diff, rel_diff, sv_diff, rank_agree, ranks = 0.0, 0.0, 0.0, 0, []
    for (m, rep), (m_ref, rank_ref, nsv_ref) in zip(jax_out, ref_out, strict=True):
        m = np.asarray(m)
        err = np.abs(m - m_ref)
        abs_diff = max(abs_diff, float(err.max()))
        rel_diff = max(rel_diff, float((err / (1.0 + np.abs(m_ref))).max()))
        sv_diff = max(
            sv_diff, float(np.abs(np.asarray(rep.normalised_singular_values) - nsv_ref).max())
        )
        rank_agree += int(np.sum(np.asarray(rep.rank) == rank_ref))
        ranks.append(np.asarray(rep.rank))
    ranks = np.concatenate(ranks)
    shape = jax_out[0][0].shape[1:]
    lines = [
        "observability codistribution benchmark (frictionless, mu = 0, corrected drift)",
        f"machine: {platform.processor() or platform.machine()}, jax {jax.__version__} "
        f"on {jax.devices()[0].platform}, sympy {sp.__version__}",
        f"states: {n} in chunks of {chunk}; order {args.order}: matrix {shape[0]} x {shape[1]}",
        "",
        f"{'':28s}{'time (s)':>12s}{'states/s':>14s}",
        f"{'pushjax compile':28s}{t_compile:12.2f}",
        f"{'pushjax run (matrix+rank)':28s}{t_jax:12.3f}{n / t_jax:14.4g}",
        f"{'sympy build + lambdify':28s}{t_build:12.2f}",
        f"{'sympy run (matrix+rank)':28s}{t_ref:12.3f}{n / t_ref:14.4g}",
        "",
        f"speed ratio (sympy run / pushjax run): {t_ref / t_jax:.3g}",
        f"largest |difference| of the matrices: {abs_diff:.3g} "
        f"(relative to 1 + |entry|: {rel_diff:.3g})",
        f"largest difference of normalised singular values: {sv_diff:.3g}",
        f"ranks agree on {rank_agree} of {n} states; pushjax ranks: "
        + ", ".join(f"{k}: {c}" for k, c in enumerate(np.bincount(ranks)) if c),
    ]
    goals = Targets(args.quick)
    goals.check(
        "ranks agree",
        rank_agree == n,
        f"{rank_agree} of {n}",
        "same matrix, same scaling and tolerance rule",
        quick=True,
    )
    goals.check(
        "matrices agree",
        rel_diff <= MATRIX_RTOL,
        f"{rel_diff:.3g} <= {MATRIX_RTOL:g}",
        "two float64 evaluations of the same closed form differ by round-off",
        quick=True,
    )
    lines += ["", goals.report()]
    text = "\n".join(lines)
    print(text)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text + "\n")
    print(f"-> {out}")
    write_page(
        "observability",
        "Observability codistribution: pushjax against sympy",
        [
            (
                "Times",
                table(
                    ["step", "time (s)", "states/s"],
                    [
                        ["pushjax compile", t_compile, None],
                        ["pushjax run (matrix + rank)", t_jax, n / t_jax],
                        ["sympy build + lambdify", t_build, None],
                        ["sympy run (matrix + rank)", t_ref, n / t_ref],
                    ],
                ),
            ),
            (
                "Agreement",
                table(
                    ["measure", "value"],
                    [
                        ["speed ratio (sympy run / pushjax run)", t_ref / t_jax],
                        ["largest |difference| of the matrices", abs_diff],
                        ["largest difference relative to 1 + |entry|", rel_diff],
                        ["largest difference of normalised singular values", sv_diff],
                        ["states where the ranks agree", f"{rank_agree} of {n}"],
                        [
                            "pushjax ranks",
                            ", ".join(f"{k}: {c}" for k, c in enumerate(np.bincount(ranks)) if c),
                        ],
                    ],
                ),
            ),
        ],
        summary=f"The frictionless 6-state system (μ = 0, corrected drift) on the demo "
        f"heptagon: the codistribution of all words of length ≤ {args.order} "
        f"({shape[0]} × {shape[1]}) and its scaled rank at {n} random states, in chunks of "
        f"{chunk}; sympy {sp.__version__} lambdified (numpy, CSE) as the reference.",
        directory=out.parent if args.quick else None,
    )
    return goals.exit_code()


if __name__ == "__main__":
    raise SystemExit(main())
