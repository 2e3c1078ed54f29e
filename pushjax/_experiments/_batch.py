"""Batched execution of trials: vmapped blocks, one block per device at a time, sharded.

`run_trials` runs any estimator's trials (`pushjax.estimator_trial`): vmapped over
blocks of trials, one block on each local device at a time (`jax.shard_map` on a 1-D
mesh; one device works too), the blocks in sequence from Python. Each step is a call
of the same jitted function, so the batch compiles once; progress is reported between
the calls, so the compiled program has no host callback and JAX's persistent
compilation cache can store it.
"""

from __future__ import annotations

from collections.abc import Callable

import equinox as eqx
import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from ._trial import estimator_trial
from ._trials import Trial, TrialConfig, TrialResult

__all__ = ["run_trials"]


def _mesh() -> Mesh:
    return Mesh(np.array(jax.devices()), ("trials",))


@eqx.filter_jit
def _run_step(fn, config, trials, mesh: Mesh):
    """One block of trials on each device: `trials` is `devices × block` long."""

    def local(block):
        return jax.vmap(lambda tr: fn(config, tr))(block)

    # check_vma=False: diffrax initialises its loop carries from unsharded constants.
    return jax.shard_map(
        local, mesh=mesh, in_specs=P("trials"), out_specs=P("trials"), check_vma=False
    )(trials)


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
    trial and is dropped) and split evenly over `jax.devices()` (a 1-D mesh): device
    `d` takes the `d`-th contiguous share. Each device runs its share `block` trials at
    a time (vmapped), block after block; block `j` of every device runs in the `j`-th
    call of one jitted, sharded function (compiled once per config and shape). Results
    do not depend on the device count or `block`. `block` defaults to the whole local
    batch on accelerators and to 8 on CPU, where a vmapped batch runs until its slowest
    trial finishes. `progress(done, total)` is called after each step (one block per
    device), from the calling thread.
    """
    leaves = jax.tree.leaves(trials)
    total = int(leaves[0].shape[0])
    mesh = _mesh()
    ndev = mesh.devices.size
    per_device = -(-total // ndev)
    if block is None:
        block = 8 if jax.default_backend() == "cpu" else per_device
    block = max(1, min(int(block), per_device))
    steps = -(-per_device // block)
    padded = steps * block * ndev

    def split(a):
        # (padded, ...) -> (steps, devices * block, ...): step j holds block j of every
        # device's contiguous share, device-major, as the sharding splits it.
        a = np.asarray(a)
        if padded != total:
            a = np.concatenate([a, np.broadcast_to(a[:1], (padded - total, *a.shape[1:]))])
        a = a.reshape(ndev, steps, block, *a.shape[1:]).swapaxes(0, 1)
        return a.reshape(steps, ndev * block, *a.shape[3:])

    host = jax.tree.map(split, trials)
    sharding = NamedSharding(mesh, P("trials"))
    parts = []
    for j in range(steps):
        step = jax.device_put(jax.tree.map(lambda a, j=j: a[j], host), sharding)
        # Waiting for each step before the next (np.asarray) costs the devices only the
        # host's copy of one step's results, and reports progress as the steps finish.
        parts.append(jax.tree.map(np.asarray, _run_step(estimator_trial, config, step, mesh)))
        if progress is not None:
            progress(min((j + 1) * block * ndev, total), total)

    def join(*steps_out):
        # Inverse of `split`: back to (padded, ...) in the original order, then unpad.
        a = np.stack(steps_out).reshape(steps, ndev, block, *steps_out[0].shape[1:])
        return a.swapaxes(0, 1).reshape(padded, *a.shape[3:])[:total]

    return jax.tree.map(join, *parts)
