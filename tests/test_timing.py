"""`pushjax._cli._timing`: the time spent compiling, apart from running."""

import jax
import jax.numpy as jnp

from pushjax._cli._timing import CompileTime, compile_timer


def test_union_of_intervals_counts_nested_time_once():
    t = CompileTime()
    for end, duration in ((2.0, 2.0), (3.0, 2.0), (2.5, 0.5), (6.0, 1.0)):
        t.add(end, duration)
    # [0, 2] ∪ [1, 3] ∪ [2, 2.5] ∪ [5, 6] = [0, 3] ∪ [5, 6]
    assert t.seconds == 4.0
    assert CompileTime().seconds == 0.0


def test_a_first_call_compiles_and_a_second_does_not():
    @jax.jit
    def inner(x):
        return jnp.sin(x) * 2.0

    @jax.jit
    def outer(x):
        for _ in range(5):
            x = inner(x) + jnp.cos(x)
        return x

    x = jnp.linspace(0.0, 1.0, 7)
    with compile_timer() as first:
        outer(x).block_until_ready()
    with compile_timer() as second:
        outer(x).block_until_ready()
    assert first.seconds > 0.0 and len(first.intervals) >= 3  # trace, lower, compile
    assert second.seconds == 0.0 and second.intervals == []
