"""Batched execution of trials: vmapped blocks, one block per device at a time, sharded.

`run_trials` runs any estimator's trials (`pushjax.estimator_trial`): vmapped over
blocks of trials, one block on each device at a time (`jax.shard_map` on a 1-D mesh
of `jax.devices()`; one device works too), the blocks in sequence from Python. Each
step is a call of the same jitted function, so the batch compiles once; progress is
reported between the calls, so the compiled program has no host callback and JAX's
persistent compilation cache can store it.

With several processes (`pushjax.initialize_distributed`) the mesh spans the devices
of all of them: every process builds the same trials, feeds only its own devices'
shares, and gathers every device's results (`process_allgather`), so each process
returns the whole batch.
"""

from __future__ import annotations

import itertools
import threading
from collections.abc import Callable

import equinox as eqx
import jax
import numpy as np
from jax.experimental import multihost_utils
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from ._trial import estimator_trial, runs_jointly
from ._trials import Trial, TrialConfig, TrialResult

__all__ = ["run_trials"]

#: Trials per device and step on CPU, where each block runs trial after trial
#: (`lax.map`), for trials of a continuous-time observer on exact readings (the GHO
#: trials of Table 1, tens of milliseconds each): large enough that the per-step costs
#: (a host round trip, and waiting for the device with the most work) are paid rarely.
#: Table 1's 30 and 60 trials per device run in one step: 0.99 s against 1.30 s for the
#: frictionless trials with blocks of 8, and 1.30 s against 1.67 s for the rolling ones
#: (2 busy cores).
CPU_BLOCK = 64
#: The same for trials on sampled readings (the MLE, EKF and Newton estimators, up to
#: seconds each), so that a long batch reports progress every few trials.
CPU_BLOCK_SAMPLED = 8


#: Held while a batch's step is traced and lowered (`run_trials`). Tracing is Python
#: and holds the GIL, while XLA's compile releases it; batches run from several
#: threads (`pushjax.table1` runs two) trace one after another, so the first one's
#: compile overlaps the next one's tracing instead of both compiles starting late.
_TRACING = threading.Lock()


def _mesh() -> Mesh:
    return Mesh(np.array(jax.devices()), ("trials",))


def _to_devices(a: np.ndarray, sharding: NamedSharding) -> jax.Array:
    """The host array `a` (the same in every process) as one array sharded over the
    mesh: each process copies only its own devices' shares."""
    return jax.make_array_from_callback(a.shape, sharding, lambda index: a[index])


#: Names the barriers of `_meet`: every process calls `run_trials` in the same order,
#: so their counts agree.
_BARRIERS = itertools.count()


def _meet(results) -> None:
    """With several processes, wait until each has its share of `results`.

    Gloo, JAX's CPU collectives, gives the processes 30 s to meet at their first
    collective (`_to_host`'s gather): one that traces, compiles or runs its share
    longer than another by more fails it. So they meet first at a barrier of JAX's
    coordination service, which waits as long as it takes; a process that dies stops
    the others through the service's heartbeats (100 s).
    """
    if jax.process_count() == 1:
        return
    jax.block_until_ready(results)
    # JAX 0.10 has no public barrier with a timeout; its distributed client has.
    from jax._src.distributed import global_state

    global_state.client.wait_at_barrier(f"pushjax_run_trials_{next(_BARRIERS)}", 86_400_000)


def _to_host(a: jax.Array) -> np.ndarray:
    """The whole of a sharded result, in every process: with several processes, their
    shares are gathered (a collective, which every process calls in the same order)."""
    if not isinstance(a, jax.Array) or a.is_fully_addressable:
        return np.asarray(a)
    return np.asarray(multihost_utils.process_allgather(a, tiled=True))


@eqx.filter_jit
def _run_step(fn, config, trials, mesh: Mesh, vectorize: bool):
    """One block of trials on each device: `trials` is `devices × block` long.

    `vectorize`: the block is `vmap`ped (every lane runs until the block's slowest
    trial ends, and both sides of every value-dependent branch run) or, if False, run
    trial after trial with `lax.map` (each trial takes its own steps and branches).
    """

    def local(block):
        if vectorize:
            return jax.vmap(lambda tr: fn(config, tr))(block)
        return jax.lax.map(lambda tr: fn(config, tr), block)

    # check_vma=False: diffrax initialises its loop carries from unsharded constants.
    return jax.shard_map(
        local, mesh=mesh, in_specs=P("trials"), out_specs=P("trials"), check_vma=False
    )(trials)


def run_trials(
    config: TrialConfig,
    trials: Trial,
    *,
    block: int | None = None,
    vectorize: bool | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> TrialResult:
    """Run a batch of trials (leading axis) of `config.estimator` and return the batched
    `TrialResult` (NumPy).

    The batch is padded to a multiple of `devices × block` (padding repeats the first
    trial and is dropped) and split evenly over `jax.devices()` (a 1-D mesh; with
    several processes, the devices of all of them, and every process must call
    `run_trials` with the same arguments): device `d` takes trials `d`, `d + D`,
    `d + 2D`, ... of the `D` devices (round robin, so that a row of similar trials is
    spread over them). Each device runs its share `block` trials at a time (vmapped
    on accelerators, trial after trial on CPU), block after block; block `j` of
    every device runs in the `j`-th call of one jitted, sharded function (compiled
    once per config and shape). Each trial's result is its own: the device count and
    `block` change only the compiled program, and with it the last bits of times and
    errors (about 1e-13 relative in our runs); the process count, for the same
    devices, changes nothing. `block` defaults to the whole share of each device on
    accelerators; on CPU, where a block runs trial after trial, to
    `CPU_BLOCK` (64) for a continuous-time observer on exact readings and to
    `CPU_BLOCK_SAMPLED` (8) otherwise, or the whole share if smaller.
    `progress(done, total)` is called after each step (one block per device), from
    the calling thread.
    """
    leaves = jax.tree.leaves(trials)
    total = int(leaves[0].shape[0])
    mesh = _mesh()
    ndev = mesh.devices.size
    per_device = -(-total // ndev)
    cpu = jax.default_backend() == "cpu"
    if vectorize is None:
        vectorize = not cpu
    if block is None:
        block = (CPU_BLOCK if runs_jointly(config) else CPU_BLOCK_SAMPLED) if cpu else per_device
    block = max(1, min(int(block), per_device))
    steps = -(-per_device // block)
    padded = steps * block * ndev

    def split(a):
        # (padded, ...) -> (steps, devices * block, ...): step j holds block j of every
        # device's share, device-major, as the sharding splits it.
        a = np.asarray(a)
        if padded != total:
            a = np.concatenate([a, np.broadcast_to(a[:1], (padded - total, *a.shape[1:]))])
        # Trial i goes to device i % ndev (round robin), as position i // ndev of its
        # share: neighbouring trials (often of one row, with similar costs) spread over
        # the devices, which balances their loads.
        a = a.reshape(steps, block, ndev, *a.shape[1:]).swapaxes(1, 2)
        return a.reshape(steps, ndev * block, *a.shape[3:])

    host = jax.tree.map(split, trials)
    sharding = NamedSharding(mesh, P("trials"))
    parts = []
    for j in range(steps):
        step = jax.tree.map(lambda a, j=j: _to_devices(a[j], sharding), host)
        if j == 0:
            # Trace and lower (cached: the call below reuses both) under the lock;
            # the call then compiles (or loads from the persistent cache) and runs.
            with _TRACING:
                _run_step.lower(estimator_trial, config, step, mesh, vectorize)
        # Waiting for each step before the next (_to_host) costs the devices only the
        # host's copy of one step's results, and reports progress as the steps finish.
        results = _run_step(estimator_trial, config, step, mesh, vectorize)
        _meet(results)
        parts.append(jax.tree.map(_to_host, results))
        if progress is not None:
            progress(min((j + 1) * block * ndev, total), total)

    def join(*steps_out):
        # Inverse of `split`: back to (padded, ...) in the original order, then unpad.
        a = np.stack(steps_out).reshape(steps, ndev, block, *steps_out[0].shape[1:])
        return a.swapaxes(1, 2).reshape(padded, *a.shape[3:])[:total]

    return jax.tree.map(join, *parts)
