"""Zero-order hold of sampled signals, as the input of an ODE (a sample-and-hold converter)."""

from __future__ import annotations

import jax.numpy as jnp

from .._types import Array

__all__ = ["held_sample"]


def held_sample(times: Array, values: Array, t) -> Array:
    """Zero-order hold: `values[k]` for `times[k] <= t < times[k+1]` (clamped at the ends).

    `times` must be sorted (e.g. `sample_times`); the lookup is a binary search, exact
    at the sample times.
    """
    k = jnp.searchsorted(times, t, side="right") - 1
    return values[jnp.clip(k, 0, values.shape[0] - 1)]
