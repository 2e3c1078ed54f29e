"""Batches: stacking single-sample pytrees for `jax.vmap`, and `simulate` over a batch
of initial states, sharded over the devices and run a chunk at a time."""

from __future__ import annotations

import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import PartitionSpec

from .._errors import InputError
from ._simulate import simulate
from ._trajectory import Trajectory

__all__ = ["simulate_batch", "stack"]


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


#: Trials a CPU device runs at once by default (`simulate_batch`'s `chunk="auto"`).
#: A vmapped block waits for its slowest trial and streams its whole state through
#: memory at every step; on 2 cores, blocks of 500 ran N = 10⁴ pushes at 1.5x the
#: push-seconds per second of one block per device (docs/scaling.md).
CPU_CHUNK = 500


def _layout(num_trials: int, num_devices: int, chunk: int | None) -> tuple[int, int]:
    """`(chunks, chunk)` per device: the fewest chunks of at most `chunk` trials that
    hold the device's share, made equal in size (so that one program serves them all,
    with the least padding)."""
    share = math.ceil(num_trials / num_devices)
    if chunk is None or chunk >= share:
        return 1, share
    chunks = math.ceil(share / chunk)
    return chunks, math.ceil(share / chunks)


@functools.lru_cache(maxsize=32)
def _mesh(devices: tuple) -> jax.sharding.Mesh:
    """The 1-D mesh `("trials",)` over `devices`: one object for the program and for the
    sharding of its input."""
    return jax.sharding.Mesh(np.array(devices), ("trials",))


@functools.lru_cache(maxsize=32)
def _program(devices: tuple, chunks: int, chunk: int, options: tuple):
    """The jitted batch program for this device layout and `simulate` options: a
    `shard_map` over `devices` (or the plain program on one) of `lax.map` over
    `chunks` vmapped chunks of `chunk` trials."""
    kwargs = dict(options)

    def per_device(dynamic, static, states, duration):
        system, push = eqx.combine(dynamic, static)

        def one(x0):
            return simulate(system, push, x0, duration, **kwargs)

        if chunks == 1:
            return jax.vmap(one)(states)
        blocks = states.reshape(chunks, chunk, states.shape[-1])
        out = jax.lax.map(jax.vmap(one), blocks)
        return jax.tree.map(lambda a: a.reshape(chunks * chunk, *a.shape[2:]), out)

    if len(devices) == 1:
        body = per_device
    else:
        mesh = _mesh(devices)

        def body(dynamic, static, states, duration):
            # check_vma=False: diffrax's `error_if` branches do not carry shard_map's
            # varying-axis types.
            return jax.shard_map(
                lambda d, x, t: per_device(d, static, x, t),
                mesh=mesh,
                in_specs=(PartitionSpec(), PartitionSpec("trials"), PartitionSpec()),
                out_specs=PartitionSpec("trials"),
                check_vma=False,
            )(dynamic, states, duration)

    return jax.jit(body, static_argnums=1)


def simulate_batch(
    system,
    push,
    states0,
    duration,
    *,
    num_samples: int = 301,
    rtol: float = 1e-10,
    atol: float = 1e-10,
    max_steps: int = 4096,
    max_switches: int = 16,
    chunk: int | str | None = "auto",
    devices=None,
) -> Trajectory:
    """`pushjax.simulate` of one push from each of `N` initial states: the batch is
    sharded over `devices` and each device runs its share `chunk` trials at a time.

    Trial `i` of the result equals `simulate(system, push, states0[i], duration, ...)`
    (to round-off: a vmapped solve may take its steps in another order of floating
    point operations); `jax.vmap(simulate)` over the same states gives the same
    trajectories, on one device and in one block. The result is a `Trajectory` with a
    leading axis of length `N`; a trial's failure is its own `outcome`.

    **Arguments:** `system`, `push`, `duration` and the keyword options as in
    `pushjax.simulate` (one system and one push for the whole batch); `states0` `(N, 4)`
    the initial states `(s, u, omega, v_T)`;

    - `chunk`: trials a device runs at once, vmapped (a positive integer); `None` for
      the device's whole share in one block; `"auto"` (default) for 500 (`CPU_CHUNK`)
      on CPU devices and the whole share on accelerators. A block waits for its
      slowest trial, so smaller chunks waste less of a CPU's lanes.
    - `devices`: the devices to shard over (default `jax.local_devices()`). On CPU the
      devices are the cores only if JAX was started with one device per core, e.g.
      `jax.config.update("jax_num_cpu_devices", os.cpu_count())` before JAX's first
      use (docs/scaling.md); pushjax sets no such global option itself.

    The batch is padded with copies of its last state to fill equal chunks on every
    device, and the padding is dropped from the result. One program is compiled per
    layout (device count, chunks and chunk size) and options: new states, systems or
    pushes of the same shapes reuse it.

    Raises `pushjax.InputError` for `states0` not of shape `(N, 4)` with N ≥ 1, or a
    `chunk` that is not a positive integer, `None` or `"auto"`.
    """
    states = jnp.asarray(states0, dtype=float)
    if states.ndim != 2 or states.shape[0] < 1 or states.shape[1] != 4:
        raise InputError(
            f"simulate_batch.states0: must have shape (N, 4), (s, u, omega, v_T) per "
            f"trial, got {tuple(states.shape)}"
        )
    devices = tuple(jax.local_devices() if devices is None else devices)
    if not devices:
        raise InputError("simulate_batch.devices: needs at least one device")
    if chunk == "auto":
        chunk = CPU_CHUNK if devices[0].platform == "cpu" else None
    elif chunk is not None and (
        isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer)) or chunk < 1
    ):
        raise InputError(
            f"simulate_batch.chunk: must be a positive integer, None or 'auto', got {chunk!r}"
        )
    n = states.shape[0]
    chunks, size = _layout(n, len(devices), chunk)
    total = len(devices) * chunks * size
    if total > n:
        states = jnp.concatenate([states, jnp.broadcast_to(states[-1], (total - n, 4))])
    if len(devices) > 1:
        sharding = jax.sharding.NamedSharding(_mesh(devices), PartitionSpec("trials"))
        states = jax.device_put(states, sharding)
    else:
        states = jax.device_put(states, devices[0])
    dynamic, static = eqx.partition((system, push), eqx.is_array)
    options = (
        ("num_samples", int(num_samples)),
        ("rtol", float(rtol)),
        ("atol", float(atol)),
        ("max_steps", int(max_steps)),
        ("max_switches", int(max_switches)),
    )
    run = _program(devices, chunks, size, options)
    out = run(dynamic, static, states, jnp.asarray(duration, dtype=float))
    return jax.tree.map(lambda a: a[:n], out)
