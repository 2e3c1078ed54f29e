"""What fraction of the machine's arithmetic peak a run reaches (issue 12, item 3).

- `matmul_peak()`: the float64 peak, measured in this process as the best rate of a
  jitted n×n matrix product (2n³ FLOP), which XLA runs on every core of the device.
- `flops(fn, *args)`: the floating-point operations of one call of `fn` at `args`, from
  XLA's cost analysis of the compiled program. A loop's body counts once, so count a
  vector field, not a solve, and multiply by the evaluations the run made.
- `fraction_of_peak(...)`: the useful arithmetic of a run (FLOP per evaluation × the
  evaluations its steps made) over its wall time, as a fraction of the peak.

The useful arithmetic leaves out the solver's own (step-size control, interpolation,
saving), which is small beside the vector field's: so the fraction says how far the
run is from being arithmetic-bound.
"""

from __future__ import annotations

import math
import time

import jax
import jax.numpy as jnp


def matmul_peak(n: int = 2048, repeats: int = 5) -> float:
    """The best float64 rate of `a @ b` with n×n operands, in FLOP/s (after a warm-up)."""
    key_a, key_b = jax.random.split(jax.random.PRNGKey(0))
    a = jax.random.normal(key_a, (n, n), jnp.float64)
    b = jax.random.normal(key_b, (n, n), jnp.float64)
    product = jax.jit(jnp.matmul)
    jax.block_until_ready(product(a, b))
    best = math.inf
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(product(a, b))
        best = min(best, time.perf_counter() - start)
    return 2.0 * n**3 / best


def flops(fn, *args) -> float:
    """FLOP of one call of `jax.jit(fn)(*args)`, by XLA's cost analysis (loops once)."""
    analysis = jax.jit(fn).lower(*args).compile().cost_analysis()
    if isinstance(analysis, list | tuple):  # older JAX: one dict per program
        analysis = analysis[0]
    return float(analysis.get("flops", math.nan))


def fraction_of_peak(flop_per_evaluation: float, evaluations: float, wall_s: float, peak: float):
    """`(useful FLOP/s, its fraction of peak)` of a run of `evaluations` field calls."""
    rate = flop_per_evaluation * evaluations / wall_s
    return rate, rate / peak
