r"""Simulation: no recompilation, batching, per-trial outcomes, analytic invariants.

Every simulation here shares one static configuration (a heptagon, pushes of two
segments, `NUM_SAMPLES` samples, default tolerances), so `pushjax.simulate` compiles
once for single trials and once for the vmapped batches (all of 6 lanes), and
`simulate_batch` once for its chunks of 2 on one device; the fresh process on 2 devices
compiles only its sharded program, and is compared with the single runs of this one.

The world frame has the contact normal n (finger centre → contact) pointing north,
`phi = pi/2`, so `n = (0, 1)` and `T = J n = (-1, 0)`.
"""

import logging
import textwrap

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pushjax
from pushjax import Outcome
from pushjax._simulation import _simulate as _simulate_module
from tests.fresh_process import run_json

NUM_SAMPLES = 41
DURATION = jnp.asarray(0.5)
PHI = np.pi / 2
N = np.array([np.cos(PHI), np.sin(PHI)])
T = np.array([-N[1], N[0]])

_ANGLES = np.linspace(0, 2 * np.pi, 8)[:-1] + 0.3
_RADII = np.array([3.0, 4.0, 3.5, 5.0, 4.0, 3.0, 4.5])
HEPTAGON = _RADII[:, None] * np.stack([np.cos(_ANGLES), np.sin(_ANGLES)], -1)


def _system(support_mu=0.3):
    return pushjax.PushSystem(HEPTAGON, edge=0, finger_radius=1.0, support_mu=support_mu)


def _run(system, push, state0, duration=DURATION):
    return pushjax.simulate(system, push, state0, duration, num_samples=NUM_SAMPLES)


@eqx.filter_jit
def _run_batch(system, pushes, states, duration):
    return jax.vmap(
        lambda push, state: pushjax.simulate(system, push, state, duration, num_samples=NUM_SAMPLES)
    )(pushes, states)


def _stack(pushes):
    return jax.tree.map(lambda *xs: jnp.stack(xs), *pushes)


def _all_finite(traj):
    return all(
        np.all(np.isfinite(np.asarray(x)))
        for x in jax.tree.leaves(traj)
        if jnp.issubdtype(x.dtype, jnp.floating)
    )


# Dyadic segment durations: finger_motion's jump handling is exact for them (see
# test_push.py::test_right_continuity_at_inexact_jumps for the rounding bug otherwise).
ACCEL = pushjax.Push(5 * N, [[0.25, *(10 * N)], [0.25, 0.0, 0.0]])
CONSTANT = pushjax.Push(5 * N, [[0.25, 0.0, 0.0], [0.25, 0.0, 0.0]])
BRAKE = pushjax.Push(5 * N, [[0.25, 0.0, 0.0], [0.25, *(-600 * N)]])  # 600 > μ g = 294
SOFT_BRAKE = pushjax.Push(5 * N, [[0.25, 0.0, 0.0], [0.25, *(-10 * N)]])  # 10 < μ g


@pytest.fixture(scope="module")
def system():
    return _system()


@pytest.fixture(scope="module")
def trials(system):
    """Named trials `(push, state0)`, each run alone once (`solo`) and in batches of 6."""
    return _trials(system)


def _trials(system):
    """The named trials of `trials` (a function too: the sharded run's fresh process
    builds the same states)."""
    u_hi = float(system.u_hi)
    good = pushjax.initial_state(system, ACCEL, 0.3, PHI)

    def state(push, u0, omega=0.0, velocity=None):
        return pushjax.initial_state(system, push, u0, PHI, velocity, omega)

    return {
        "accelerating": (ACCEL, good),
        "accelerating, spinning": (ACCEL, state(ACCEL, -0.5, omega=-0.3)),
        "spinning": (CONSTANT, state(CONSTANT, -0.4, omega=0.5)),
        "gentle": (CONSTANT, state(CONSTANT, 1.0)),
        "near the end": (CONSTANT, state(CONSTANT, 2.0)),
        "soft brake": (SOFT_BRAKE, state(SOFT_BRAKE, 0.5)),
        "nan state": (CONSTANT, jnp.array([np.nan, 0.1, 0.0, 0.0])),
        "u outside edge": (ACCEL, good.at[1].set(u_hi + 0.5)),
        "braking": (BRAKE, state(BRAKE, 0.2)),
        # Tangential slip of 10 cm/s towards u_hi, 0.05 cm from it: the contact leaves
        # the edge within ~0.005 s (support friction, ≤ μ g, cannot stop it in time).
        "sliding off": (CONSTANT, state(CONSTANT, u_hi - 0.05, velocity=5 * N + 10 * T)),
    }


EXPECTED = {
    "accelerating": Outcome.COMPLETED,
    "accelerating, spinning": Outcome.COMPLETED,
    "spinning": Outcome.COMPLETED,
    "gentle": Outcome.COMPLETED,
    "near the end": Outcome.COMPLETED,
    "soft brake": Outcome.COMPLETED,
    "nan state": Outcome.INVALID_INITIAL,
    "u outside edge": Outcome.INVALID_INITIAL,
    "braking": Outcome.SEPARATED,
    "sliding off": Outcome.LEFT_EDGE,
}

# Batches of 6 lanes (one compilation): all completing; with invalid and separating
# lanes; and with a lane leaving the edge mid-step.
COMPLETING = [
    "accelerating",
    "accelerating, spinning",
    "spinning",
    "gentle",
    "near the end",
    "soft brake",
]
MIXED = ["accelerating", "nan state", "spinning", "u outside edge", "gentle", "braking"]
WITH_EDGE = ["accelerating", "nan state", "spinning", "u outside edge", "sliding off", "braking"]


@pytest.fixture(scope="module")
def solo(system, trials):
    return {name: _run(system, push, state) for name, (push, state) in trials.items()}


def _batch(system, trials, names):
    pushes = _stack([trials[name][0] for name in names])
    states = jnp.stack([trials[name][1] for name in names])
    return _run_batch(system, pushes, states, DURATION)


def _check_batch(system, trials, solo, names, batch=None):
    """Right outcomes, no NaN anywhere, and every lane equal to its solo run (of
    `batch`, default the vmapped batch of `names`)."""
    batch = _batch(system, trials, names) if batch is None else batch
    assert [Outcome(int(o)) for o in batch.outcome] == [EXPECTED[n] for n in names]
    assert _all_finite(batch)
    for i, name in enumerate(names):
        lane, one = jax.tree.map(lambda x: x[i], batch), solo[name]
        for field in type(one).__dataclass_fields__:
            a, b = np.asarray(getattr(lane, field)), np.asarray(getattr(one, field))
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-9, err_msg=f"{name}.{field}")
    return batch


def test_no_recompilation_for_new_values(system, solo, caplog):
    """A second call with new values of the same shapes reuses the compiled program.

    Counted two ways: the traces of the jitted `_simulate` (it is wrapped in
    `eqx.debug.assert_max_traces`), and JAX's compile log.
    """
    traces = eqx.debug.get_num_traces(_simulate_module._simulate)
    assert traces >= 1  # the `solo` runs traced it: the count is live
    other = _system(support_mu=0.1)  # a new system: the same pytree of arrays
    push = pushjax.Push([1.0, 4.0], [[0.5, 1.0, 2.0], [0.125, -3.0, 0.0]])
    state = pushjax.initial_state(other, push, -0.2, PHI + 0.1, omega=0.3)
    with caplog.at_level(logging.WARNING), jax.log_compiles():
        traj = _run(other, push, state, jnp.asarray(0.375))
        jax.block_until_ready(traj)
    compiles = [r.getMessage() for r in caplog.records if "Compiling" in r.getMessage()]
    assert not [m for m in compiles if "simulate" in m], compiles
    assert eqx.debug.get_num_traces(_simulate_module._simulate) == traces
    assert int(traj.outcome) == Outcome.COMPLETED
    assert float(traj.t[-1]) == 0.375


def test_solo_outcomes(solo):
    for name, traj in solo.items():
        assert Outcome(int(traj.outcome)) == EXPECTED[name], name
        assert _all_finite(traj), name


def test_completed_trials_cover_the_push(system, solo):
    for name, traj in solo.items():
        if EXPECTED[name] != Outcome.COMPLETED:
            continue
        assert float(traj.end_time) == float(DURATION)
        assert np.all(np.asarray(traj.valid))
        u = np.asarray(traj.u)
        assert np.all((u > float(system.u_lo)) & (u < float(system.u_hi)))
        assert np.all(np.asarray(traj.f_n) >= 0)


def test_invalid_initial_trials(solo):
    """Invalid trials end at t = 0 with no valid samples and finite placeholder values."""
    for name in ("nan state", "u outside edge"):
        traj = solo[name]
        assert float(traj.end_time) == 0.0
        assert not np.any(np.asarray(traj.valid))
        assert int(traj.num_switches) == 0


def test_leaving_the_edge(system, solo):
    """The contact slides off the u_hi end: the event is located on the edge's end."""
    traj = solo["sliding off"]
    end = float(traj.end_time)
    assert 0.0 < end < 0.01
    np.testing.assert_allclose(traj.final_state[1], system.u_hi, rtol=0, atol=1e-9)
    valid = np.asarray(traj.valid)
    assert valid[0] and not valid[-1]
    assert np.all(np.asarray(traj.t)[valid] <= end)
    assert np.all(np.asarray(traj.u)[valid] <= float(system.u_hi) + 1e-9)


def test_separation_at_the_brake(solo):
    """Braking harder than μ g at t = 0.25 separates the finger at that instant.

    Samples are valid up to and including t = 0.25; the force there is the
    right-continuous one, with the braking acceleration, hence negative.
    """
    traj = solo["braking"]
    assert float(traj.end_time) == 0.25
    t, valid, f_n = (np.asarray(x) for x in (traj.t, traj.valid, traj.f_n))
    np.testing.assert_array_equal(valid, t <= 0.25)
    assert np.all(f_n[t < 0.25] > 0)
    assert f_n[t == 0.25][0] < 0


def test_batch_of_completing_trials_equals_solo_runs(system, trials, solo):
    """vmap over pushes and u₀ (and ω₀) under one jit equals the individual runs."""
    _check_batch(system, trials, solo, COMPLETING)


def test_batch_with_invalid_and_separating_lanes(system, trials, solo):
    """Two invalid lanes and one separating at a jump: their outcomes are their own, with
    no NaN anywhere, and their neighbours equal their solo runs."""
    batch = _check_batch(system, trials, solo, MIXED)
    for i in (MIXED.index("nan state"), MIXED.index("u outside edge")):
        assert float(batch.end_time[i]) == 0.0 and not np.any(np.asarray(batch.valid[i]))


def test_batch_with_a_lane_leaving_the_edge(system, trials, solo):
    """Lane 4 slides off the edge mid-step while its neighbours go on."""
    _check_batch(system, trials, solo, WITH_EDGE)


# The trials of one push (`simulate_batch` runs one push from many states).
ONE_PUSH = ["spinning", "gentle", "nan state", "near the end", "sliding off"]


def test_simulate_batch_equals_solo_runs(system, trials, solo):
    """`simulate_batch` in chunks of 2 (3 chunks, the last padded by one copy of the
    last state): each trial equals its solo run, outcomes and all, and the padding is
    gone from the result."""
    states = jnp.stack([trials[name][1] for name in ONE_PUSH])
    batch = pushjax.simulate_batch(
        system, CONSTANT, states, DURATION, num_samples=NUM_SAMPLES, chunk=2
    )
    assert batch.outcome.shape == (len(ONE_PUSH),)
    _check_batch(system, trials, solo, ONE_PUSH, batch)


@pytest.mark.parametrize(
    "states, chunk, message",
    [
        (np.zeros(4), "auto", r"states0: must have shape \(N, 4\).*got \(4,\)"),
        (np.zeros((0, 4)), "auto", r"states0: must have shape \(N, 4\)"),
        (np.zeros((3, 3)), "auto", r"got \(3, 3\)"),
        (np.zeros((3, 4)), 0, r"chunk: must be a positive integer, None or 'auto', got 0"),
        (np.zeros((3, 4)), True, r"chunk: .* got True"),
        (np.zeros((3, 4)), "big", r"chunk: .* got 'big'"),
    ],
)
def test_simulate_batch_bad_input(system, states, chunk, message):
    with pytest.raises(pushjax.InputError, match=message):
        pushjax.simulate_batch(system, CONSTANT, states, DURATION, chunk=chunk)


_SHARDED = textwrap.dedent(
    """
    import json, sys
    import jax, jax.numpy as jnp, numpy as np
    import pushjax
    sys.path.insert(0, {tests!r})
    import test_simulate_batch as t
    assert len(jax.devices()) == 2, jax.devices()
    system = t._system()
    trials = t._trials(system)
    states = jnp.stack([trials[name][1] for name in t.ONE_PUSH])
    batch = pushjax.simulate_batch(
        system, t.CONSTANT, states, t.DURATION, num_samples=t.NUM_SAMPLES, chunk=2)
    doc = {{k: np.asarray(getattr(batch, k)).tolist() for k in type(batch).__dataclass_fields__}}
    doc["shards"] = len(batch.u.sharding.device_set)
    print(json.dumps(doc))
    """
)


def test_simulate_batch_sharded_over_two_devices_equals_solo_runs(system, trials, solo):
    """On 2 CPU devices (a fresh process), the 5 trials of `ONE_PUSH` in chunks of 2
    (2 chunks per device, 3 copies of padding) are split over both devices, and each
    equals its solo run in this process, outcomes and all (the fresh process compiles
    only the sharded program; the reference is the `solo` runs, computed already)."""
    doc = run_json(_SHARDED, devices=2)
    assert doc.pop("shards") == 2
    one = solo[ONE_PUSH[0]]
    batch = type(one)(**{k: np.asarray(v) for k, v in doc.items()})
    assert batch.outcome.shape == (len(ONE_PUSH),)
    _check_batch(system, trials, solo, ONE_PUSH, batch)


def test_push_that_brings_the_object_to_rest(system):
    """Finger braking at 100 < μ g from t = 0.25: object and finger decelerate together
    (f_n ≈ m (μ g - 100) > 0) until both stop at t = 0.25 + 5/100 = 0.3, after which
    only static friction (outside the model) holds the object. pushjax reports AT_REST
    there, when the object's speed falls below REST_SPEED (1e-6 cm/s, i.e. ~1e-8 s
    before the stop at these decelerations). Until then the trajectory is regular."""
    push = pushjax.Push(5 * N, [[0.25, 0.0, 0.0], [0.25, *(-100 * N)]])
    state = pushjax.initial_state(system, push, 0.5, PHI)
    assert int(_run(system, push, state, jnp.asarray(0.299)).outcome) == Outcome.COMPLETED
    traj = _run(system, push, state)
    assert int(traj.outcome) == Outcome.AT_REST
    assert float(traj.end_time) == pytest.approx(0.3, abs=1e-6)
    assert np.all(np.isfinite(np.asarray(traj.u))) and bool(traj.valid[0])


def test_separation_at_an_inexact_jump(system):
    """Durations [0.2, 0.4]: finger_motion's acceleration at t = 0.2 is wrong (see
    test_push.py), but simulate reads each segment's acceleration at its midpoint."""
    brake = pushjax.Push(5 * N, [[0.2, 0.0, 0.0], [0.4, *(-600 * N)]])
    traj = _run(system, brake, pushjax.initial_state(system, brake, 0.2, PHI))
    assert int(traj.outcome) == Outcome.SEPARATED
    assert float(traj.end_time) == pytest.approx(0.2, abs=1e-12)


def test_symmetric_frictionless_push_translates():
    """Frictionless contact, no support friction, ω₀ = 0, u₀ = 0, a_F along n.

    With u = ω = 0 and F = τ = 0: ω̇ = (u (K - F_n) + τ)/(u² + ρ²) = 0,
    v̇_T = ω (u ω - v_Fn) + F_T = 0, u̇ = v_T - v_FT - (r + d) ω = 0 (v_T = v_FT at t = 0
    and a_FT = 0), so the state stays put: the object translates with the finger,
    p_c = p_F + (r + d) n, θ constant, and f_n = mass (K - u ω̇ - F_n) = mass a_Fn.
    """
    system = _system(support_mu=0.0)
    a_n = 10.0
    p0 = np.array([0.5, -1.0])
    # The push outlasts the simulation, so f_n = mass a_Fn at the last sample too.
    push = pushjax.Push(5 * N + 3 * T, [[0.25, *(a_n * N)], [0.5, *(a_n * N)]], position=p0)
    state0 = pushjax.initial_state(system, push, 0.0, PHI)
    traj = _run(system, push, state0)
    assert int(traj.outcome) == Outcome.COMPLETED
    t = np.asarray(traj.t)
    np.testing.assert_allclose(traj.u, 0.0, atol=1e-12)
    np.testing.assert_allclose(traj.omega, 0.0, atol=1e-12)
    np.testing.assert_allclose(traj.s, float(system.finger_radius) * PHI, rtol=1e-14)
    np.testing.assert_allclose(traj.v_T, 3.0, rtol=1e-12)
    mass = float(system.mass)
    np.testing.assert_allclose(traj.f_n, mass * a_n, rtol=1e-12)
    np.testing.assert_allclose(traj.f_t, 0.0, atol=1e-12)
    p_finger = p0 + np.outer(t, 5 * N + 3 * T) + 0.5 * np.outer(t**2, a_n * N)
    p_c = p_finger + (float(system.finger_radius) + float(system.d)) * N
    np.testing.assert_allclose(np.stack([traj.x, traj.y], -1), p_c, rtol=1e-12, atol=1e-12)
    n_b = np.asarray(system.edge_normal)
    np.testing.assert_allclose(traj.theta, PHI - np.arctan2(n_b[1], n_b[0]), rtol=1e-14)


def test_frictionless_constant_velocity_conserves_energy_and_momentum():
    """Frictionless contact, no support friction, finger at constant velocity.

    In the finger's (inertial) frame the finger is a fixed frictionless disk. The only
    force on the object is f_n n at the contact, along the line through the finger
    centre. Its power is f_n n·v_P, with v_P the velocity of the object's material point
    at the contact; the contact constraint gives v_P·n = v_F·n = 0 in this frame. So
    (per unit mass)

    - kinetic energy E = ½ (v_T - v_FT)² + ½ (u ω)² + ½ ρ² ω² (v - v_F = (v_T - v_FT) T
      - u ω n), and
    - angular momentum about the finger centre L = (r + d)(v_T - v_FT) + (u² + ρ²) ω
      ((p_c - p_F) = (r + d) n + u T, n × T = 1)

    are both conserved while the contact holds. (Differentiating with the frictionless
    equations and d/dt v_FT = -ω v_Fn confirms dE/dt = dL/dt = 0.)
    """
    system = _system(support_mu=0.0)
    v_F = 5 * N + 2 * T
    push = pushjax.Push(v_F, [[0.25, 0.0, 0.0], [0.25, 0.0, 0.0]])
    u0, omega0 = 0.8, 1.0
    # v_T = v_FT (no tangential relative velocity) and v·n = v_F·n - u ω.
    velocity = v_F - u0 * omega0 * N
    traj = _run(system, push, pushjax.initial_state(system, push, u0, PHI, velocity, omega0))
    valid = np.asarray(traj.valid)
    assert valid.sum() >= 10
    r, d, rho = float(system.finger_radius), float(system.d), float(system.rho)
    s, u, omega, v_T = (np.asarray(getattr(traj, k))[valid] for k in ("s", "u", "omega", "v_T"))
    v_FT = v_F @ np.stack([-np.sin(s / r), np.cos(s / r)])
    w = v_T - v_FT
    energy = 0.5 * (w**2 + (u**2 + rho**2) * omega**2)
    momentum = (r + d) * w + (u**2 + rho**2) * omega
    assert np.ptp(omega) > 0.01 and np.ptp(u) > 0.1  # the motion is not trivial
    np.testing.assert_allclose(energy, energy[0], rtol=1e-8)
    np.testing.assert_allclose(momentum, momentum[0], rtol=1e-8)
    assert np.all(np.asarray(traj.f_n)[valid] >= -1e-9)


def test_push_without_segments(system):
    push = pushjax.Push(5 * N)
    traj = _run(system, push, pushjax.initial_state(system, push, 0.3, PHI))
    assert int(traj.outcome) == Outcome.COMPLETED
