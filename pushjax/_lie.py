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

from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp

from ._types import Array

__all__ = ["lie_derivative", "lie_derivatives", "lie_sequence"]

Field = Callable[[Array], Array]
Function = Callable[[Array], Array]


def lie_derivative(h: Function, f: Field) -> Function:
    """Return $L_f h$: the function `x -> (∂h/∂x)(x) · f(x)` (one `jax.jvp`)."""

    def lf_h(x):
        return jax.jvp(h, (x,), (f(x),))[1]

    return lf_h


def lie_sequence(h: Function, fields: Sequence[Field]) -> Function:
    """Return $L_{f_1} L_{f_2} \\cdots L_{f_k} h$ for `fields = [f_1, ..., f_k]`.

    The rightmost field acts first, as in the usual notation:
    `lie_sequence(s, [g_N, f, g_N, f])` is $L_{g_N} L_f L_{g_N} L_f\\,s$.
    """
    out = h
    for field in reversed(list(fields)):
        out = lie_derivative(out, field)
    return out


def lie_derivatives(h: Function, f: Field, order: int) -> Function:
    """Return `x -> stack([h, L_f h, ..., L_f^order h])` along a new leading axis."""
    if order < 0:
        raise ValueError(f"order must be >= 0, got {order}")

    def all_orders(x):
        out, g = [], h
        for _ in range(order + 1):
            out.append(jnp.asarray(g(x)))
            g = lie_derivative(g, f)
        return jnp.stack(out)

    return all_orders
