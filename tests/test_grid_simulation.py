"""`pushjax.simulate_grid` (fixed Runge–Kutta steps, the contact mode chosen at each
step's start) against `pushjax.simulate` (adaptive steps, events located by root
finding), on the square of the MIT Push data, and its `jax.jacfwd` against central
differences.

**Tolerances.** The grid's error has two parts: the classical Runge–Kutta step's,
$O(h^4)$, and a contact-mode switch's, which falls on a step's start and so is up to
one step $h$ late, $O(h)$. For an error $e(h) \\approx C h^p$ of any order $p \\ge 1$,
the grid at $h$ and at $h/2$ bounds it (Richardson): $e(h) = |x_h - x_{h/2}| /
(1 - 2^{-p}) \\le 2\\,|x_h - x_{h/2}|$. Each comparison asserts that bound, with the
reference's own error (`rtol = atol = 1e-12`) as a floor, and then that the bound is
small against the readings' noise (0.1–0.2 N on forces of ~2 N): under 5% of 0.1 N.
The finite differences' truncation error ($\\propto \\epsilon^2$) is bounded by the
difference of the quotients at $\\epsilon$ and $2\\epsilon$ (three times it), their
round-off by $10^3\\,\\varepsilon_{mach}\\max|F|/\\epsilon$, the maximum over each
block of outputs (forces, end time, pose).

Every push is padded to 8 segments, as `pushjax.estimate_recording` pads the pushes of
recordings, so that one compiled program serves each setting (and the padding's steps
of zero length, where a condition's secant would divide 0 by 0, are exercised). The
reference and grid runs are module-scoped: 1 program of `simulate`, 4 of the grid
(1, 2, 4 and 8 steps per interval) and 1 of its `jax.jacfwd`.
"""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pushjax
from pushjax._estimators._mle._model import _model
from pushjax._sensing._finger_path import pad_push
from pushjax._simulation._grid import _simulate_grid

SQUARE = [[4.5, 4.5], [-4.5, 4.5], [-4.5, -4.5], [4.5, -4.5]]
SYSTEM = pushjax.PushSystem(
    pushjax.Polygon(SQUARE),
    edge=0,
    finger_radius=0.475,
    support_mu=0.3,
    contact_mu=0.15,
    mass=837.4,
)
#: MIT Push's rate, 250 Hz: 0.5 s in 126 samples, h = 4 ms.
DURATION, SAMPLES = 0.5, 126
INTERVAL = DURATION / (SAMPLES - 1)
#: The readings' noise at its low end, 0.1 N in dyn; the grid's error must stay under
#: `NOISE_SHARE` of it.
NOISE, NOISE_SHARE = 1e4, 0.05
#: The finger on the edge's outward normal, the object in its own orientation.
NORMAL_ANGLE = -math.pi / 2
SEGMENTS = 8


def _direction(degrees):
    """The push's direction, `degrees` from the edge's inward normal (world (0, -1))."""
    a = math.radians(degrees)
    return np.array([math.sin(a), -math.cos(a)])


def _push(velocity, rows=()):
    return pad_push(pushjax.Push(velocity, list(rows)), SEGMENTS)


def _ramp(degrees, peak):
    """A recording's window: from a tenth of `peak` (cm/s) to `peak` in 45 ms, cruise,
    then slowing to half of it (`pushjax.estimate_recording`'s window starts at 10% of
    the peak speed)."""
    d = _direction(degrees)
    rate = 0.9 * peak / 0.045
    return _push(0.1 * peak * d, [[0.045, *(rate * d)], [0.4, 0, 0], [0.05, *(-0.5 * rate * d)]])


#: name: (push, u0, what the reference does)
CASES = {
    # Beyond the friction angle (8.5°): sliding throughout, f_t on the cone's edge.
    "sliding": (_push(10 * _direction(45)), 0.0, dict(switches=0, modes={3})),
    "sticking": (_push(10 * _direction(0)), 0.3, dict(switches=0, modes={1})),
    "stick_to_slip": (_push(10 * _direction(0)), 2.5, dict(switches=1, modes={1, 3})),
    # Acceleration jumps inside sample intervals, two switches.
    "ramp": (_ramp(20, 10.0), 1.5, dict(switches=2, modes={1, 3})),
    # 0.3 cm/s at its start: stiff, 4 steps per interval (`grid_substeps`).
    "slow_ramp": (_ramp(-30, 3.0), -2.0, dict(switches=0, modes={2})),
    # Braking harder than friction can follow: tensile at the jump.
    "separation": (
        _push(10 * _direction(10), [[0.2, 0, 0], [0.1, *(-600 * _direction(10))]]),
        1.0,
        dict(outcome=pushjax.Outcome.SEPARATED),
    ),
    # Sliding off the end of the edge: a crossing located by the secant.
    "left_edge": (_push(10 * _direction(-60)), 3.0, dict(outcome=pushjax.Outcome.LEFT_EDGE)),
}


def _state0(push, u0):
    return pushjax.initial_state(SYSTEM, push, u0, NORMAL_ANGLE)


def _forces(traj):
    return np.stack([np.asarray(traj.f_n), np.asarray(traj.f_t)], axis=-1)


def _poses(traj):
    return np.stack([np.asarray(traj.x), np.asarray(traj.y), np.asarray(traj.theta)], axis=-1)


@pytest.fixture(scope="module")
def runs():
    out = {}
    for name, (push, u0, _) in CASES.items():
        x0 = _state0(push, u0)
        n = pushjax.grid_substeps(SYSTEM, push, INTERVAL)
        reference = pushjax.simulate(
            SYSTEM, push, x0, DURATION, num_samples=SAMPLES, rtol=1e-12, atol=1e-12
        )
        grids = [
            pushjax.simulate_grid(SYSTEM, push, x0, DURATION, num_samples=SAMPLES, substeps=m)
            for m in (n, 2 * n)
        ]
        out[name] = (n, reference, *grids)
    return out


def test_substeps_follow_the_stiffness_of_support_friction(runs):
    """One step per 4 ms interval at 10 cm/s (λh = 1.2 at the ramp's 1 cm/s start),
    four at 0.3 cm/s."""
    assert {name: run[0] for name, run in runs.items()} == {
        "sliding": 1,
        "sticking": 1,
        "stick_to_slip": 1,
        "ramp": 1,
        "slow_ramp": 4,
        "separation": 1,
        "left_edge": 1,
    }


@pytest.mark.parametrize("name", CASES)
def test_grid_matches_simulate_within_its_richardson_bound(runs, name):
    n, reference, grid, fine = runs[name]
    expected = CASES[name][2]
    outcome = expected.get("outcome", pushjax.Outcome.COMPLETED)
    assert int(reference.outcome) == int(grid.outcome) == int(fine.outcome) == outcome
    if "switches" in expected:
        assert int(reference.num_switches) == int(grid.num_switches) == expected["switches"]
        assert set(np.unique(np.asarray(reference.mode)).tolist()) == expected["modes"]
    valid = np.asarray(reference.valid)
    np.testing.assert_array_equal(np.asarray(grid.valid), valid)

    force_scale = np.abs(_forces(reference)[valid]).max()
    for what, floor in ((_forces, 1e-9 * force_scale), (_poses, 1e-9)):
        error = np.abs(what(grid) - what(reference))[valid].max(axis=0)
        bound = 2.0 * np.abs(what(grid) - what(fine))[valid].max(axis=0) + floor
        assert np.all(error <= bound), (what.__name__, error, bound)
        if what is _forces:
            assert np.all(bound < NOISE_SHARE * NOISE), bound

    if outcome == pushjax.Outcome.COMPLETED:
        assert float(grid.end_time) == float(reference.end_time) == DURATION


def test_the_edge_end_is_located_within_the_secant_bound(runs):
    """The end at u = u_hi is the secant's root of u(t) - u_hi over the last step: off
    by at most h²|ü|/(8|u̇|), plus the state's error over |u̇| (both from the
    reference's samples before the end; the state's by the Richardson bound)."""
    _, reference, grid, fine = runs["left_edge"]
    valid = np.asarray(reference.valid)
    u = np.asarray(reference.u)[valid][:-1]  # the last valid sample is the end's
    u_dot = (u[-1] - u[-2]) / INTERVAL
    u_ddot = np.abs(np.diff(u, 2)[-3:]).max() / INTERVAL**2
    u_error = 2.0 * np.abs(np.asarray(grid.u) - np.asarray(fine.u))[valid].max()
    bound = (INTERVAL**2 * u_ddot / 8.0 + u_error) / abs(u_dot) + 1e-12
    assert abs(float(grid.end_time) - float(reference.end_time)) <= bound
    assert bound < 1e-3 * INTERVAL


def test_an_end_at_an_acceleration_jump_is_exact(runs):
    """Separation on the finger's braking: a level condition at a grid point, so the
    grid ends there as the simulator does (no secant across the jump)."""
    _, reference, grid, _ = runs["separation"]
    assert float(reference.end_time) == pytest.approx(0.2, abs=1e-12)
    assert float(grid.end_time) == pytest.approx(0.2, abs=1e-12)


def _outputs(theta, push):
    """Forces (dyn), the end time and the final pose for θ = (s₀, u₀, μ), the object
    at rest relative to the finger at t = 0 (the estimator's `initial="rest"`)."""
    system = eqx.tree_at(lambda s: s.support_mu, SYSTEM, theta[2])
    tangent = pushjax.contact_frame(system, theta[0])[2]
    v_F = pushjax.finger_motion(push, 0.0)[1]
    x0 = jnp.stack([theta[0], theta[1], 0.0, jnp.dot(v_F, tangent)])
    traj = pushjax.simulate_grid(system, push, x0, DURATION, num_samples=SAMPLES, substeps=1)
    pose = jnp.stack([traj.x[-1], traj.y[-1], traj.theta[-1]])
    return jnp.concatenate([traj.f_n, traj.f_t, traj.end_time[None], pose]), traj.mode


@pytest.fixture(scope="module")
def jacobian():
    return jax.jit(jax.jacfwd(lambda theta, push: _outputs(theta, push)[0]))


@pytest.mark.parametrize("name", ["stick_to_slip", "left_edge"])
def test_jacfwd_matches_central_differences(jacobian, name):
    """Through a stick → slip switch (the mode held fixed, as the derivative holds
    it) and through an end located by the secant (the end time's derivative)."""
    push, u0, _ = CASES[name]
    x0 = np.asarray(_state0(push, u0))
    theta = jnp.array([x0[0], x0[1], float(SYSTEM.support_mu)])
    J = np.asarray(jacobian(theta, push))
    assert np.all(np.isfinite(J))
    values, modes = _outputs(theta, push)
    # The round-off of each block (forces, end time, pose) scales with its own size.
    values = np.abs(np.asarray(values))
    blocks = np.split(values, [2 * SAMPLES, 2 * SAMPLES + 1])
    scale = np.concatenate([np.full(b.shape, b.max()) for b in blocks])
    for k, eps in enumerate((1e-5, 1e-5, 1e-6)):
        quotients = []
        for h in (eps, 2 * eps):
            step = jnp.zeros(3).at[k].set(h)
            (up, m_up), (down, m_down) = _outputs(theta + step, push), _outputs(theta - step, push)
            # The derivative holds each step's mode: the differences must not move one.
            np.testing.assert_array_equal(np.asarray(m_up), np.asarray(modes))
            np.testing.assert_array_equal(np.asarray(m_down), np.asarray(modes))
            quotients.append((np.asarray(up) - np.asarray(down)) / (2 * h))
        truncation = np.abs(quotients[1] - quotients[0])
        roundoff = 1e3 * np.finfo(float).eps * scale / eps
        np.testing.assert_array_less(np.abs(J[:, k] - quotients[0]), truncation + roundoff)
    if name == "left_edge":
        # The end moves with u₀: it is the secant's, differentiated.
        assert abs(J[2 * SAMPLES, 1]) > 1e-3
        # Reverse mode too, through the secant's guarded division (0/0 on the
        # padding's steps of length 0) and the first stages' `lax.cond`.
        weights = jnp.asarray(1.0 / np.maximum(scale, 1e-300))
        gradient = jax.grad(lambda q: jnp.sum(weights * _outputs(q, push)[0]))(theta)
        np.testing.assert_allclose(np.asarray(gradient), np.asarray(weights) @ J, rtol=1e-9)


def test_new_values_reuse_the_compiled_program(runs):
    push, u0, _ = CASES["sticking"]
    before = eqx.debug.get_num_traces(_simulate_grid)
    x0 = _state0(push, u0 + 0.1)
    pushjax.simulate_grid(SYSTEM, push, x0, 0.45, num_samples=SAMPLES, substeps=1)
    assert eqx.debug.get_num_traces(_simulate_grid) == before


def test_the_estimator_forward_model_is_the_grid(runs):
    """`MLEEstimator(forward="grid")`: its model is `simulate_grid` with
    `grid_substeps` steps per sample interval (the same program)."""
    push, u0, _ = CASES["ramp"]
    est = pushjax.MLEEstimator(
        SYSTEM, push, measurement="force", forward="grid", sample_rate=1.0 / INTERVAL
    )
    assert est.contact == "coulomb"
    assert est.grid_substeps == runs["ramp"][0] == 1
    x0 = np.asarray(_state0(push, u0))
    theta = jnp.array([x0[0], x0[1]])
    times = jnp.linspace(0.0, DURATION, SAMPLES)
    states, forces, *_ = _model(est, theta, times, times[-1])
    grid = runs["ramp"][2]
    np.testing.assert_allclose(np.asarray(forces), _forces(grid), rtol=1e-12, atol=1e-6)
    np.testing.assert_allclose(np.asarray(states[:, 1]), np.asarray(grid.u), rtol=1e-12)
