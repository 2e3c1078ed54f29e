"""The force-sensor model and the contact angle it reads, against explicit formulas."""

import math

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pushjax
from tests import calibration_cases as cases

_reading = jax.jit(jax.vmap(pushjax.sensor_reading, in_axes=(None, 0)))
_force = jax.jit(jax.vmap(pushjax.sensor_force, in_axes=(None, 0)))
_angle = jax.jit(jax.vmap(pushjax.contact_angle, in_axes=(None, 0, 0)))
_finger_force = jax.jit(jax.vmap(pushjax.finger_force, in_axes=(None, 0, 0, 0)))


def _random_sensor(rng):
    return pushjax.ForceSensor(
        rng.normal(0, 500, 2), rng.uniform(-0.2, 0.2), rng.uniform(0.8, 1.2, 2)
    )


def test_reading_matches_the_bridge_formula():
    """raw = diag(k) R(δ)ᵀ f + b, written out component by component."""
    rng = np.random.default_rng(0)
    sensor = _random_sensor(rng)
    f = rng.normal(0, 2e4, (50, 2))
    b, d, k = np.asarray(sensor.offset), float(sensor.rotation), np.asarray(sensor.gain)
    # Components of f along the gauge axes e1 = (cos δ, sin δ), e2 = (-sin δ, cos δ).
    e1, e2 = np.array([math.cos(d), math.sin(d)]), np.array([-math.sin(d), math.cos(d)])
    expected = np.stack([k[0] * f @ e1 + b[0], k[1] * f @ e2 + b[1]], axis=1)
    # Round-off: |f| ~ 2e4 dyn times a few ε is ~1e-11 dyn (atol for readings near 0).
    np.testing.assert_allclose(_reading(sensor, jnp.asarray(f)), expected, rtol=1e-13, atol=1e-9)
    np.testing.assert_allclose(_force(sensor, _reading(sensor, jnp.asarray(f))), f, atol=1e-9)


def test_finger_force_is_the_reaction_in_the_contact_frame():
    system = cases.system()
    s, f_n, f_t = 0.7, 2.5e4, -3e3
    phi = s / float(system.finger_radius)
    n = np.array([math.cos(phi), math.sin(phi)])
    t = np.array([-n[1], n[0]])
    np.testing.assert_allclose(  # one rotation: a few ε
        pushjax.finger_force(system, s, f_n, f_t), -(f_n * n + f_t * t), rtol=1e-14
    )


def test_contact_angle_undoes_offset_rotation_and_gain():
    """A frictionless contact force at angle φ reads back as φ, on the branch asked for."""
    rng = np.random.default_rng(1)
    sensor = _random_sensor(rng)
    phi = rng.uniform(-10, 10, 200)
    magnitude = rng.uniform(1e3, 5e4, 200)
    f = -magnitude[:, None] * np.stack([np.cos(phi), np.sin(phi)], axis=1)
    reference = phi + rng.uniform(-3.0, 3.0, 200)  # within π of the truth
    got = _angle(sensor, _reading(sensor, jnp.asarray(f)), jnp.asarray(reference))
    # Round-off of the inverse and atan2, relative ε on angles up to |φ| = 10 rad.
    np.testing.assert_allclose(got, phi, atol=1e-12)


def test_uncorrected_offset_biases_the_angle_by_its_normal_component():
    """To first order the angle error is b⊥/|f| (the scale of the paper's 1° bias)."""
    phi, magnitude = math.pi / 2, 2.5e4
    f = -magnitude * np.array([math.cos(phi), math.sin(phi)])
    biased = pushjax.ForceSensor([400.0, 0.0])
    raw = pushjax.sensor_reading(biased, f)
    error = float(pushjax.contact_angle(pushjax.ForceSensor(), raw, phi)) - phi
    # The read direction is that of -(f + b) = (-b_x, |f|): turned ccw by atan(b_x/|f|),
    # exactly (the tolerance is round-off).
    assert error == pytest.approx(math.atan2(400.0, magnitude), rel=1e-12)


def test_contact_angle_at_zero_force_is_the_reference_with_finite_gradients():
    sensor = pushjax.ForceSensor([10.0, -5.0])
    raw = sensor.offset  # exactly no force after the offset
    angle = pushjax.contact_angle(sensor, raw, 0.3)
    assert float(angle) == 0.3
    grad = jax.grad(lambda r: pushjax.contact_angle(sensor, r, 0.3))(raw)
    assert np.all(np.isfinite(grad)) and np.all(np.asarray(grad) == 0.0)
    # Away from zero the gradient is the usual one of atan2: finite and nonzero.
    grad = jax.grad(lambda r: pushjax.contact_angle(sensor, r, 0.3))(raw + jnp.array([0.0, -1.0]))
    assert np.all(np.isfinite(grad)) and np.any(np.asarray(grad) != 0.0)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"gain": [1.0, 0.0]}, "sensor.gain: both gains must be > 0"),
        ({"offset": [1.0, float("nan")]}, "sensor.offset: values must be finite"),
        ({"offset": [1.0, 2.0, 3.0]}, "sensor.offset: must be a pair"),
        ({"rotation": float("inf")}, "sensor.rotation: must be finite"),
        ({"rotation": "x"}, "sensor.rotation: must be a number"),
    ],
)
def test_sensor_validation_names_the_field(kwargs, message):
    with pytest.raises(ValueError, match=message):
        pushjax.ForceSensor(**kwargs)


def _simulated_readings(system, push, x0):
    """`pushjax.simulate` of the push on the recording grid (`cases.DURATION` at
    `cases.RATE`, 201 samples) and the ideal sensor's readings (zero offsets, unit
    gains, no noise) of the simulated force on the finger.

    The sensor model and `finger_force` applied to a plain `simulate`, not
    `synthetic_recording`, whose simulation also carries the derivative in u0 for the
    calibration: its compile is about three times as long (455 s against 153 s on a
    busy machine, no cache), and `test_calibration.py` tests it."""
    n = int(round(cases.DURATION * cases.RATE)) + 1
    traj = pushjax.simulate(system, push, x0, cases.DURATION, num_samples=n)
    assert int(traj.outcome) == pushjax.Outcome.COMPLETED and bool(np.all(traj.valid))
    force = _finger_force(system, traj.s, traj.f_n, traj.f_t)
    return traj, np.asarray(_reading(pushjax.ForceSensor(), force))


def test_sensor_round_trip_angle_equals_s_over_r():
    """Sensor model → angle, zero offsets, frictionless push: the angle is exactly s/r.

    (The second half of the round trip, angle → observer, is in
    `test_sensor_round_trip_through_the_observer`.)
    """
    system = cases.system()
    velocity, segments, u0 = cases.PUSHES[0]
    push = pushjax.Push(velocity, segments)
    x0 = pushjax.initial_state(system, push, u0, cases.NORMAL_ANGLE)
    traj, raw = _simulated_readings(system, push, x0)
    s = np.asarray(traj.s)
    r = float(system.finger_radius)
    assert np.all(np.asarray(traj.f_n) > 0)  # pushing: the force has a direction
    phi = _angle(pushjax.ForceSensor(), jnp.asarray(raw), jnp.asarray(s / r))
    np.testing.assert_allclose(phi, s / r, atol=1e-12)  # round-off, as above
    assert np.ptp(s / r) > 0.1  # the contact really moves on the finger


@pytest.mark.slow
def test_sensor_round_trip_through_the_observer():
    """Sensor model → angle → GHO observer, zero offsets: the same estimates as exact s.

    A frictionless push sampled at 400 Hz. The observer (λ = 10, the damped inverse,
    initial `u` estimate off by 0.3 cm) is driven by a zero-order hold of the samples,
    once with `r · contact_angle` of the noise-free readings and once with the
    simulated `s`, which differ by round-off (~1e-15 cm). Fixed Tsit5 steps of a
    quarter sample (landing on every sample time) make the two runs the same
    arithmetic but for that round-off; adaptive steps could take different step
    sequences and differ by the integration error instead. (With the plain inverse
    this push reaches the observer's singular set.)
    """

    system = cases.system()
    velocity, segments, u0 = cases.PUSHES[1]
    push = pushjax.Push(velocity, segments)
    x0 = pushjax.initial_state(system, push, u0, cases.NORMAL_ANGLE)
    traj, raw = _simulated_readings(system, push, x0)
    r = float(system.finger_radius)
    s_exact, u_exact = np.asarray(traj.s), np.asarray(traj.u)
    reference = jnp.full(s_exact.size, float(x0[0]) / r)
    s_sensor = r * np.asarray(_angle(pushjax.ForceSensor(), jnp.asarray(raw), reference))
    np.testing.assert_allclose(s_sensor, s_exact, rtol=0, atol=1e-12)  # round-off, ~1e-15
    t = np.asarray(traj.t)
    push = pushjax.canonical_push(push, t)
    observer = pushjax.GHOObserver(system, push, lam=10.0, inverse="damped")
    ts = jnp.asarray(t)
    dt = float(t[1] - t[0]) / 4

    @jax.jit
    @jax.vmap
    def run(measured):
        def rhs(t, y, args):
            return pushjax.gho_vector_field(observer, t, y, pushjax.held_sample(ts, measured, t))[0]

        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(rhs),
            diffrax.Tsit5(),
            0.0,
            cases.DURATION,
            dt,
            jnp.asarray(x0).at[1].add(0.3),
            saveat=diffrax.SaveAt(ts=ts),
            stepsize_controller=diffrax.ConstantStepSize(),
            max_steps=4 * t.size + 8,
            throw=False,
        )
        return sol.ys, sol.result == diffrax.RESULTS.successful

    estimates, ok = run(jnp.stack([jnp.asarray(s_exact), jnp.asarray(s_sensor)]))
    assert bool(ok[0]) and bool(ok[1])
    exact, from_sensor = np.asarray(estimates[0]), np.asarray(estimates[1])
    scale = np.abs(exact).max(axis=0)
    diff = np.abs(from_sensor - exact).max(axis=0)
    # A ~1e-15 cm input difference, amplified by the gain (λ⁴ = 1e4 on the last state
    # row) and the inverse of ∂Φ/∂x, stays orders of magnitude below 1e-10 relative.
    assert np.all(diff <= 1e-10 * scale), (diff, scale)
    # The observer really corrects the initial error (the comparison is not vacuous).
    assert abs(exact[-1, 1] - u_exact[-1]) < 0.1 * abs(exact[0, 1] - u_exact[0])
