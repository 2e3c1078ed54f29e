r"""Local Taylor polynomials of a smooth map $F: \mathbb R^k \to \mathbb R^p$, by
directional derivatives and polarisation.

Nested forward differentiation of an expensive function (support friction, with its
exact polygon integrals and quadrature) to order $K$ multiplies its program size by
about $3^K$, and XLA's compile time with it. But a quantity that needs derivatives
of $F$ only up to order $K$ at one point $z_0$ is unchanged if $F$ is replaced by its
Taylor polynomial of degree $K$ there:
$$T(z) = F(z_0) + \sum_{j=1}^{K} \frac{1}{j!}\,D^jF(z_0)[\delta, \dots, \delta],
  \qquad \delta = (z - z_0)/S,$$
with $S$ per-coordinate scales. The directional derivatives
$c_j(d) = \frac{d^j}{dt^j} F(z_0 + t\,S d)\big|_{t=0} = D^jF(z_0)[d^{\otimes j}]$,
$j \le K$, come from $K$ nested scalar `jax.jvp`s in $t$ (a univariate program about
$2^K$ times the size of $F$, `vmap`ped over directions; in this use it compiles
faster and runs faster than `jax.experimental.jet`). Each $c_j$ is a homogeneous
polynomial of degree $j$ in $d$, so its monomial coefficients follow from its values
at the $\binom{K + k - 1}{k - 1}$ lattice directions $d = \alpha / K$, $|\alpha| = K$:
they are unisolvent for every degree $j \le K$, so a least-squares solve with a
pseudo-inverse fixed ahead of time is exact up to round-off. The polynomial is then
cheap to differentiate to any order.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._errors import InputError
from .._types import Array

__all__ = ["TaylorPolynomial", "taylor_polynomial"]


def _exponents(num_vars: int, degree: int) -> np.ndarray:
    """All multi-indices `alpha` with `|alpha| = degree`, `(N, num_vars)`, lexicographic."""
    rows = [a for a in itertools.product(range(degree + 1), repeat=num_vars) if sum(a) == degree]
    return np.array(sorted(rows, reverse=True), dtype=int).reshape(-1, num_vars)


def _monomials(delta: Array, degree: int) -> list[Array]:
    """`[m_0, ..., m_degree]`, `m_j` the `(N_j,)` monomials `delta**alpha`, `|alpha| = j`.

    Built by products (`m_alpha = m_{alpha - e_i} delta_i`), not `delta ** alpha`:
    the power's derivative `alpha delta^(alpha-1)` is `0 * inf = NaN` at `delta = 0`.
    """
    k = delta.shape[0]
    table = {(0,) * k: jnp.ones((), delta.dtype)}
    out = [table[(0,) * k][None]]
    for j in range(1, degree + 1):
        level = []
        for alpha in _exponents(k, j):
            i = int(np.flatnonzero(alpha)[0])
            lower = tuple(int(a) - (n == i) for n, a in enumerate(alpha))
            table[tuple(int(a) for a in alpha)] = table[lower] * delta[i]
            level.append(table[tuple(int(a) for a in alpha)])
        out.append(jnp.stack(level))
    return out


def _one_more_derivative(levels, t):
    values, tangents = jax.jvp(levels, (t,), (jnp.ones_like(t),))
    return [*values, tangents[-1]]


class TaylorPolynomial(eqx.Module):
    r"""$T(z) = \sum_{j \le K} \sum_{|\alpha| = j} a_{j,\alpha}\,\delta^\alpha$,
    $\delta = (z - z_0)/S$: a Taylor polynomial from `taylor_polynomial`.

    - `centre`: `(k,)` the expansion point $z_0$.
    - `scales`: `(k,)` the units $S$ of the expansion variable.
    - `coefficients`: `coefficients[j]` has shape `(N_j, p)`, the coefficients of the
      `N_j` monomials of degree `j` (multi-indices in reverse lexicographic order).

    Call it as `poly(z) -> (p,)`; `poly.degree` is $K$. A pytree: it can be traced,
    vmapped and differentiated (in `z`, to any order).
    """

    centre: Array
    scales: Array
    coefficients: tuple[Array, ...]

    @property
    def degree(self) -> int:
        return len(self.coefficients) - 1

    def __call__(self, z) -> Array:
        delta = (jnp.asarray(z) - self.centre) / self.scales
        mono = _monomials(delta, self.degree)
        return sum(m @ c for m, c in zip(mono, self.coefficients, strict=True))


def taylor_polynomial(
    fn: Callable[[Array], Array], centre, degree: int, scales=None
) -> TaylorPolynomial:
    r"""The degree-`degree` Taylor polynomial of `fn: (k,) -> (p,)` at `centre`.

    All its derivatives up to order `degree` at `centre` equal those of `fn`, to
    round-off (see the module docstring). `scales` `(k,)` are the units of the
    expansion variable $\delta = (z - z_0)/S$ (default 1); choose them as the
    coordinates' typical sizes so the directions are balanced. Pure: it may be
    `vmap`ped and differentiated through (with respect to `centre`).

    **Arguments**

    - `fn`: the map, `(k,) -> (p,)`, pure JAX.
    - `centre`: `(k,)` the expansion point $z_0$, in `fn`'s units.
    - `degree`: $K \ge 0$, a Python int.
    - `scales`: `(k,)` or a scalar, in the units of `z` (default 1).

    **Returns** a `TaylorPolynomial`. Raises `pushjax.InputError` for a negative
    degree.
    """
    if degree < 0:
        raise InputError(f"degree must be >= 0, got {degree}")
    centre = jnp.asarray(centre, dtype=float)
    k = centre.shape[0]
    scales = jnp.ones(k) if scales is None else jnp.broadcast_to(jnp.asarray(scales, float), (k,))
    value = jnp.asarray(fn(centre))
    if degree == 0:
        return TaylorPolynomial(centre, scales, (value[None],))
    # Lattice directions d = alpha / K, |alpha| = K; V_j[i, beta] = d_i^beta, |beta| = j.
    directions = _exponents(k, degree) / degree
    pinvs = []
    for j in range(1, degree + 1):
        vander = np.prod(directions[:, None, :] ** _exponents(k, j)[None, :, :], axis=-1)
        pinvs.append(jnp.asarray(np.linalg.pinv(vander) / math.factorial(j)))

    def series(d):
        # levels(t) = [F, F', ..., F^(j)] along z0 + t S d: each level is one more jvp.
        def levels0(t):
            return [jnp.asarray(fn(centre + t * scales * d))]

        levels = levels0
        for _ in range(degree):
            levels = functools.partial(_one_more_derivative, levels)
        return jnp.stack(levels(jnp.zeros(()))[1:])  # (degree, p): c_j(d), j = 1..degree

    derivs = jax.vmap(series)(jnp.asarray(directions))  # (N, degree, p)
    coefficients = [value[None]] + [pinvs[j - 1] @ derivs[:, j - 1] for j in range(1, degree + 1)]
    return TaylorPolynomial(centre, scales, tuple(coefficients))
