"""Several processes, one batch: `jax.distributed` for `run_trials` and `table1`.

Every process runs the same program (JAX's multi-controller model): each calls
`initialize_distributed` first, then the same `table1` or `run_trials` with the same
arguments. `jax.devices()` then lists the devices of every process; `run_trials`
splits the trials over all of them, each process feeds only its own devices, and every
process gets every trial's result back (`process_allgather`). Results do not depend on
the number of processes.
"""

from __future__ import annotations

import jax

from .._errors import InputError

__all__ = ["check_distributed", "initialize_distributed"]


def _name(arg: str, cli: bool) -> str:
    return "--" + arg.replace("_", "-") if cli else arg


def check_distributed(
    coordinator: str | None = None,
    num_processes: int | None = None,
    process_id: int | None = None,
    *,
    cli: bool = False,
) -> None:
    """Validate `initialize_distributed`'s arguments without starting anything.

    Raises `InputError` for an address that is not `HOST:PORT` (port 1-65535), a
    process count below 1, or a process id outside `0 .. num_processes - 1`. `cli`
    names the arguments as the command line's flags (`--num-processes`).
    """
    if coordinator is not None:
        host, sep, port = str(coordinator).rpartition(":")
        if not (sep and host and port.isdigit() and 1 <= int(port) <= 65535) or any(
            c.isspace() for c in str(coordinator)
        ):
            raise InputError(
                f"{_name('coordinator', cli)}: must be HOST:PORT (e.g. 10.0.0.1:1234, "
                f"port 1-65535), got {coordinator!r}"
            )
    for arg, value, low in (("num_processes", num_processes, 1), ("process_id", process_id, 0)):
        if value is not None and (isinstance(value, bool) or not isinstance(value, int)):
            raise InputError(f"{_name(arg, cli)}: must be an integer, got {value!r}")
        if value is not None and value < low:
            raise InputError(f"{_name(arg, cli)}: must be >= {low}, got {value}")
    if num_processes is not None and process_id is not None and process_id >= num_processes:
        raise InputError(
            f"{_name('process_id', cli)}: must be in 0 .. {num_processes - 1} "
            f"({_name('num_processes', cli)} {num_processes}), got {process_id}"
        )


def initialize_distributed(
    coordinator: str | None = None,
    num_processes: int | None = None,
    process_id: int | None = None,
) -> None:
    """Join this process to a multi-process JAX run (`jax.distributed.initialize`).

    Call it first, before anything runs on JAX (an array, `jax.devices()`, a
    computation), in every process; then call the same `table1` or `run_trials` in
    every process. Its trials are split over the devices of all processes and every
    process gets all the results; print or write them from process 0
    (`jax.process_index() == 0`).

    **Arguments** (each may be left out where JAX finds it, see below):

    - `coordinator`: `"HOST:PORT"` of process 0, where it starts the coordination
      service; every process gives the same one.
    - `num_processes`: the number of processes, >= 1.
    - `process_id`: this process's id, `0 .. num_processes - 1`.

    JAX fills in what is left out from the environment: `JAX_COORDINATOR_ADDRESS` for
    the address, and under a cluster launcher it detects (SLURM's `srun`, Open MPI's
    `mpirun`, Cloud TPU, Kubernetes) all three, with the port from
    `JAX_COORDINATOR_PORT` if set. JAX 0.10 reads no variable for the count or the id
    outside such a launcher.

    On CPU the processes exchange results with Gloo over TCP: this sets
    `jax_cpu_collectives_implementation` to `"gloo"` unless it is set (JAX's default
    since 0.5; `"mpi"` needs an MPI build). It affects only the CPU backend.

    Raises `InputError` for bad arguments (before starting anything) and when JAX
    cannot start: no address and no cluster found, backends already initialised, or
    already called.
    """
    check_distributed(coordinator, num_processes, process_id)
    if jax.distributed.is_initialized():
        raise InputError("initialize_distributed: already called in this process")
    if getattr(jax.config, "jax_cpu_collectives_implementation", None) is None:
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
    try:
        jax.distributed.initialize(
            coordinator_address=coordinator, num_processes=num_processes, process_id=process_id
        )
    except (RuntimeError, ValueError) as e:
        hint = ""
        if "should be defined" in str(e):
            hint = (
                "; give the coordinator address, the number of processes and this "
                "process's id, or run under a launcher JAX detects (SLURM srun, Open MPI "
                "mpirun, Cloud TPU, Kubernetes)"
            )
        raise InputError(f"jax.distributed.initialize: {str(e).rstrip('.')}{hint}") from e
