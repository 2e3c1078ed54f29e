r"""The gain of the Gauthier–Hammouri–Othman observer, in closed form (docs: Model,
"The GHO observer").

In the coordinates $z = \Phi(x) = (y, L_f y, \dots, L_f^{n-1} y)$ a single-output
system is a chain of integrators, $\dot z = A z + e_n\,\varphi(z)$, $y = C z$, with
$A$ the upper shift matrix ($A_{i,i+1} = 1$) and $C = e_1^\top$. The GHO gain is
$S_\infty^{-1} C^\top$, where $S_\infty$ solves the Lyapunov-like equation
(Gauthier, Hammouri and Othman 1992; the paper's (12)):

$$-\lambda S_\infty - A^\top S_\infty - S_\infty A + C^\top C = 0.$$

Its solution is, with 1-based indices,

$$S_\infty(i, j) = \frac{(-1)^{i+j}\binom{i+j-2}{j-1}}{\lambda^{i+j-1}},$$

and the gain is the binomial vector
$S_\infty^{-1} C^\top = \big(\binom{n}{1}\lambda, \binom{n}{2}\lambda^2, \dots, \lambda^n\big)$:
$(4\lambda, 6\lambda^2, 4\lambda^3, \lambda^4)$ for $n = 4$, the paper's (13). The error
$z - \hat z$ of the linear part then has characteristic polynomial $(p + \lambda)^n$:
every mode decays like $e^{-\lambda t}$ (times a polynomial in $t$).

Both functions are pure in `lam` (traceable, vmappable); `n` is a static integer.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from .._errors import InputError
from .._types import Array

__all__ = ["gho_gain", "gho_gain_matrix", "shift_matrix"]


def _check_order(n) -> int:
    if isinstance(n, bool) or int(n) != n or int(n) < 1:
        raise InputError(f"observer order n: must be an integer >= 1, got {n!r}")
    return int(n)


def shift_matrix(n: int) -> np.ndarray:
    """The `(n, n)` upper shift matrix `A` (`A[i, i+1] = 1`): a chain of integrators.

    **Arguments**

    - `n`: the observer order (number of states), an integer >= 1.

    **Returns** the NumPy float64 `(n, n)` matrix $A$ of $\\dot z = Az$ in the GHO
    coordinates (dimensionless). Raises `pushjax.InputError` for a bad `n`.
    """
    n = _check_order(n)
    return np.eye(n, k=1)


def gho_gain_matrix(n: int, lam) -> Array:
    r"""$S_\infty$, `(n, n)`: $S(i,j) = (-1)^{i+j}\binom{i+j-2}{j-1}/\lambda^{i+j-1}$ (1-based).

    **Arguments**: `n`, the observer order (an integer >= 1); `lam` $= \lambda > 0$
    (1/s). **Returns** the `(n, n)` matrix; entry $(i, j)$ is in
    $\mathrm{s}^{i+j-1}$.

    Entries scale like $\lambda^{-(i+j-1)}$; for large
    $n$ and small $\lambda$ the matrix is badly conditioned, which is why the gain
    is taken from `gho_gain`'s closed form, not from inverting this.
    """
    n = _check_order(n)
    i, j = np.meshgrid(np.arange(1, n + 1), np.arange(1, n + 1), indexing="ij")
    numer = (-1.0) ** (i + j) * np.vectorize(math.comb)(i + j - 2, j - 1)
    lam = jnp.asarray(lam, dtype=float)
    return jnp.asarray(numer) / lam ** jnp.asarray(i + j - 1)


def gho_gain(n: int, lam) -> Array:
    r"""The gain vector $S_\infty^{-1}C^\top = (\binom{n}{k}\lambda^k)_{k=1..n}$, `(n,)`.

    **Arguments**

    - `n`: the observer order, an integer >= 1 (4 frictionless, 3 rolling).
    - `lam`: $\lambda \ge 0$, 1/s (traceable, vmappable).

    **Returns** `(n,)`; component $k$ is in $\mathrm{s}^{-k}$. `lam = 0` gives the zero
    gain (the observer is then an open-loop copy of the plant).
    """
    n = _check_order(n)
    k = np.arange(1, n + 1)
    binom = np.array([math.comb(n, int(m)) for m in k], dtype=float)
    lam = jnp.asarray(lam, dtype=float)
    return jnp.asarray(binom) * lam ** jnp.asarray(k)
