"""pushjax's contact-mode switching against the maximal-coordinate reference.

`tests/test_maximal_coordinates.py` checks each contact mode on its own. Here the
contact friction is finite and the pushes switch modes: slip → stick (the slip reaches
zero while sliding and the contact rolls, or slides the other way when the rolling
force is off the cone), stick → slip (the rolling force reaches the cone), and a
cone broken by a jump of the finger acceleration.

The reference (`maximal.simulate_maximal_switching`) decides every switch from its own
Lagrange multipliers, with events on its own slip velocity and contact force, and
shares no code with pushjax. Each push is compared at the samples: the mode (the
switches have to be the same, in the same order, between the same samples), u, θ, x,
y, ω to `TOL` and the contact force to `TOL` relative. The switch times are compared
directly too: pushjax is restarted from the reference state a sample interval `h`
before a reference switch, offset by `∓SWITCH_TOL`, and its mode at the next sample
(just before, or just after, the reference switch) must be the old one, then the new
one.

Everything shares `tests/test_maximal_coordinates.py`'s push shape (two acceleration
segments, 7-gon, `NUM_SAMPLES` over `DURATION`), so `pushjax.simulate` compiles once for
both files.
"""

import dataclasses
import functools

import numpy as np
import pytest

import pushjax
from tests.reference import maximal

HEPTAGON = [[0, 0], [6, 0], [7, 2.5], [5.5, 5], [2.5, 5.5], [-0.5, 4], [-1, 1.5]]
FINGER_RADIUS = 1.0
SUPPORT_MU = 0.3
FINGER_VELOCITY = (0.0, 5.0)
NORMAL_ANGLE = np.pi / 2  # n points north, along the push: T = (-1, 0) at t = 0
DURATION = 1.0
NUM_SAMPLES = 100  # samples k/99 s
SAMPLE_INTERVAL = DURATION / (NUM_SAMPLES - 1)
CONSTANT = ((0.5, 0.0, 0.0), (0.5, 0.0, 0.0))
TOL = 1e-6
SWITCH_TOL = 1e-8  # s; the two agree to ~2e-11 s

MODES = {
    maximal.ROLLING: pushjax.Mode.ROLLING,
    maximal.SLIDING_POSITIVE: pushjax.Mode.SLIDING_POSITIVE,
    maximal.SLIDING_NEGATIVE: pushjax.Mode.SLIDING_NEGATIVE,
}
ROLL, SLIDE_POS, SLIDE_NEG = maximal.ROLLING, maximal.SLIDING_POSITIVE, maximal.SLIDING_NEGATIVE


@dataclasses.dataclass(frozen=True)
class Scenario:
    contact_mu: float
    contact: float  # u at t = 0
    # Object centroid velocity at t = 0 (world, cm/s); None: moving with the finger.
    # With n = (0, 1), T = (-1, 0), [vx, 5] has slip -vx.
    velocity: tuple | None
    accelerations: tuple
    # The reference switches the scenario is built for: (before, after, reason).
    switches: tuple


SCENARIOS = {
    # A clear slip (1 cm/s) that friction stops within 5 ms; then rolling to the end.
    "slip-stick-negative": Scenario(
        0.45, 0.7, (1.0, 5.0), CONSTANT, ((SLIDE_NEG, ROLL, "slip_zero"),)
    ),
    "slip-stick-positive": Scenario(
        0.45, 0.7, (-1.0, 5.0), CONSTANT, ((SLIDE_POS, ROLL, "slip_zero"),)
    ),
    # Off-centre, the slip lasts 0.29 s; the contact then rolls until the cone breaks.
    "slip-stick-slip": Scenario(
        0.3,
        2.0,
        (1.0, 5.0),
        CONSTANT,
        ((SLIDE_NEG, ROLL, "slip_zero"), (ROLL, SLIDE_POS, "cone")),
    ),
    # The first zero of the slip finds the rolling force off the cone: the contact
    # slides the other way, sticks at 0.29 s and slips again at 0.75 s.
    "slip-reversal": Scenario(
        0.3,
        -2.0,
        (1.0, 5.0),
        CONSTANT,
        (
            (SLIDE_NEG, SLIDE_POS, "slip_zero"),
            (SLIDE_POS, ROLL, "slip_zero"),
            (ROLL, SLIDE_NEG, "cone"),
        ),
    ),
    # The default demo: rolling, accelerated north for 0.5 s; |f_t| reaches μ_c f_n
    # after the acceleration stops.
    "stick-slip": Scenario(
        0.3, 0.7, None, ((0.5, 0.0, 10.0), (0.5, 0.0, 0.0)), ((ROLL, SLIDE_POS, "cone"),)
    ),
    # Rolling with |f_t|/f_n ≤ 0.243 < μ_c up to 0.5 s, where the finger's
    # acceleration jumps by 30 cm/s² along -x (+T) and the rolling force jumps to
    # |f_t|/f_n = 0.289 > μ_c: the contact slides from that instant. (The second
    # segment outlasts the push: at t = DURATION, the end of a last segment, pushjax
    # reports the force with the acceleration after it, zero, and the reference with
    # the one before it.)
    "jump-breaks-cone": Scenario(
        0.265, 0.7, None, ((0.5, -6.0, 8.0), (0.6, -36.0, 8.0)), ((ROLL, SLIDE_NEG, "jump"),)
    ),
}


def make_system(sc: Scenario):
    return pushjax.PushSystem(
        HEPTAGON, 0, FINGER_RADIUS, SUPPORT_MU, sc.contact_mu, 981.0, mass=100.0
    )


@functools.cache
def run_both(name):
    """Simulate scenario `name` with pushjax and with the reference (cached per name)."""
    sc = SCENARIOS[name]
    system = make_system(sc)
    push = pushjax.Push(FINGER_VELOCITY, sc.accelerations)
    body = maximal.body_geometry(HEPTAGON, 0)
    velocity = sc.velocity
    if velocity is None:
        velocity = maximal.initial_velocity(
            body, FINGER_RADIUS, (0.0, 0.0), FINGER_VELOCITY, sc.contact, NORMAL_ANGLE, 0.0, 0.0
        )
    state0 = pushjax.initial_state(system, push, sc.contact, NORMAL_ANGLE, velocity=velocity)
    traj = pushjax.simulate(system, push, state0, DURATION, num_samples=NUM_SAMPLES)
    ref = maximal.simulate_maximal_switching(
        HEPTAGON,
        0,
        FINGER_RADIUS,
        SUPPORT_MU,
        sc.contact_mu,
        FINGER_VELOCITY,
        sc.accelerations,
        contact=sc.contact,
        normal_angle=NORMAL_ANGLE,
        velocity=velocity,
        t_eval=np.asarray(traj.t),
        duration=DURATION,
    )
    return system, push, traj, ref


def restarted_modes(name, t0):
    """pushjax's modes at samples 0 and 1 when restarted from the reference at `t0`.

    The reference state at `t0` becomes a pushjax initial state, and the push is shifted
    to start there (same two-segment shape, so the same compilation).
    """
    sc = SCENARIOS[name]
    system, push, _, ref = run_both(name)
    body = maximal.body_geometry(HEPTAGON, 0)
    x, y, theta, vx, vy, omega = ref.state(t0)
    p_F, v_F, _ = (np.asarray(a) for a in pushjax.finger_motion(push, t0))
    rotation = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    contact = (p_F - np.array([x, y])) @ rotation @ body.t_b
    normal_angle = theta + np.arctan2(body.n_b[1], body.n_b[0])
    (d0, *a0), (d1, *a1) = sc.accelerations
    if t0 < d0:
        rows = [[d0 - t0, *a0], [d1, *a1]]
    else:
        rows = [[d0 + d1 - t0, *a1], [t0, 0.0, 0.0]]
    shifted = pushjax.Push(v_F, rows, position=p_F)
    state = pushjax.initial_state(
        system, shifted, contact, normal_angle, velocity=[vx, vy], omega=omega
    )
    traj = pushjax.simulate(system, shifted, state, DURATION, num_samples=NUM_SAMPLES)
    return int(traj.mode[0]), int(traj.mode[1])


def near_switch(ref, t, tol=SWITCH_TOL):
    return np.array([any(abs(ti - s.time) <= tol for s in ref.switches) for ti in t])


@pytest.mark.slow
@pytest.mark.parametrize("name", list(SCENARIOS))
def test_switching_matches_reference(name):
    sc = SCENARIOS[name]
    system, _, traj, ref = run_both(name)
    # The scenario is what it claims: the push completes, switching as designed.
    assert ref.event is None and ref.end_time == DURATION
    assert [(s.before, s.after, s.reason) for s in ref.switches] == list(sc.switches)
    assert np.all(ref.f_n > 0)
    assert np.nanmax(np.abs(ref.gap)) < 1e-9
    # The reference modes are consistent with its slip: zero while rolling, and of the
    # sign σ while sliding (tiny right after a stick → slip switch).
    sigma = np.array([{ROLL: 0.0, SLIDE_POS: 1.0, SLIDE_NEG: -1.0}[m] for m in ref.mode])
    rolling = sigma == 0
    assert np.max(np.abs(ref.slip[rolling])) < 1e-9
    assert np.all(sigma[~rolling] * ref.slip[~rolling] > -1e-9)
    for s in ref.switches:
        if s.after == ROLL:
            assert s.rolling_ratio <= sc.contact_mu
        else:
            assert s.rolling_ratio >= sc.contact_mu * (1 - 1e-9)

    assert int(traj.outcome) == pushjax.Outcome.COMPLETED
    assert np.all(np.asarray(traj.valid))
    assert int(traj.num_switches) == len(ref.switches)
    # Same mode at every sample, but for a sample within SWITCH_TOL of a switch.
    t = np.asarray(traj.t)
    expected = np.array([MODES[m] for m in ref.mode])
    mismatch = (np.asarray(traj.mode) != expected) & ~near_switch(ref, t)
    assert not mismatch.any(), f"modes differ at t = {t[mismatch]}"

    mass = float(system.mass)
    f_scale = float(np.max(np.abs(ref.f_n)))
    diffs = {
        "u": np.abs(np.asarray(traj.u) - ref.u),
        "theta": np.abs(np.asarray(traj.theta) - ref.theta),
        "x": np.abs(np.asarray(traj.x) - ref.x),
        "y": np.abs(np.asarray(traj.y) - ref.y),
        "omega": np.abs(np.asarray(traj.omega) - ref.omega),
        "f_n_rel": np.abs(np.asarray(traj.f_n) / mass - ref.f_n) / np.abs(ref.f_n),
        "f_t_rel": np.abs(np.asarray(traj.f_t) / mass - ref.f_t) / f_scale,
    }
    diffs = {k: float(np.max(v)) for k, v in diffs.items()}
    print({k: f"{v:.2e}" for k, v in diffs.items()})
    for key, value in diffs.items():
        assert value <= TOL, f"{key} differs by {value:.3g} (tolerance {TOL:g}); {diffs}"


@pytest.mark.slow
@pytest.mark.parametrize("name", list(SCENARIOS))
def test_switch_times_match_reference(name):
    """pushjax, restarted from the reference, switches within SWITCH_TOL of it.

    From the reference state at `t_s - h ∓ SWITCH_TOL` (h the sample interval), pushjax's
    sample 1 falls at `t_s ∓ SWITCH_TOL`: it must still be in the old mode, then already
    in the new one. Switches within `h` of the start or of the previous switch (those of
    the short slips) cannot be bracketed this way; the trajectories after them, compared
    in `test_switching_matches_reference`, pin them instead.
    """
    _, _, _, ref = run_both(name)
    previous, checked = 0.0, 0
    for s in ref.switches:
        start = s.time - SAMPLE_INTERVAL
        if start - SWITCH_TOL > previous:
            before, after = int(MODES[s.before]), int(MODES[s.after])
            assert restarted_modes(name, start - SWITCH_TOL) == (before, before), s
            assert restarted_modes(name, start + SWITCH_TOL) == (before, after), s
            checked += 1
        previous = s.time
    # Only the short slips, which stop before the first sample, go unchecked.
    assert checked > 0 or all(s.time < SAMPLE_INTERVAL for s in ref.switches)


@pytest.mark.slow
def test_acceleration_jump_breaks_cone_at_the_jump():
    """Rolling is valid up to the jump and invalid right after: both switch at 0.5 s."""
    sc = SCENARIOS["jump-breaks-cone"]
    _, _, traj, ref = run_both("jump-breaks-cone")
    jump = sc.accelerations[0][0]
    (switch,) = ref.switches
    assert switch.time == jump and switch.reason == "jump"
    # A clear margin either side of the cone.
    before = ref.t < jump
    assert np.max(np.abs(ref.f_t[before]) / ref.f_n[before]) <= sc.contact_mu - 0.02
    assert switch.rolling_ratio >= sc.contact_mu + 0.02
    mode = np.asarray(traj.mode)
    t = np.asarray(traj.t)
    assert np.all(mode[t < jump] == pushjax.Mode.ROLLING)
    assert np.all(mode[t > jump] == pushjax.Mode.SLIDING_NEGATIVE)
