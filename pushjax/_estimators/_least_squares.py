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
    "gauss_newton_decrease",
    "levenberg_marquardt_update",
    "marquardt_step",
    "projected_levenberg_marquardt",
    "traced_once",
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


def _with_primal(residual, p):
    """`residual(p)` with `r` also in the auxiliary output, so that one `jax.jacfwd`
    gives `J` and `r` together."""
    r, (aux, ok) = residual(p)
    return r, (r, aux, ok)


class JacobianPoint(NamedTuple):
    """A point evaluated by `projected_levenberg_marquardt`. It keeps `J` and `r`: `JᵀJ` and `Jᵀr`
    are formed once per step, for the best point, after `accept_or_reject`."""

    params: Array
    cost: Array  # Σ r², inf for a failed evaluation
    jacobian: Array
    residual: Array
    aux: object
    ok: Array


def traced_once(fn, *example):
    """`fn` under `jax.jit`, and zeros shaped like `fn(*example)`: the initial carry of a
    loop whose body calls `fn`. The jit keeps the jaxpr that `jax.eval_shape` traced for
    the shapes, so the body's call (same shapes) reuses it instead of tracing `fn` (a
    residual and its forward-mode derivatives through a solve) a second time; the
    compiled program is the same."""
    fn = jax.jit(fn)
    shapes = jax.eval_shape(fn, *example)
    return fn, jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), shapes)


def gauss_newton_decrease(jacobian: Array, residual: Array) -> Array:
    r"""The decrease of $\lVert r\rVert^2$ that the (floored, `MIN_DAMPING`) Gauss–Newton
    step $\Delta$ promises, $\lVert r\rVert^2 - \lVert r + J\Delta\rVert^2 =
    -2\,r^\top J\Delta - \lVert J\Delta\rVert^2$: the squared Newton decrement, zero
    at a stationary point and independent of the parameters' units."""
    step = marquardt_step(jacobian.T @ jacobian, jacobian.T @ residual, MIN_DAMPING)
    jd = jacobian @ step
    return -2.0 * jnp.dot(residual, jd) - jnp.dot(jd, jd)


def projected_levenberg_marquardt(
    residual,
    p0: Array,
    damping,
    iterations,
    project,
    *,
    aux_jacobian: bool = False,
    converged_rtol=None,
):
    """`iterations` projected Levenberg–Marquardt steps on `½|r(p)|²` from `p0`.

    `residual(p) -> (r, (aux, ok))`, and `project` maps a candidate into the search
    box. The loop evaluates `iterations + 1` points (the start, then one candidate per
    step) at a single traced `jax.jacfwd` of the residual, which keeps compile time
    down; accepting, damping and stepping are this module's (Marquardt's scaled
    damping, floored). `iterations` may be traced. Returns `(p, r, J, aux, ok, damping,
    accepted)` at the best point found (the start if no step was accepted). With
    `aux_jacobian`, `aux` is `(aux, ∂aux/∂p)`: the same forward-mode pass differentiates
    the auxiliary output too (e.g. a model trajectory, for its uncertainty).

    `converged_rtol` (default None: every step is taken) ends the steps early, once
    the best point is stationary: when the decrease of |r|² that a
    Gauss–Newton step from it promises (`gauss_newton_decrease`) is at most
    `converged_rtol` times its cost (plus 1e-20, for exact data). A point on a bound,
    whose step the projection cuts, takes every step.
    """

    def evaluate(p):
        if aux_jacobian:

            def both(q):
                r, (aux, ok) = residual(q)
                return (r, aux), (r, aux, ok)

            (J, daux), (r, aux, ok) = jax.jacfwd(both, has_aux=True)(p)
            aux = (aux, daux)
        else:
            J, (r, aux, ok) = jax.jacfwd(lambda q: _with_primal(residual, q), has_aux=True)(p)
        cost = jnp.where(ok & jnp.all(jnp.isfinite(r)), jnp.sum(r**2), jnp.inf)
        # A failed evaluation must not feed NaN into the next step's linear solve.
        J = jnp.where(jnp.isfinite(cost), J, 0.0)
        return JacobianPoint(p, cost, J, r, aux, ok)

    def body(i, carry):
        candidate, best, lam, accepted = carry
        first = i == 0
        best, lam, better = accept_or_reject(best, evaluate(candidate), lam, first=first)
        accepted = accepted + (better & ~first).astype(jnp.int32)
        J, r = best.jacobian, best.residual
        delta = marquardt_step(J.T @ J, J.T @ r, lam)
        candidate = project(best.params + delta)
        # A failed best point has J = 0 but may have r = NaN, so Jᵀr and the step are
        # NaN: stay at the best point.
        candidate = jnp.where(jnp.all(jnp.isfinite(candidate)), candidate, best.params)
        return candidate, best, lam, accepted

    # The first pass (i = 0) always replaces this placeholder "best" with p0's values.
    evaluate, placeholder = traced_once(evaluate, p0)
    carry = (p0, placeholder, jnp.asarray(damping, float), jnp.asarray(0, jnp.int32))
    if converged_rtol is None:
        _, best, lam, accepted = jax.lax.fori_loop(0, iterations + 1, body, carry)
    else:

        def stationary(best):
            decrease = gauss_newton_decrease(best.jacobian, best.residual)
            return jnp.isfinite(best.cost) & (decrease <= converged_rtol * best.cost + 1e-20)

        def more(state):
            i, _, done = state
            return (i < iterations + 1) & ~done

        def step(state):
            i, carry, _ = state
            carry = body(i, carry)
            return i + 1, carry, stationary(carry[1])

        state = (jnp.asarray(0, jnp.int32), carry, jnp.asarray(False))
        _, (_, best, lam, accepted), _ = jax.lax.while_loop(more, step, state)
    return best.params, best.residual, best.jacobian, best.aux, best.ok, lam, accepted
