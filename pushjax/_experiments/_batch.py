"""Batched execution of trials: vmapped blocks, in sequence on each device, sharded.

`run_trials` runs any estimator's trials (`pushjax.estimator_trial`): vmapped over
blocks of trials, the blocks in sequence on each device (`lax.scan`), and the batch
sharded over all local devices (`jax.shard_map` on a 1-D mesh; one device works too).
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from ._trial import estimator_trial
from ._trials import Trial, TrialConfig, TrialResult

__all__ = ["run_trials"]


def _mesh() -> Mesh:
    return Mesh(np.array(jax.devices()), ("trials",))


@eqx.filter_jit
def _run_sharded(fn, config, trials, block: int, mesh: Mesh):
    def local(trials_local):
        count = jax.tree.leaves(trials_local)[0].shape[0]
        blocks = jax.tree.map(
            lambda a: a.reshape(count // block, block, *a.shape[1:]), trials_local
        )

        def body(carry, blk):
            out = jax.vmap(lambda tr: fn(config, tr))(blk)
            jax.debug.callback(_report_progress, out.outcome)
            return carry, out

        _, out = jax.lax.scan(body, 0, blocks)
        return jax.tree.map(lambda a: a.reshape(count, *a.shape[2:]), out)

    # check_vma=False: diffrax initialises its loop carries from unsharded constants.
    return jax.shard_map(
        local, mesh=mesh, in_specs=P("trials"), out_specs=P("trials"), check_vma=False
    )(trials)


# The progress callback of the run in flight (one at a time: `run_trials` holds the lock).
_PROGRESS: list[Callable[[int], None] | None] = [None]
_RUN_LOCK = threading.Lock()


def _report_progress(outcome):
    callback = _PROGRESS[0]
    if callback is not None:
        callback(int(np.size(outcome)))


def run_trials(
    config: TrialConfig,
    trials: Trial,
    *,
    block: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> TrialResult:
    """Run a batch of trials (leading axis) of `config.estimator` and return the batched
    `TrialResult` (NumPy).

    The batch is padded to a multiple of `devices × block` (padding repeats the first
    trial and is dropped), sharded over `jax.devices()` with a 1-D mesh, and on each
    device run `block` trials at a time (vmapped), block after block (`lax.scan`).
    Results do not depend on the device count or `block`. `block` defaults to the
    whole local batch on accelerators and to 8 on CPU, where a vmapped batch runs
    until its slowest trial finishes. `progress(done, total)` is called after each
    block (from JAX's callback thread).
    """
    leaves = jax.tree.leaves(trials)
    total = int(leaves[0].shape[0])
    mesh = _mesh()
    ndev = mesh.devices.size
    per_device = -(-total // ndev)
    if block is None:
        block = 8 if jax.default_backend() == "cpu" else per_device
    block = max(1, min(int(block), per_device))
    per_device = -(-per_device // block) * block
    padded = per_device * ndev
    if padded != total:
        trials = jax.tree.map(
            lambda a: jnp.concatenate([a, jnp.broadcast_to(a[:1], (padded - total, *a.shape[1:]))]),
            trials,
        )
    sharding = NamedSharding(mesh, P("trials"))
    trials = jax.device_put(trials, sharding)
    done = [0]

    def bump(count):
        done[0] += count
        if progress is not None:
            progress(min(done[0], total), total)

    with _RUN_LOCK:
        _PROGRESS[0] = bump
        try:
            out = _run_sharded(estimator_trial, config, trials, block, mesh)
            out = jax.tree.map(lambda a: np.asarray(a)[:total], out)
        finally:
            _PROGRESS[0] = None
    return out
