"""Stacking single-sample pytrees into batches for `jax.vmap`."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .._errors import InputError

__all__ = ["stack"]


def stack(trees):
    """Stack a sequence of pytrees of the same structure and shapes along a new axis 0.

    For example `pushjax.stack([push_a, push_b])` is a batch of two pushes to pass
    to `jax.vmap(pushjax.simulate, in_axes=(None, 0, None, None))`. Pushes must have
    the same number of segments, polygons the same number of vertices.

    `trees` is a non-empty sequence; returns one pytree whose leaves have a new leading
    axis of length `len(trees)`. Raises `pushjax.InputError` for an empty sequence or
    pytrees whose structures or leaf shapes differ.
    """
    trees = list(trees)
    if not trees:
        raise InputError("stack: needs at least one pytree")
    structure = jax.tree.structure(trees[0])
    for k, tree in enumerate(trees[1:], start=1):
        if jax.tree.structure(tree) != structure:
            raise InputError(f"stack: item {k} has a different structure from item 0")
        for a, b in zip(jax.tree.leaves(trees[0]), jax.tree.leaves(tree), strict=True):
            if jnp.shape(a) != jnp.shape(b):
                raise InputError(
                    f"stack: item {k} has a leaf of shape {jnp.shape(b)} where item 0 has "
                    f"{jnp.shape(a)} (e.g. a different number of segments or vertices)"
                )
    return jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *trees)
