r"""Nonlinear observability: the observation space, its codistribution, and its rank.

For $\dot x = f(x) + \sum_i a_i g_i(x)$, $y = h(x)$ (a `ControlAffineSystem`), the
*observation space* $\mathcal O$ is spanned by the outputs $h_j$ and all their
repeated Lie derivatives $L_{X_1} \cdots L_{X_k} h_j$ with $X_l \in \{f, g_1, \dots,
g_m\}$; the *observability codistribution* is $d\mathcal O(x) = \operatorname{span}
\{d\phi(x) : \phi \in \mathcal O\}$. By Hermann and Krener (the paper's Theorem 2),
$\dim d\mathcal O(x_0) = n$ implies local observability at $x_0$ (the *observability
rank condition*). Here $\mathcal O$ is truncated at words of length `order`, so a
full rank at some order proves the rank condition, and a deficit is a deficit of that
truncation only (raise `order` to check).

Everything is computed by composing `jax.linearize`/`jax.jacfwd`
(`pushjax.lie_derivative_tree`): no symbolic algebra. Functions are single-state and
pure; `jax.vmap` them over states and `jax.jit` the result once per system and order.

**The rank test** (`observability_rank`) works on a dimensionless matrix. With state
scales $X$, output scales $Y$, time scale $T$ and input scales $A_i$, the
substitution $x = X\tilde x$, $t = T\tilde t$, $a_i = A_i\tilde a_i$, $y = Y\tilde y$
maps the system to one whose codistribution is
$\tilde C = \operatorname{diag}(\text{row}) \, C \, \operatorname{diag}(X)$, where the
row of word $w$ on output $j$ is scaled by $\prod_{X_l\in w} c_l / Y_j$ with
$c_f = T$, $c_{g_i} = T A_i$. The singular values of $\tilde C$ are reported, and
normalised by the largest. The rank counts singular values above
$\sigma_{\max}\cdot$`rtol`, with the default `rtol` $= 10^3 \max(R, n)\,\varepsilon$
($\varepsilon$ the float64 machine epsilon, `R` rows): numpy's `matrix_rank` rule
with a thousandfold margin for the round-off of nested automatic derivatives.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._types import Array
from ._lie import lie_derivative_tree, lie_words
from ._systems import ControlAffineSystem

__all__ = [
    "ObservabilityReport",
    "codistribution_labels",
    "codistribution_row_scales",
    "observability_codistribution",
    "observability_rank",
    "observability_report",
    "observation_space",
]


class ObservabilityReport(NamedTuple):
    """The rank test of one (scaled) codistribution; fields get a leading batch axis
    under `vmap`.

    - `rank`: number of singular values above `tolerance`.
    - `dimension`: the number of states `n` (rank `n` = the rank condition holds).
    - `singular_values`: `(min(R, n),)` of the scaled matrix, descending.
    - `normalised_singular_values`: the same divided by the largest.
    - `tolerance`: the absolute threshold used, `rtol * singular_values[0]`.
    - `rtol`: the relative threshold.
    - `condition_number`: largest over smallest singular value (`inf` if the
      smallest is 0).
    """

    rank: Array
    dimension: Array
    singular_values: Array
    normalised_singular_values: Array
    tolerance: Array
    rtol: Array
    condition_number: Array


def default_rtol(num_rows: int, num_cols: int) -> float:
    """`1e3 · max(R, n) · eps`, the relative rank threshold used unless one is given."""
    return 1e3 * max(num_rows, num_cols) * float(np.finfo(np.float64).eps)


def observation_space(system: ControlAffineSystem, order: int):
    r"""Return `x -> (R,)`: the outputs and their Lie derivatives up to `order`.

    Row `k * p + j` is $L_{X_{i_1}} \cdots L_{X_{i_l}} h_j$ for the `k`-th word
    $(i_1, \dots, i_l)$ of `pushjax.lie_words(1 + m, order)` over the fields
    $(f, g_1, \dots, g_m)$ (index 0 is the drift), so $R = p \sum_{l \le K}(1+m)^l$.
    `codistribution_labels` names the rows.

    **Arguments**

    - `system`: a `ControlAffineSystem` with `p` outputs and `m` inputs.
    - `order`: the longest word $K \ge 0$.

    **Returns** the function `x -> (R,)`, single-state and pure (`jax.vmap` it), each
    row in the units of its output per unit time to the power of the word's length.
    """
    tree = lie_derivative_tree(system.outputs, system.fields, order)

    def values(x):
        return tree(jnp.asarray(x, dtype=float)).reshape(-1)

    return values


def observability_codistribution(system: ControlAffineSystem, x, order: int = 3) -> Array:
    r"""The `(R, n)` matrix whose rows are the differentials $d\phi(x)$ of the
    observation space truncated at `order` (rows as in `observation_space`).

    Computed as `jax.jacfwd` of `observation_space(system, order)`, on
    `system.localised(x, order)`: rows of words up to length `order` need the fields'
    derivatives up to order `order` only, so a Taylor substitution of that degree at
    `x` (support friction, in the paper's systems) leaves the matrix unchanged.

    **Arguments**

    - `system`: a `ControlAffineSystem`.
    - `x`: `(n,)` the state, in the system's units.
    - `order`: the longest word (default 3).

    **Returns** the `(R, n)` matrix, unscaled (see `observability_rank` for the
    dimensionless test).
    """
    x = jnp.asarray(x, dtype=float)
    local = system.localised(x, order)
    return jax.jacfwd(observation_space(local, order))(x)


def codistribution_labels(system: ControlAffineSystem, order: int) -> list[str]:
    """Names of the rows of `observability_codistribution`, e.g. `"L_g_a_FN L_f s"`.

    **Arguments**

    - `system`: a `ControlAffineSystem` (its field and output names are used).
    - `order`: the longest word, as for the codistribution.

    **Returns** a list of `R` strings: the fields of the word, outermost first, then
    the output name.
    """
    names = system.field_names
    labels = []
    for word in lie_words(len(names), order):
        for out in system.output_names:
            labels.append(" ".join([*(f"L_{names[i]}" for i in word), out]))
    return labels


def codistribution_row_scales(system: ControlAffineSystem, order: int) -> Array:
    r"""`(R,)` row factors $\prod_{X_l \in w} c_l / Y_j$ of the dimensionless rank test.

    Row (word $w$, output $j$) of the codistribution is multiplied by the product of
    the field scales of its word ($c_f = T$, $c_{g_i} = T A_i$) over the output's scale
    $Y_j$ (docs: Observability, "How it is computed").

    **Arguments**

    - `system`: a `ControlAffineSystem` (its `field_scales` and `output_scales`).
    - `order`: the longest word, as for the codistribution.

    **Returns** the `(R,)` factors, in units that make each row dimensionless.
    """
    c, y = system.field_scales, system.output_scales
    words = lie_words(len(system.field_names), order)
    return jnp.concatenate([jnp.prod(c[np.asarray(w, dtype=int)]) / y for w in words])


def observability_rank(matrix, row_scales=None, column_scales=None, rtol=None):
    r"""Rank of `diag(row_scales) @ matrix @ diag(column_scales)` from its SVD.

    Pure and single-sample; `vmap` it over a batch of matrices.

    **Arguments**

    - `matrix`: `(R, n)` the codistribution (or any matrix).
    - `row_scales`: `(R,)` row factors (e.g. `codistribution_row_scales`), or `None`.
    - `column_scales`: `(n,)` column factors (the state scales $X$), or `None`.
    - `rtol`: the relative rank threshold; default `1e3 · max(R, n) · eps` (module
      docstring).

    **Returns** an `ObservabilityReport` of the scaled matrix.
    """
    matrix = jnp.asarray(matrix, dtype=float)
    num_rows, n = matrix.shape
    if row_scales is not None:
        matrix = matrix * jnp.asarray(row_scales)[:, None]
    if column_scales is not None:
        matrix = matrix * jnp.asarray(column_scales)[None, :]
    rtol = jnp.asarray(default_rtol(num_rows, n) if rtol is None else rtol, dtype=float)
    sv = jnp.linalg.svd(matrix, compute_uv=False)
    top = sv[0]
    # A zero matrix has top = 0: normalise by 1 instead of dividing 0 by 0.
    safe_top = jnp.where(top > 0, top, 1.0)
    tolerance = rtol * top
    rank = jnp.sum(sv > tolerance) * (top > 0)
    smallest = sv[min(num_rows, n) - 1]
    condition = jnp.where(smallest > 0, top / jnp.where(smallest > 0, smallest, 1.0), jnp.inf)
    return ObservabilityReport(
        rank=rank.astype(jnp.int32),
        dimension=jnp.asarray(n, dtype=jnp.int32),
        singular_values=sv,
        normalised_singular_values=sv / safe_top,
        tolerance=tolerance,
        rtol=rtol,
        condition_number=condition,
    )


def observability_report(
    system: ControlAffineSystem, x, order: int = 3, rtol=None
) -> ObservabilityReport:
    """The rank test of the codistribution at `x`, scaled by the system's scales.

    `observability_rank(observability_codistribution(system, x, order),
    codistribution_row_scales(system, order), system.state_scales, rtol)`.
    Single-state; to survey many states, `jax.jit(jax.vmap(...))` it once.

    **Arguments**

    - `system`: a `ControlAffineSystem` (e.g. `pushjax.frictionless_contact_system`).
    - `x`: `(n,)` the state, in the system's units.
    - `order`: the longest word (default 3).
    - `rtol`: the relative rank threshold (default as `observability_rank`).

    **Returns** an `ObservabilityReport`; `rank == n` means the rank condition holds
    at `x` with words up to `order`.
    """
    matrix = observability_codistribution(system, x, order)
    return observability_rank(
        matrix, codistribution_row_scales(system, order), system.state_scales, rtol
    )
