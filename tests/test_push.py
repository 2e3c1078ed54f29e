"""Finger motion of a Push against direct integration of its acceleration profile."""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate

import pushjax

_finger_motion = jax.jit(pushjax.finger_motion)
_d_finger_motion_dt = jax.jit(jax.jacfwd(pushjax.finger_motion, argnums=1))


def _acceleration(rows, t):
    """The profile as specified: row k = [D_k, a_x, a_y] on [t_k, t_k + D_k), zero after."""
    start = 0.0
    for duration, ax, ay in rows:
        if start <= t < start + duration:
            return np.array([ax, ay])
        start += duration
    return np.zeros(2)


def _reference(rows, p0, v0, t):
    """v = v0 + ∫₀ᵗ a, p = p0 + v0 t + ∫₀ᵗ (t - s) a(s) ds, by adaptive quadrature."""
    breaks = np.cumsum([r[0] for r in rows]) if len(rows) else np.array([])
    points = [b for b in breaks if 0 < b < t] or None
    vel, pos = np.array(v0, dtype=float), np.array(p0, dtype=float) + np.array(v0) * t
    for i in range(2):
        if t <= 0:
            continue
        kw = {"points": points, "epsabs": 1e-13, "epsrel": 1e-13, "limit": 200}
        with warnings.catch_warnings():
            # quad may report round-off at ~1e-15, far below what is asserted.
            warnings.simplefilter("ignore", integrate.IntegrationWarning)
            vel[i] += integrate.quad(lambda s: _acceleration(rows, s)[i], 0, t, **kw)[0]
            pos[i] += integrate.quad(lambda s: (t - s) * _acceleration(rows, s)[i], 0, t, **kw)[0]
    return pos, vel


segments = st.lists(
    st.tuples(
        st.sampled_from([0.0, 0.1, 0.25]) | st.floats(0.01, 1.0),
        st.floats(-50, 50, allow_subnormal=False),
        st.floats(-50, 50, allow_subnormal=False),
    ),
    min_size=0,
    max_size=4,
)


@settings(max_examples=30, deadline=None)
@given(
    segments,
    st.tuples(st.floats(-5, 5, allow_subnormal=False), st.floats(-5, 5, allow_subnormal=False)),
    st.tuples(st.floats(-5, 5, allow_subnormal=False), st.floats(-5, 5, allow_subnormal=False)),
    st.lists(st.floats(0.0, 1.0), min_size=3, max_size=3),
)
def test_finger_motion_matches_integration(rows, p0, v0, fractions):
    push = pushjax.Push(v0, [list(r) for r in rows], position=p0)
    total = sum(r[0] for r in rows)
    jumps = np.cumsum([r[0] for r in rows])
    for t in [f * (total + 0.5) for f in fractions] + list(jumps) + [total + 0.3]:
        pos, vel, acc = _finger_motion(push, t)
        ref_pos, ref_vel = _reference(rows, p0, v0, t)
        np.testing.assert_allclose(pos, ref_pos, rtol=1e-12, atol=1e-11)
        np.testing.assert_allclose(vel, ref_vel, rtol=1e-12, atol=1e-11)
        if np.all(np.abs(t - jumps) > 1e-9):  # right-continuity is tested separately
            np.testing.assert_allclose(acc, _acceleration(rows, t), rtol=0, atol=0)


def test_after_the_last_segment():
    push = pushjax.Push([1.0, 2.0], [[0.5, 4.0, -2.0]], position=[3.0, -1.0])
    for t in (0.5, 0.75, 2.0):
        pos, vel, acc = _finger_motion(push, t)
        np.testing.assert_allclose(vel, [3.0, 1.0], rtol=1e-15)
        np.testing.assert_allclose(pos, [3 + 0.5 + 0.5 + 3 * (t - 0.5), -1 + 1 - 0.25 + t - 0.5])
        assert np.all(np.asarray(acc) == 0.0)


def test_constant_velocity_push():
    push = pushjax.Push([0.0, 5.0])
    assert pushjax.jump_times(push).shape == (0,)
    pos, vel, acc = _finger_motion(push, 0.7)
    np.testing.assert_allclose(pos, [0.0, 3.5], rtol=1e-15)
    np.testing.assert_allclose(vel, [0.0, 5.0])
    assert np.all(np.asarray(acc) == 0.0)


def test_time_derivatives():
    """d p/dt = v and d v/dt = a (autodiff through the closed forms), off the jumps."""
    push = pushjax.Push([1.0, -2.0], [[0.3, 4.0, 1.0], [0.45, -7.0, 2.0]], position=[1, 2])
    for t in (0.1, 0.5, 1.0):
        pos, vel, acc = _finger_motion(push, t)
        dpos, dvel, _ = _d_finger_motion_dt(push, t)
        np.testing.assert_allclose(dpos, vel, rtol=1e-14)
        np.testing.assert_allclose(dvel, acc, rtol=1e-14)


def test_vmap_over_time_equals_loop():
    push = pushjax.Push([1.0, -2.0], [[0.3, 4.0, 1.0], [0.45, -7.0, 2.0]])
    ts = jnp.linspace(0.0, 1.2, 13)
    batched = jax.jit(jax.vmap(pushjax.finger_motion, in_axes=(None, 0)))(push, ts)
    for i, t in enumerate(ts):
        for b, s in zip(batched, _finger_motion(push, t)):
            np.testing.assert_allclose(b[i], s, rtol=1e-15, atol=1e-15)


# --- Right-continuity at the jumps ----------------------------------------------------


def _check_right_continuity(rows):
    push = pushjax.Push([0.0, 1.0], rows)
    jumps = np.asarray(pushjax.jump_times(push))
    np.testing.assert_allclose(jumps, np.cumsum([r[0] for r in rows]), rtol=1e-15)
    for k, t in enumerate(jumps):
        # At a jump the acceleration is the next segment's (one of positive duration).
        following = [r for r in rows[k + 1 :] if r[0] > 0]
        expected = np.array(following[0][1:]) if following else np.zeros(2)
        pos, vel, acc = _finger_motion(push, t)
        np.testing.assert_array_equal(acc, expected, err_msg=f"acceleration at jump {k}")
        # Position and velocity are continuous there.
        pos_l, vel_l, _ = _finger_motion(push, t * (1 - 1e-13))
        np.testing.assert_allclose(pos_l, pos, atol=1e-11)
        np.testing.assert_allclose(vel_l, vel, atol=1e-10)


def test_right_continuity_at_dyadic_jumps():
    """Durations exact in binary, so every sum and difference is exact."""
    _check_right_continuity([[0.25, 0.0, 1.0], [0.5, 0.0, -600.0], [0.125, 3.0, 0.0]])


def test_zero_duration_segment_is_never_active():
    rows = [[0.5, 1.0, 0.0], [0.0, 100.0, 100.0], [0.5, 0.0, 1.0]]
    _check_right_continuity(rows)
    _, vel, _ = _finger_motion(pushjax.Push([0.0, 0.0], rows), 1.0)
    np.testing.assert_allclose(vel, [0.5, 0.5], rtol=1e-15)


@pytest.mark.parametrize(
    "rows",
    [
        [[0.2, 0.0, 1.0], [0.4, 0.0, -600.0]],
        [[0.1, 1.0, 0.0], [0.2, 2.0, 0.0], [0.3, 3.0, 0.0]],
    ],
)
def test_right_continuity_at_inexact_jumps(rows):
    _check_right_continuity(rows)


# --- Validation -----------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (
            {"velocity": [1.0, 2.0, 3.0]},
            r"^push\.velocity: must be a pair of numbers \[x, y\], got shape \(3,\)$",
        ),
        (
            {"velocity": 5.0},
            r"^push\.velocity: must be a pair of numbers \[x, y\], got shape \(\)$",
        ),
        ({"velocity": "fast"}, r"^push\.velocity: must be a pair of numbers \[x, y\], got 'fast'$"),
        (
            {"velocity": [np.nan, 1.0]},
            r"^push\.velocity: values must be finite, got \[nan, 1\.0\]$",
        ),
        ({"velocity": [np.inf, 1.0]}, r"^push\.velocity: values must be finite"),
        ({"position": [0.0, np.nan]}, r"^push\.position: values must be finite"),
        ({"position": [[0.0, 1.0]]}, r"^push\.position: must be a pair of numbers"),
        (
            {"accelerations": [[1.0, 2.0]]},
            r"^push\.acceleration: must be a list of \[duration, ax, ay\] rows, got shape \(1, 2\)",
        ),
        (
            {"accelerations": [1.0, 2.0, 3.0]},
            r"^push\.acceleration: must be a list of \[duration, ax, ay\] rows, got shape \(3,\)$",
        ),
        (
            {"accelerations": [[0.5, 1, 1], [0.5, np.nan, 0]]},
            r"^push\.acceleration\[1\]: values must be finite, got \[0\.5, nan, 0\.0\]$",
        ),
        ({"accelerations": [[np.inf, 1, 1]]}, r"^push\.acceleration\[0\]: values must be finite"),
        (
            {"accelerations": [[0.5, 1, 1], [-0.1, 0, 0]]},
            r"^push\.acceleration\[1\]: duration must be >= 0, got -0\.1$",
        ),
    ],
)
def test_invalid_push(kwargs, message):
    args = {"velocity": [0.0, 5.0], **kwargs}
    with pytest.raises(ValueError, match=message):
        pushjax.Push(**args)


def test_invalid_push_uses_where():
    with pytest.raises(ValueError, match=r"^trial\[3\]\.push\.velocity: values must be finite"):
        pushjax.Push([np.nan, 0.0], where="trial[3].push")
    with pytest.raises(ValueError, match=r"^trial\[3\]\.push\.acceleration\[0\]: duration"):
        pushjax.Push([0.0, 0.0], [[-1.0, 0.0, 0.0]], where="trial[3].push")


@pytest.mark.parametrize("accelerations", [5.0, [[0.5, 1.0, 1.0], [0.5, 1.0]], [["a", 1, 1]]])
def test_malformed_accelerations_name_the_key(accelerations):
    with pytest.raises(ValueError, match=r"^push\.acceleration"):
        pushjax.Push([0.0, 5.0], accelerations)
