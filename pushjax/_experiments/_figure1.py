"""The paper's Figure 1 trial: one rolling push observed from a 4.5 cm error."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from .._errors import InputError
from .._model._push import Push
from ._batch import run_trials
from ._table1 import TABLE1_ACCELERATION_TIME, TABLE1_MARGIN, TABLE1_VELOCITY, table1_config
from ._trials import make_trials

__all__ = ["figure1_trial"]


def figure1_trial(
    *,
    contact="rolling",
    lam=5.0,
    u0=None,
    error=4.5,
    a_F=0.0,
    duration=0.71,
    inverse="plain",
    num_saves=None,
    on_start=None,
):
    """Run the Figure 1 trial; returns `(config, push, result)` (result as NumPy).

    **Arguments** (keyword-only): `contact` (`"rolling"` or `"frictionless"`), `lam`
    (λ, 1/s), `u0` (true contact, cm), `error` (û₀ - u₀, cm), `a_F` (finger
    acceleration north for the first 0.5 s, cm/s²), `duration` (s), `inverse`
    (`"plain"` or `"damped"`), `num_saves` (samples; default one per ms).

    `on_start`, if given, is called with no arguments once the inputs are validated,
    just before the (long) compile and run: the CLI prints its progress line there, so
    that a bad option gives one error line and nothing else.

    Defaults follow the paper's Figure 1: a 1 cm disk at constant velocity 5 cm/s north
    pushes PAPER_HEPTAGON (edge 0, support friction 0.3) in rolling contact, observed for
    0.71 s from an estimate 4.5 cm away along the edge. λ = 5 is our reading: Table 1's
    rolling λ = 5 rows converge in 0.56 s on average, the time the caption quotes.
    `u0` defaults to the edge's lower end plus Table 1's 0.75 cm margin, and the
    estimate to `u0 + error`.
    """
    if not (math.isfinite(duration) and duration > 0):
        raise InputError(f"--duration: must be a number > 0 s, got {duration}")
    if not (math.isfinite(lam) and lam >= 0):
        raise InputError(f"--lam: must be a number >= 0, got {lam}")
    samples = num_saves if num_saves is not None else int(round(duration * 1000)) + 1
    config = table1_config(contact, duration=duration, num_saves=samples, inverse=inverse)
    lo, hi = float(config.system.u_lo), float(config.system.u_hi)
    u0 = lo + TABLE1_MARGIN if u0 is None else float(u0)
    u_hat0 = u0 + float(error)
    for name, value in [("--u0", u0), ("--u0 + --error", u_hat0)]:
        if not lo < value < hi:
            raise InputError(
                f"{name}: {value:.4g} cm is not on the contact edge ({lo:.4g}, {hi:.4g}) cm"
            )
    push = Push(TABLE1_VELOCITY, [[TABLE1_ACCELERATION_TIME, 0.0, a_F]])
    pushes = jax.tree.map(lambda a: a[None], push)
    trials = make_trials(
        config, pushes, jnp.array([u0]), jnp.array([u_hat0]), lam, jnp.zeros((1, 2), jnp.uint32)
    )
    if on_start is not None:
        on_start()
    result = run_trials(config, trials, block=1)
    return config, push, jax.tree.map(lambda a: np.asarray(a)[0], result)
