"""The checks behind `pushjax estimate`'s status flags (`_experiments/_recording_checks`),
each against a case whose answer is known without the code under test: the long-run
variance of an AR(1) process and of a fast sinusoid in closed form, parameters and
trajectories built to trip (or not trip) each threshold, a restart grid with a known
second basin. The flags produced by real fits are tested in `test_estimate.py`."""

import math

import numpy as np
import pytest

from pushjax._experiments._recording_checks import (
    AMBIGUITY_CHI2,
    LAG_WINDOW,
    SEPARATION_FRACTION,
    ambiguous_minima,
    contact_left,
    long_run_variance_ratio,
    on_edge_end,
    refined_alternatives,
    unidentified_parameters,
)

PERIOD = 0.004  # 250 Hz, as the MIT Push streams
LAGS = round(LAG_WINDOW / PERIOD)  # 50: 0.2 s at 250 Hz


def _bartlett_ar1(rho, lags):
    """τ of an AR(1) process with lag-one correlation ρ (ρ_k = ρ^k), Bartlett-weighted
    over `lags` lags: the exact expectation of the estimator, up to its O(1/K) bias."""
    k = np.arange(1, lags + 1)
    return 1.0 + 2.0 * np.sum((1.0 - k / (lags + 1)) * rho**k)


def test_white_noise_has_tau_near_one():
    """White noise: τ = 1. The Bartlett estimator's standard deviation is about
    sqrt(4 L / 3K) (Priestley 1981, 6.2.3) = 0.082 for L = 50, K = 10000 per component;
    the larger of two is within 5 of those (0.41) with a wide margin."""
    rng = np.random.default_rng(0)
    r = rng.standard_normal((10000, 2))
    tau = long_run_variance_ratio(r, np.ones(10000, bool), PERIOD)
    assert abs(tau - 1.0) < 5 * math.sqrt(4 * LAGS / (3 * 10000))
    # The larger component counts: one correlated component is enough.
    r[:, 1] = np.convolve(rng.standard_normal(10009), np.ones(10) / 10, mode="valid")
    assert long_run_variance_ratio(r, np.ones(10000, bool), PERIOD) > 4.0


@pytest.mark.parametrize("rho", [0.5, 0.9])
def test_correlated_noise_matches_the_ar1_long_run_variance(rho):
    """AR(1): the estimate against the Bartlett-weighted closed form (for ρ = 0.9 it is
    15.3, against (1 + ρ)/(1 − ρ) = 19 unweighted). Tolerance: the estimator's relative
    standard deviation sqrt(4L/3K) = 0.058 for K = 20000, times 5."""
    rng = np.random.default_rng(1)
    K = 20000
    e = rng.standard_normal(K)
    x = np.empty(K)
    x[0] = e[0] / math.sqrt(1 - rho**2)
    for k in range(1, K):
        x[k] = rho * x[k - 1] + e[k]
    tau = long_run_variance_ratio(x[:, None], np.ones(K, bool), PERIOD)
    expected = _bartlett_ar1(rho, LAGS)
    assert abs(tau / expected - 1.0) < 5 * math.sqrt(4 * LAGS / (3 * K)), (tau, expected)
    assert tau > 4.0 if rho == 0.9 else tau < 4.0  # the mismatch threshold splits them


def test_fast_vibration_does_not_count_as_mismatch():
    """A 14 Hz sinusoid (the arm's vibration) under 2 % white noise: its autocorrelation
    cos(2π f k h) summed with Bartlett's weights over 0.2 s (2.8 periods) is the Fejér
    kernel at f, (1/(L+1)) (sin(π f (L+1) h) / sin(π f h))², well below 1."""
    K = 2000
    t = PERIOD * np.arange(K)
    f = 14.0
    rng = np.random.default_rng(2)
    r = np.sin(2 * math.pi * f * t) + 0.02 * rng.standard_normal(K)
    tau = long_run_variance_ratio(r, np.ones(K, bool), PERIOD)
    x = math.pi * f * PERIOD
    fejer = (math.sin(x * (LAGS + 1)) / math.sin(x)) ** 2 / (LAGS + 1)
    assert abs(tau - fejer) < 0.1, (tau, fejer)
    assert tau < 1.0


def test_masked_samples_are_left_out():
    """Invalid samples hold garbage (1e9) that must not enter τ: with them masked the
    white-noise answer stands."""
    rng = np.random.default_rng(3)
    r = rng.standard_normal((4000, 2))
    valid = np.ones(4000, bool)
    valid[1000:1400] = False
    r[~valid] = 1e9
    tau = long_run_variance_ratio(r, valid, PERIOD)
    assert abs(tau - 1.0) < 5 * math.sqrt(4 * LAGS / (3 * 3600))


def test_unidentified_parameters():
    """Each rule of `not_identified` fires on its own case and not on a sound one."""
    length, r, force = 9.0, 0.475, 2e5
    sound = {
        "u0": (1.0, 0.3), "s0": (0.7, 0.02), "mu": (0.3, 0.02), "pressure": (0.4, 0.1),
        "bias_x": (1e5, 2e3), "bias_y": (-5e4, 2e3),
    }  # fmt: skip
    assert unidentified_parameters(sound, length, r, force) == []
    cases = {
        "u0": ((1.0, 83.0), "standard error 83 exceeds its range 9"),
        "mu": ((0.3, 0.31), "standard error 0.31 exceeds its range 0.3"),
        "mu_c": ((0.15, math.inf), "no standard error"),
        "pressure": ((1.0, 0.01), "sits on its bound"),
        "bias_x": ((1e5, 3e5), "exceeds its range 2e+05"),
        "s0": ((0.7, 1.6), "exceeds its range 1.49"),
    }
    for name, (value, words) in cases.items():
        out = unidentified_parameters(sound | {name: value}, length, r, force)
        assert len(out) == 1 and out[0].startswith(name) and words in out[0], (name, out)
    # μ at its lower bound (0) is not identified even with a small standard error.
    at_zero = unidentified_parameters({"mu": (0.0, 0.01)}, length, r, force)
    assert any("mu = 0 sits on its bound" in m for m in at_zero), at_zero


def test_contact_left():
    u = np.linspace(-1.0, 2.0, 100)
    force = np.full(100, 2e5)
    assert contact_left(u, -4.5, 4.5, force) is None
    # The contact reaches the edge's end at sample 60 and stays there.
    off = np.where(np.arange(100) >= 60, 4.5, u)
    assert "end of the edge at sample 60" in contact_left(off, -4.5, 4.5, force)
    # Only the last sample on the end: the window ends there, the model was not left.
    last = u.copy()
    last[-1] = 4.5
    assert contact_left(last, -4.5, 4.5, force) is None
    # The normal force drops to just below 2 % of its median: a separation.
    drop = force.copy()
    drop[70:] = 0.99 * SEPARATION_FRACTION * 2e5
    assert "separates) at sample 70" in contact_left(u, -4.5, 4.5, drop)
    drop[70:] = 1.01 * SEPARATION_FRACTION * 2e5
    assert contact_left(u, -4.5, 4.5, drop) is None


def test_ambiguous_minima():
    """A grid of 12 u₀ cells over a 9 cm edge with two basins: the second is reported
    when its cost is within `AMBIGUITY_CHI2` of the best, not otherwise, and a minimum
    next to the estimate (the same basin) never is."""
    cell = 9.0 / 12
    u = -4.5 + cell * (np.arange(12) + 0.5)
    best_u, best_cost = -2.2, 100.0
    cost = 100.0 + 50.0 * np.minimum((u - best_u) ** 2, (u - 2.5) ** 2 + 0.1)
    close = ambiguous_minima(cost[None], u, best_u, best_cost, cell)
    assert len(close) == 1 and abs(close[0][0] - u[np.argmin(np.abs(u - 2.5))]) < 1e-12
    assert 0 < close[0][1] < AMBIGUITY_CHI2
    far = cost + np.where(u > 0, AMBIGUITY_CHI2 + 1.0, 0.0)
    assert ambiguous_minima(far[None], u, best_u, best_cost, cell) == []
    # Rows of s₀ shifts: the best over the rows counts.
    rows = np.stack([far, cost])
    assert len(ambiguous_minima(rows, u, best_u, best_cost, cell)) == 1


def test_ambiguous_differences_count_for_less_when_the_residuals_are_correlated():
    """Δχ² ≈ 16 is decisive for white residuals, not for residuals of τ = 4 (the
    effective count of independent readings a quarter of theirs: 16/4 = 4 < 9)."""
    cell = 9.0 / 12
    u = -4.5 + cell * (np.arange(12) + 0.5)
    cost = 100.0 + 50.0 * np.minimum((u + 2.2) ** 2, (u - 2.5) ** 2 + 0.3)
    second = float(cost[np.argmin(np.abs(u - 2.5))]) - 100.0
    assert 9 < second < 4 * 9
    assert ambiguous_minima(cost[None], u, -2.2, 100.0, cell) == []
    assert len(ambiguous_minima(cost[None], u, -2.2, 100.0, cell, tau=4.0)) == 1


def test_refined_alternatives():
    """A fit's refined starts: an end in another basin within `AMBIGUITY_CHI2` is an
    alternative (the lowest of those within two cells of each other, once), an end in
    the estimate's own basin or a failed one (inf) is not, and τ scales the test."""
    cell = 0.75
    best_u, best_cost = -1.0, 200.0
    ends = np.array([-1.0, -0.9, 1.5, 1.6, 3.5, 0.2])
    costs = np.array([200.0, 200.5, 205.0, 204.0, 230.0, np.inf])
    found = refined_alternatives(ends, costs, best_u, best_cost, cell)
    assert found == [(1.6, 4.0)]
    assert refined_alternatives(ends, costs, best_u, best_cost, cell, tau=4.0) == [
        (1.6, 4.0),
        (3.5, 30.0),
    ]
    assert refined_alternatives(ends[:2], costs[:2], best_u, best_cost, cell) == []


def test_u0_a_few_micrometres_from_the_end_is_on_the_bound():
    """The projected steps stop short of the edge's end: u₀ = −4.499996 on [−4.5, 4.5]
    (a shared recording's fit, reported `ok` before) is on the bound; 0.1 mm inside
    (1.1e-3 of the length) is not."""
    assert on_edge_end(-4.499996, -4.5, 4.5) and on_edge_end(4.5, -4.5, 4.5)
    assert not on_edge_end(-4.5 + 0.0099, -4.5, 4.5)
    assert on_edge_end(-4.5 + 0.0089, -4.5, 4.5)
    assert not on_edge_end(0.0, -4.5, 4.5)
