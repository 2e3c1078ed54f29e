"""The contact-angle sensor: sample times, noise statistics, offset, zero-order hold."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pushjax


def test_sample_times_include_both_ends():
    sensor = pushjax.AngleSensor()
    t = np.asarray(pushjax.sample_times(sensor, 1.5))
    assert t.shape == (3001,)
    assert t[0] == 0.0 and t[-1] == 1.5
    np.testing.assert_allclose(np.diff(t), 1 / 2000.0, rtol=1e-12)


def test_noise_and_offset_statistics():
    # Readings of a constant contact: mean = truth + r·offset, std = r·σ (in radians),
    # within 6 standard errors over 20 000 samples.
    sensor = pushjax.AngleSensor(noise=0.5, offset=0.8)
    r, s_true = 1.3, jnp.full(20000, 2.0)
    s = np.asarray(pushjax.measure_angles(sensor, r, s_true, jax.random.PRNGKey(3)))
    sigma = r * math.radians(0.5)
    assert abs(s.mean() - (2.0 + r * math.radians(0.8))) < 6 * sigma / math.sqrt(s.size)
    assert abs(s.std() - sigma) < 6 * sigma / math.sqrt(2 * s.size)


def test_zero_noise_is_exact():
    sensor = pushjax.AngleSensor(noise=0.0)
    s_true = jnp.linspace(0.0, 1.0, 11)
    s = pushjax.measure_angles(sensor, 1.0, s_true, jax.random.PRNGKey(0))
    np.testing.assert_array_equal(np.asarray(s), np.asarray(s_true))


def test_zero_order_hold_is_right_continuous_and_exact_at_samples():
    sensor = pushjax.AngleSensor(rate=4.0)
    t = pushjax.sample_times(sensor, 1.0)  # 0, 0.25, ..., 1
    values = jnp.arange(5.0)
    hold = jax.jit(lambda x: pushjax.held_sample(t, values, x))
    assert float(hold(0.0)) == 0.0
    assert float(hold(jnp.nextafter(0.25, 0.0))) == 0.0
    assert float(hold(0.25)) == 1.0
    assert float(hold(0.6)) == 2.0
    assert float(hold(1.0)) == 4.0
    assert float(hold(7.0)) == 4.0  # clamped past the last sample
    assert float(hold(-1.0)) == 0.0


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"rate": 0}, "sensor.rate"),
        ({"noise": -1}, "sensor.noise"),
        ({"offset": math.inf}, "offset"),
    ],
)
def test_validation(kwargs, message):
    with pytest.raises(ValueError, match=message):
        pushjax.AngleSensor(**kwargs)
