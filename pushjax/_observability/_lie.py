r"""Lie derivatives of output functions along vector fields, by composing `jax.jvp`.

For a scalar (or vector) function $h(x)$ and a vector field $f(x)$,
$L_f h(x) = \frac{\partial h}{\partial x}(x)\,f(x)$, the directional derivative
of $h$ along $f$. It is one forward-mode product (`jax.jvp`), and composing it gives
repeated and mixed derivatives such as $L_{g_N} L_f L_{g_N} L_f\,s$ (the paper's
Section 3, after Isidori and Nijmeijer–van der Schaft). No symbolic algebra is used:
each order nests one more `jvp`, so the cost of order $k$ grows like $2^k$ in the
worst case and far less in practice after XLA's common-subexpression elimination.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp

from .._errors import InputError
from .._types import Array

__all__ = [
    "lie_derivative",
    "lie_derivative_tree",
    "lie_derivatives",
    "lie_sequence",
    "lie_words",
]

Field = Callable[[Array], Array]
Function = Callable[[Array], Array]


def lie_derivative(h: Function, f: Field) -> Function:
    r"""Return $L_f h$: the function `x -> (∂h/∂x)(x) · f(x)` (one `jax.jvp`).

    **Arguments**

    - `h`: the function, `x -> ()` or `x -> (p,)`, pure JAX.
    - `f`: the vector field, `x -> (n,)`.

    **Returns** the function $L_f h$, `x -> ` the shape of `h(x)`, in the units of $h$
    per unit time of $f$. Compose it for repeated derivatives (`lie_sequence`).
    """

    def lf_h(x):
        return jax.jvp(h, (x,), (f(x),))[1]

    return lf_h


def lie_sequence(h: Function, fields: Sequence[Field]) -> Function:
    """Return $L_{f_1} L_{f_2} \\cdots L_{f_k} h$ for `fields = [f_1, ..., f_k]`.

    The rightmost field acts first, as in the usual notation:
    `lie_sequence(s, [g_N, f, g_N, f])` is $L_{g_N} L_f L_{g_N} L_f\\,s$.

    **Arguments**

    - `h`: the function, `x -> ()` or `x -> (p,)`.
    - `fields`: the vector fields `[f_1, ..., f_k]`, each `x -> (n,)` (may be empty:
      then `h` itself).

    **Returns** the function `x -> ` the shape of `h(x)`.
    """
    out = h
    for field in reversed(list(fields)):
        out = lie_derivative(out, field)
    return out


def lie_derivatives(h: Function, f: Field, order: int) -> Function:
    """Return `x -> stack([h, L_f h, ..., L_f^order h])` along a new leading axis.

    **Arguments**

    - `h`: the function, `x -> ()` or `x -> (p,)`.
    - `f`: the vector field, `x -> (n,)`.
    - `order`: the highest power $k \\ge 0$ of $L_f$.

    **Returns** the function `x -> (order + 1, *h_shape)`; row `k` is $L_f^k h$ (the
    GHO map's rows, `pushjax.gho_map`). Raises `pushjax.InputError` for a negative
    order.
    """
    if order < 0:
        raise InputError(f"order must be >= 0, got {order}")

    def all_orders(x):
        out, g = [], h
        for _ in range(order + 1):
            out.append(jnp.asarray(g(x)))
            g = lie_derivative(g, f)
        return jnp.stack(out)

    return all_orders


def lie_words(num_fields: int, order: int) -> tuple[tuple[int, ...], ...]:
    """The words of `lie_derivative_tree`, in its order: by length, then lexicographic.

    A word `(i_1, ..., i_k)` stands for $L_{f_{i_1}} \\cdots L_{f_{i_k}} h$ (the
    rightmost field acts first, as in `lie_sequence`); `()` is $h$ itself. There are
    $\\sum_{k=0}^{K} m^k$ words for `m = num_fields` and `K = order`.

    **Arguments**

    - `num_fields`: `m >= 1`, the number of fields (drift and inputs).
    - `order`: the longest word `K >= 0`.

    **Returns** a tuple of words, each a tuple of field indices.
    """
    if order < 0:
        raise InputError(f"order must be >= 0, got {order}")
    if num_fields < 1:
        raise InputError(f"num_fields must be >= 1, got {num_fields}")
    return tuple(
        w for k in range(order + 1) for w in itertools.product(range(num_fields), repeat=k)
    )


def lie_derivative_tree(h: Function, fields: Callable[[Array], Array], order: int) -> Function:
    r"""Return `x -> stack([L_w h(x) for w in lie_words(m, order)])`: every mixed Lie
    derivative of `h` along `m` fields up to length `order`, in one function.

    `fields(x)` returns the `(m, n)` stack of vector fields $f_1(x), \dots, f_m(x)$
    (for a control-affine system: the drift, then the input fields). The result has
    shape `(W, *h_shape)` with `W = len(lie_words(m, order))`.

    Level $k+1$ is built from level $k$ by one `jax.linearize` and a `vmap` of its
    linear map over the $m$ tangents $f_j(x)$:
    $L_{f_j}\,\Phi_k(x) = \frac{\partial\Phi_k}{\partial x}(x)\,f_j(x)$. So `h` and the
    fields are traced once per level, not once per word: tracing and compile time
    grow linearly in `order`, while `lie_sequence` per word would grow like $m^k$.
    Values equal `lie_sequence(h, [f_{i_1}, ..., f_{i_k}])` word by word.
    """
    if order < 0:
        raise InputError(f"order must be >= 0, got {order}")

    def level0(x):
        return [jnp.asarray(h(x))[None]]

    def extend(previous):
        def levels(x):
            values, linear = jax.linearize(previous, x)
            # Leading axis j is the outermost (leftmost) field of the new words, so
            # flattening (j, word) gives the lexicographic order of `lie_words`.
            new = jax.vmap(lambda t: linear(t)[-1])(fields(x))
            return [*values, new.reshape(-1, *new.shape[2:])]

        return levels

    tree = level0
    for _ in range(order):
        tree = extend(tree)

    def all_words(x):
        return jnp.concatenate(tree(x), axis=0)

    return all_words
