"""Shared readings for the maximum-likelihood tests (`test_mle.py`, `test_mle_online.py`).

The truth comes from `pushjax.simulate` (the event-driven simulator, tight tolerances),
sampled at `RATE`; the readings add the angle sensor's noise.
"""

from __future__ import annotations

import math

import jax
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


#: Every reading of the Table 1 object with `PUSH` in these tests lasts `DURATION`
#: seconds: one shape, so one compiled simulator and one compiled fit per estimator
#: serve every test of a file. 0.3 s: long enough that the Laplace intervals are
#: calibrated on the part of the edge the coverage tests draw u₀ from (`U0_RANGE`).
DURATION = 0.3

#: u₀ of the coverage trials (cm, Table 1's edge is (-3.92, 2.35)). Measured at 0.3 s
#: and σ = 0.5° (64 trials per contact model over the whole edge): frictionless
#: contact with u₀ < -2.5 has σ(û₀) > 0.1 cm and standardized errors up to 5.6, where
#: the likelihood is far from quadratic and the Laplace interval is not claimed to
#: hold; on this range |z| ≤ 4.3 and both contact models cover at 94%.
U0_RANGE = (-2.3, 2.0)


def batch_readings(system, u0s, duration, noise, key, push=PUSH):
    """One trial per `u0s` entry, each with its own key: `(x0s (N, 4), final (N, 4),
    data)`, `final` the simulator's state `(s, u, ω, v_T)` at the last sample and `data` an
    `MLEData` batch `(N, K)`. The simulator runs once per trial (one compile)."""
    sensor = pushjax.AngleSensor(rate=RATE, noise=noise)
    times = pushjax.sample_times(sensor, duration)
    x0s, finals, s_true = [], [], []
    for u0 in np.asarray(u0s, dtype=float):
        x0 = pushjax.initial_state(system, push, contact=u0, normal_angle=math.pi / 2)
        traj = pushjax.simulate(
            system, push, x0, duration, num_samples=times.shape[0], rtol=1e-11, atol=1e-11
        )
        assert bool(jnp.all(traj.valid))
        x0s.append(np.asarray(x0))
        finals.append([traj.s[-1], traj.u[-1], traj.omega[-1], traj.v_T[-1]])
        s_true.append(np.asarray(traj.s))
    keys = jax.random.split(key, len(x0s))
    s = jax.vmap(lambda s, k: pushjax.measure_angles(sensor, system.finger_radius, s, k))(
        jnp.asarray(np.stack(s_true)), keys
    )
    data = pushjax.MLEData(
        jnp.broadcast_to(times, s.shape), s, jnp.ones(s.shape, bool)
    )
    return jnp.asarray(np.stack(x0s)), np.asarray(finals, dtype=float), data


#: The false-alarm rate of each two-sided coverage check: 0.15% in each tail.
TAIL = 0.0015


def binomial_region(n: int, p: float, tail: float = TAIL) -> tuple[int, int]:
    """The acceptance region `[lo, hi]` of a count X ~ Binomial(n, p): the largest `lo`
    with P(X < lo) ≤ `tail` and the smallest `hi` with P(X > hi) ≤ `tail` (exact sums)."""
    pmf = [math.comb(n, k) * p**k * (1 - p) ** (n - k) for k in range(n + 1)]
    lo = 0
    while sum(pmf[: lo + 1]) <= tail:
        lo += 1
    hi = n
    while sum(pmf[hi:]) <= tail:
        hi -= 1
    return lo, hi


def rejection_probability(n: int, p_true: float, lo: int, hi: int) -> float:
    """P(X < lo or X > hi) for X ~ Binomial(n, p_true): the power of a region."""
    pmf = [math.comb(n, k) * p_true**k * (1 - p_true) ** (n - k) for k in range(n + 1)]
    return sum(pmf[:lo]) + sum(pmf[hi + 1 :])


#: The nominal levels checked and their normal quantiles: the 95% intervals the
#: estimator reports (their tails), and the 50% ones (their width: a count at 50% has
#: the largest variance-free leverage on a scale error, `check_coverage`).
LEVELS = ((0.95, 1.959963984540054), (0.5, 0.6744897501960817))


def check_coverage(z, names, what: str) -> None:
    """Two-sided coverage of standardized errors `z` `(N, P)` ((estimate − truth)/std):
    for each column and each of `LEVELS`, the count with |z| ≤ q must lie in the
    `binomial_region` of Binomial(N, level). Non-finite z fail."""
    z = np.asarray(z, dtype=float)
    n = z.shape[0]
    assert np.all(np.isfinite(z)), (what, z)
    for level, q in LEVELS:
        lo, hi = binomial_region(n, level)
        for name, col in zip(names, z.T):
            covered = int(np.sum(np.abs(col) <= q))
            assert lo <= covered <= hi, (what, name, level, covered, (lo, hi), np.round(col, 2))


def coverage_power(n: int, scale: float) -> dict[float, float]:
    """The probability that `check_coverage` rejects one column of n trials whose
    intervals are `scale` times the right width (Gaussian errors), at each level."""
    out = {}
    for level, q in LEVELS:
        lo, hi = binomial_region(n, level)
        p_true = math.erf(q * scale / math.sqrt(2))
        out[level] = rejection_probability(n, p_true, lo, hi)
    return out
