r"""The Levenberg–Marquardt step: one implementation for the estimators and the calibration.

For a least-squares cost $L(p) = \tfrac12\lVert r(p)\rVert^2$ with Jacobian
$J = \partial r/\partial p$, gradient $g = J^\top r$ and Gauss–Newton curvature
$H = J^\top J$, the step $\Delta$ from $p$ solves the damped normal equations

$$\big(H + \lambda\,\operatorname{diag}(h)\big)\,\Delta = -g,\qquad
  h_i = \max\!\big(H_{ii},\ \epsilon_\text{rel} \max_j H_{jj} + \epsilon_\text{abs}\big),$$

Marquardt's scaled damping ($h = \operatorname{diag} H$, which makes the step
independent of the parameters' units) with a floor on the diagonal. The floor keeps
the system regular for a parameter the residuals do not see (a zero column of $J$:
its step is 0), and its absolute part for $J = 0$ altogether, where the relative part
is 0 too and the plain solve would be $0/0$.

**Accept or reject.** The iteration keeps the best point evaluated so far. A candidate
whose cost is no larger than the best one's becomes the best, and the damping shrinks,
$\lambda \leftarrow \lambda/3$ (towards Gauss–Newton); otherwise it is rejected and
$\lambda \leftarrow 4\lambda$ (towards a short gradient step). The next step is always
taken from the best point, so a rejected step is retried from there with more damping.
$\lambda$ stays in $[10^{-12}, 10^{8}]$. A candidate with a non-finite cost is never
better than a finite best.

These are the Newton estimator's constants (`pushjax.NewtonEstimator`); the calibration's
optax transformation (`pushjax.levenberg_marquardt`) takes the same by default.

Sources: K. Levenberg, "A method for the solution of certain non-linear problems in
least squares", Q. Appl. Math. 2(2), 1944; D. W. Marquardt, "An algorithm for
least-squares estimation of nonlinear parameters", J. SIAM 11(2), 1963.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from .._types import Array

__all__ = [
    "GROW",
    "MAX_DAMPING",
    "MIN_DAMPING",
    "SHRINK",
    "LeastSquaresPoint",
    "accept_or_reject",
    "levenberg_marquardt_update",
    "marquardt_step",
]

#: λ is divided by this after an accepted step (towards Gauss–Newton).
SHRINK = 3.0
#: λ is multiplied by this after a rejected step (towards a short gradient step).
GROW = 4.0
#: The range λ is kept in. Below it the damping is nil in double precision; above it
#: the step is ~1e-8 of the Gauss–Newton one, i.e. no step.
MIN_DAMPING = 1e-12
MAX_DAMPING = 1e8
#: The floor on Marquardt's diagonal, relative to its largest entry and absolute.
_FLOOR_RELATIVE = 1e-12
_FLOOR_ABSOLUTE = 1e-30


class LeastSquaresPoint(NamedTuple):
    """One evaluated point of a least-squares problem, as the iteration carries it.

    - `params`: the parameters $p$, `(P,)`.
    - `cost`: the cost at `params` (any positive multiple of $\\lVert r\\rVert^2$;
      `inf` for a failed evaluation).
    - `gradient`: $J^\\top r$ at `params`, `(P,)`.
    - `curvature`: $J^\\top J$ at `params`, `(P, P)`.
    - `aux`: anything else kept with the point (a pytree of arrays, or `None`).
    """

    params: Array
    cost: Array
    gradient: Array
    curvature: Array
    aux: Any = None


def marquardt_step(curvature: Array, gradient: Array, damping) -> Array:
    r"""The step $\Delta$ of $(H + \lambda\operatorname{diag}(h))\,\Delta = -g$ (module docs).

    **Arguments:** `curvature` $H = J^\top J$ `(P, P)`, `gradient` $g = J^\top r$ `(P,)`,
    `damping` $\lambda$ (dimensionless: it multiplies $H$'s own diagonal).

    **Returns** $\Delta$ `(P,)`, in the units of the parameters. For $\lambda > 0$ it is
    finite for any finite `curvature` and `gradient`, $J = 0$ included (there
    $\Delta = 0$); $\lambda = 0$ is the plain Gauss–Newton step, for a regular $H$.
    """
    scale = jnp.diag(curvature)
    # A zero column of J (and J = 0, through the absolute part) would make the system
    # singular and the step NaN: floor the diagonal.
    scale = jnp.maximum(scale, _FLOOR_RELATIVE * jnp.max(scale) + _FLOOR_ABSOLUTE)
    return jnp.linalg.solve(curvature + damping * jnp.diag(scale), -gradient)


def accept_or_reject(best, candidate, damping, *, first=False, shrink=SHRINK, grow=GROW):
    r"""Keep the better of two evaluated points, and move the damping accordingly.

    **Arguments**

    - `best`: the best point so far; `candidate`: the point just evaluated. Any
      pytrees of one structure with a `cost` field (`LeastSquaresPoint`, or a caller's
      own NamedTuple that carries $J$ and $r$ instead of $J^\top r$, $J^\top J$).
    - `damping`: $\lambda$ before this update.
    - `first`: the candidate is the starting point: it is accepted whatever `best`
      holds (a placeholder), and $\lambda$ is left as it is.
    - `shrink`, `grow`: $\lambda \leftarrow \lambda/$`shrink` after an accepted
      candidate (cost no larger than the best's), $\lambda \leftarrow
      \lambda\cdot$`grow` after a rejected one; then clipped to
      `[MIN_DAMPING, MAX_DAMPING]`.

    **Returns** `(best, damping, accepted)`.
    """
    accepted = first | (candidate.cost <= best.cost)
    best = jax.tree.map(lambda a, b: jnp.where(accepted, a, b), candidate, best)
    moved = jnp.where(accepted, damping / shrink, damping * grow)
    damping = jnp.where(first, damping, jnp.clip(moved, MIN_DAMPING, MAX_DAMPING))
    return best, damping, accepted


def levenberg_marquardt_update(
    best: LeastSquaresPoint,
    candidate: LeastSquaresPoint,
    damping,
    *,
    first=False,
    shrink: float = SHRINK,
    grow: float = GROW,
) -> tuple[LeastSquaresPoint, Array, Array, Array]:
    r"""One Levenberg–Marquardt iteration: `accept_or_reject`, then `marquardt_step`.

    Arguments as `accept_or_reject`, on `LeastSquaresPoint`s.

    **Returns** `(best, damping, accepted, step)`: the new best point, the new
    $\lambda$, whether `candidate` was accepted, and the Marquardt step from the new
    best point; the next candidate is `best.params + step` (projected, if the problem
    has bounds).
    """
    best, damping, accepted = accept_or_reject(
        best, candidate, damping, first=first, shrink=shrink, grow=grow
    )
    step = marquardt_step(best.curvature, best.gradient, damping)
    return best, damping, accepted, step
