r"""Levenberg–Marquardt as an optax transformation, for `pushjax.calibrate`.

The step itself (Marquardt's scaled damping with a floor, accept or reject, the damping
update) is `pushjax._estimators._least_squares`'s, the one the Newton estimator uses;
this module only holds it in optax's `init`/`update` form, so that `calibrate` can take
any optax optimiser in its place.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp
import optax

from .._errors import InputError
from .._estimators._least_squares import (
    GROW,
    SHRINK,
    LeastSquaresPoint,
    levenberg_marquardt_update,
)
from .._types import Array

__all__ = ["LevenbergMarquardtState", "levenberg_marquardt"]


class LevenbergMarquardtState(NamedTuple):
    """State of `levenberg_marquardt`: the damping and the best point so far.

    - `damping`: λ for the next step (dimensionless).
    - `best_params`, `best_value`, `best_grad`, `best_curvature`: the best point
      evaluated so far, its loss, gradient and Gauss–Newton curvature (`best_value`
      is `inf` before the first update).
    - `accepted`: whether the last evaluated point became the best.
    """

    damping: Array
    best_params: Array
    best_value: Array
    best_grad: Array
    best_curvature: Array
    accepted: Array


def levenberg_marquardt(
    initial_damping: float = 1e-3,
    increase: float = GROW,
    decrease: float = 1.0 / SHRINK,
) -> optax.GradientTransformationExtraArgs:
    r"""Levenberg–Marquardt as an optax transformation on a flat parameter vector.

    `update(grads, state, params, *, value, curvature)` takes the loss
    $L = \tfrac12\lVert r\rVert^2$ at `params`, its gradient $g = J^\top r$ and the
    Gauss–Newton curvature $H = J^\top J$. If `value` is no worse than the best so far,
    `params` becomes the best point and the damping $\lambda$ is multiplied by
    `decrease` (default 1/3); otherwise by `increase` (default 4); it stays in
    $[10^{-12}, 10^{8}]$. The update moves to
    $x_\text{best} - (H + \lambda \operatorname{diag} h)^{-1} g$ with $h$ Marquardt's
    floored diagonal of $H$, so a rejected step is retried from the best point with
    more damping, and a parameter the loss does not see (a zero column of $J$) gets
    a zero step rather than NaN. The first update's point is accepted with
    $\lambda$ = `initial_damping`.

    The step is `pushjax._estimators._least_squares`'s, shared with the Newton
    estimator (its defaults are that estimator's constants). Raises `ValueError`
    unless `initial_damping > 0`, `increase > 1` and `0 < decrease < 1`.
    """

    if not (math.isfinite(initial_damping) and initial_damping > 0):
        raise InputError(f"initial_damping: must be finite and > 0, got {initial_damping!r}")
    if not (math.isfinite(increase) and increase > 1):
        raise InputError(f"increase: must be finite and > 1, got {increase!r}")
    if not 0 < decrease < 1:
        raise InputError(f"decrease: must be between 0 and 1, got {decrease!r}")

    def init(params):
        p = params.shape[0]
        return LevenbergMarquardtState(
            # The first update accepts (any finite value beats inf) and multiplies by
            # decrease, which gives initial_damping.
            damping=jnp.asarray(initial_damping / decrease),
            best_params=params,
            best_value=jnp.asarray(jnp.inf),
            best_grad=jnp.zeros(p),
            best_curvature=jnp.eye(p),
            accepted=jnp.asarray(False),
        )

    def update(grads, state, params=None, *, value, curvature, **extra_args):
        del extra_args
        best = LeastSquaresPoint(
            state.best_params, state.best_value, state.best_grad, state.best_curvature
        )
        candidate = LeastSquaresPoint(params, value, grads, curvature)
        best, damping, accepted, step = levenberg_marquardt_update(
            best, candidate, state.damping, shrink=1.0 / decrease, grow=increase
        )
        new_state = LevenbergMarquardtState(
            damping, best.params, best.cost, best.gradient, best.curvature, accepted
        )
        return best.params + step - params, new_state

    return optax.GradientTransformationExtraArgs(init, update)
