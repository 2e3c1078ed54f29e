"""Shared readings for the maximum-likelihood tests (`test_mle.py`, `test_mle_online.py`).

The truth comes from `pushjax.simulate` (the event-driven simulator, tight tolerances),
sampled at `RATE`; the readings add the angle sensor's noise.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

import pushjax

PUSH = pushjax.Push([0.0, 5.0])
RATE = 2000.0


def readings(system, u0, duration, noise, key, push=PUSH):
    """Sampled truth from the simulator, and readings with `noise` degrees."""
    x0 = pushjax.initial_state(system, push, contact=u0, normal_angle=math.pi / 2)
    sensor = pushjax.AngleSensor(rate=RATE, noise=max(noise, 1e-12))
    times = pushjax.sample_times(sensor, duration)
    traj = pushjax.simulate(
        system, push, x0, duration, num_samples=times.shape[0], rtol=1e-11, atol=1e-11
    )
    assert bool(jnp.all(traj.valid))
    np.testing.assert_allclose(traj.t, times, atol=1e-15)
    if noise == 0:
        s = traj.s
    else:
        s = pushjax.measure_angles(sensor, system.finger_radius, traj.s, key)
    data = pushjax.MLEData(times, s, jnp.ones(times.shape, bool))
    return x0, traj, data
