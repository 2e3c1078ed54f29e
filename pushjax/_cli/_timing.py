"""How long a command spends tracing, lowering and compiling with JAX, apart from running.

JAX reports each trace of a jitted function, each lowering to MLIR and each backend
compile (or load from the persistent compilation cache) as a monitoring event with
its duration (`jax.monitoring`; the event names are those of `jax._src.dispatch`).
`compile_timer` listens to them and takes the **union** of their time intervals, so
that a trace nested inside another (an inner `jit` traced while tracing the outer one)
is not counted twice. The rest of the wall time is running (and Python).
"""

from __future__ import annotations

import contextlib
import time

import jax.monitoring

__all__ = ["CompileTime", "compile_timer"]

#: The monitoring events of tracing, lowering and compiling (JAX 0.4.30 and later).
COMPILE_EVENTS = (
    "/jax/core/compile/jaxpr_trace_duration",
    "/jax/core/compile/jaxpr_to_mlir_module_duration",
    "/jax/core/compile/backend_compile_duration",
)


class CompileTime:
    """The compile intervals seen so far; `seconds` is the length of their union."""

    def __init__(self):
        self.intervals: list[tuple[float, float]] = []

    def add(self, end: float, duration: float) -> None:
        self.intervals.append((end - duration, end))

    @property
    def seconds(self) -> float:
        total, reach = 0.0, -float("inf")
        for start, end in sorted(self.intervals):
            if end <= reach:
                continue
            total += end - max(start, reach)
            reach = end
        return total


@contextlib.contextmanager
def compile_timer():
    """A context that yields a `CompileTime` of the tracing, lowering and compiling done
    inside it (module docs)."""
    timer = CompileTime()

    def listener(event, duration, **kwargs):
        if event in COMPILE_EVENTS:
            timer.add(time.perf_counter(), float(duration))

    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        yield timer
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)
