r"""The unknown-edge bank (`mle_edge_bank`): one fit per pushable edge, weighed by the
Laplace evidence (package docs)."""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp

from ..._types import Array
from ._fit import MLEFit, _posterior, mle_fit
from ._parameters import MLEData, _as_data, _checked_edges

if TYPE_CHECKING:
    from ._estimator import MLEEstimator

__all__ = ["EdgeBank", "edge_bank", "mle_edge_bank"]


class EdgeBank(NamedTuple):
    """The result of `mle_edge_bank`: one `MLEFit` per hypothesised contact edge.

    - `edges`: `(E,)` the edge indices hypothesised.
    - `probabilities`: `(E,)` their posterior probabilities (Laplace evidence, equal
      prior per edge).
    - `best`: the most probable edge (an edge index, not a position in `edges`).
    - `fits`: the `MLEFit`s, with a leading `(E,)` axis.
    """

    edges: Array
    probabilities: Array
    best: Array
    fits: MLEFit


def mle_edge_bank(est: MLEEstimator, data: MLEData, edges=None) -> EdgeBank:
    r"""Fit every hypothesised contact edge (vmapped) and weigh them by their evidence.

    Each edge $e$ gets the maximum-likelihood fit `mle_fit` of `est` with
    `system.edge = e`, started from rest mid-edge. Its Laplace evidence is
    $\log p(D \mid e) \approx -\tfrac12\chi^2_{\min} + \tfrac P2\log 2\pi +
    \tfrac12\log\det\Sigma - \log\ell_e$, with a uniform prior of $u_0$ on the edge's
    length $\ell_e$ and priors common to all edges for the other unknowns, and the
    posterior is its softmax over the edges (equal prior odds). The Laplace evidence
    rather than BIC, because BIC drops the prior volume $\ell_e$ and $\det\Sigma$,
    which differ between edges with the same number of unknowns.

    **Arguments:** `est` (the `MLEEstimator`; its `system.edge` is replaced), `data`
    (`MLEData`), `edges` the edge indices to hypothesise (default: every pushable
    edge, `pushable_edges`). A bad index raises `pushjax.InputError`. Pure apart from that
    check: vmap it over recordings.
    """
    edges = _checked_edges(est.system, "auto" if edges is None else edges)
    data = _as_data(data)
    index = jnp.asarray(edges)
    start = jnp.full(est.order, jnp.nan)  # at rest mid-edge (`_finite_start`)

    def fit_edge(e):
        return mle_fit(eqx.tree_at(lambda x: x.system.edge, est, e), data, start)

    return edge_bank(index, jax.vmap(fit_edge)(index))


def edge_bank(edges, fits: MLEFit) -> EdgeBank:
    """The `EdgeBank` of per-edge fits already made: `edges` `(E,)` the edge indices and
    `fits` their `MLEFit`s stacked on a leading `(E,)` axis, weighed by their Laplace
    evidence as `mle_edge_bank` does (softmax; uniform if none is finite)."""
    index = jnp.asarray(edges)
    probabilities = _posterior(fits.log_evidence)
    return EdgeBank(
        edges=index,
        probabilities=probabilities,
        best=index[jnp.argmax(probabilities)],
        fits=fits,
    )
