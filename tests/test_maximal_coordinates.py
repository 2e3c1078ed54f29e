"""pushjax's reduced simulation against an independent maximal-coordinate simulation.

The reference (`tests/reference/maximal.py`) integrates the object as a free rigid
body in world coordinates with SciPy's DOP853; its contact forces are Lagrange
multipliers of constraint functions differentiated by JAX, and its support friction
is dense quadrature of the definition. It shares no code with pushjax.

Every scenario pushes for 1 s with the finger starting at 5 cm/s north, either at
constant velocity or with an acceleration of 10 cm/s² for the first 0.5 s (north, or
oblique), and is chosen so that the push stays valid and in one mode throughout: no
separation, no leaving the edge and, for sliding, no sticking. The test asserts that
too, then compares u, θ (and x, y, ω) at every sample to 1e-6 and the contact force to
1e-6 relative. Two more pushes end early, by leaving the edge and by separating; their
end times are compared.

All pushes share one shape (two acceleration segments, 7-gons, `NUM_SAMPLES`), so
`pushjax.simulate` compiles once for the whole file.
"""

import dataclasses

import jax
import numpy as np
import pytest

import pushjax
from tests.reference import maximal

HEPTAGON = [[0, 0], [6, 0], [7, 2.5], [5.5, 5], [2.5, 5.5], [-0.5, 4], [-1, 1.5]]
# A clockwise, non-convex 7-gon: checks that both formulations handle orientation.
CW_HEPTAGON = [[0, 0], [-1, 3], [1, 6], [4, 5.5], [3.5, 3], [7, 2], [5, -0.5]]

FINGER_RADIUS = 1.0
SUPPORT_MU = 0.3
FINGER_VELOCITY = (0.0, 5.0)
DURATION = 1.0
NUM_SAMPLES = 100  # samples k/99 s: none falls on the acceleration jump at 0.5 s
# Always two segments, so every push has the same shape and shares one compilation.
ACCELERATIONS = {
    "constant": [[0.5, 0.0, 0.0], [0.5, 0.0, 0.0]],
    "north": [[0.5, 0.0, 10.0], [0.5, 0.0, 0.0]],
    "oblique": [[0.5, 6.0, 8.0], [0.5, 0.0, 0.0]],
}
TOL = 1e-6


@dataclasses.dataclass(frozen=True)
class Scenario:
    contact_mu: float
    normal_angle: float  # rad, direction of n at t = 0
    contact: float  # u at t = 0
    acceleration: str
    slip: float = 0.0  # initial tangential slip of the object over the finger, cm/s
    omega: float = 0.0
    vertices: tuple = tuple(map(tuple, HEPTAGON))
    edge: int = 0

    @property
    def mode(self):
        if self.contact_mu == 0.0:
            return pushjax.Mode.FRICTIONLESS
        if np.isinf(self.contact_mu):
            return pushjax.Mode.ROLLING
        return pushjax.Mode.SLIDING_POSITIVE if self.slip > 0 else pushjax.Mode.SLIDING_NEGATIVE


def run_both(sc: Scenario):
    """Simulate `sc` with pushjax and with the reference, sampled at the same times."""
    system = pushjax.PushSystem(
        [list(v) for v in sc.vertices],
        sc.edge,
        FINGER_RADIUS,
        SUPPORT_MU,
        sc.contact_mu,
        981.0,
        mass=100.0,
    )
    accelerations = ACCELERATIONS[sc.acceleration]
    push = pushjax.Push(FINGER_VELOCITY, accelerations)
    body = maximal.body_geometry(sc.vertices, sc.edge)
    velocity = maximal.initial_velocity(
        body,
        FINGER_RADIUS,
        (0.0, 0.0),
        FINGER_VELOCITY,
        sc.contact,
        sc.normal_angle,
        sc.omega,
        sc.slip,
    )
    # pushjax checks that this velocity satisfies its form of the contact constraint.
    state0 = pushjax.initial_state(
        system, push, sc.contact, sc.normal_angle, velocity=velocity, omega=sc.omega
    )
    traj = pushjax.simulate(system, push, state0, DURATION, num_samples=NUM_SAMPLES)
    ref = maximal.simulate_maximal(
        sc.vertices,
        sc.edge,
        FINGER_RADIUS,
        SUPPORT_MU,
        sc.contact_mu,
        FINGER_VELOCITY,
        accelerations,
        contact=sc.contact,
        normal_angle=sc.normal_angle,
        velocity=velocity,
        omega=sc.omega,
        t_eval=np.asarray(traj.t),
        duration=DURATION,
    )
    return system, traj, ref


def max_differences(system, traj, ref):
    """Largest differences over the samples pushjax marks valid."""
    ok = np.asarray(traj.valid)
    mass = float(system.mass)

    def diff(a, b):
        return float(np.max(np.abs(np.asarray(a) - b)[ok]))

    f_n = np.asarray(traj.f_n)[ok] / mass
    return {
        "u": diff(traj.u, ref.u),
        "theta": diff(traj.theta, ref.theta),
        "x": diff(traj.x, ref.x),
        "y": diff(traj.y, ref.y),
        "omega": diff(traj.omega, ref.omega),
        "f_n_rel": float(np.max(np.abs(f_n - ref.f_n[ok]) / np.abs(ref.f_n[ok]))),
        "f_t_rel": diff(np.asarray(traj.f_t) / mass, ref.f_t) / float(np.max(np.abs(ref.f_n[ok]))),
    }


def assert_agreement(system, traj, ref):
    diffs = max_differences(system, traj, ref)
    print({k: f"{v:.2e}" for k, v in diffs.items()})
    for name, value in diffs.items():
        assert value <= TOL, f"{name} differs by {value:.3g} (tolerance {TOL:g}); {diffs}"
    # The reference stayed on its constraint manifold.
    assert np.nanmax(np.abs(ref.gap)) < 1e-9


FRICTIONLESS = {a: Scenario(0.0, 1.27, 1.0, a) for a in ("constant", "north", "oblique")}
ROLLING = {a: Scenario(np.inf, 1.27, 1.0, a) for a in ("constant", "north", "oblique")}
SLIDING = {
    **{f"positive-{a}": Scenario(0.1, 1.94, -1.0, a, slip=3.0) for a in ACCELERATIONS},
    "negative-constant": Scenario(0.1, 1.1, 1.0, "constant", slip=-3.0),
}
CLOCKWISE = {
    "frictionless": Scenario(0.0, 1.27, 1.0, "oblique", vertices=tuple(map(tuple, CW_HEPTAGON))),
    "rolling": Scenario(
        np.inf, 1.57, -1.0, "oblique", omega=0.3, vertices=tuple(map(tuple, CW_HEPTAGON))
    ),
    "sliding": Scenario(
        0.1, 1.87, -1.0, "oblique", slip=3.0, vertices=tuple(map(tuple, CW_HEPTAGON))
    ),
}
SCENARIOS = {
    **{f"frictionless-{k}": v for k, v in FRICTIONLESS.items()},
    **{f"rolling-{k}": v for k, v in ROLLING.items()},
    **{f"sliding-{k}": v for k, v in SLIDING.items()},
    **{f"cw-{k}": v for k, v in CLOCKWISE.items()},
}


@pytest.mark.slow
@pytest.mark.parametrize("name", list(SCENARIOS))
def test_matches_maximal_coordinates(name):
    sc = SCENARIOS[name]
    system, traj, ref = run_both(sc)
    # The scenario is what it claims: one mode, valid for the whole push.
    assert int(traj.outcome) == pushjax.Outcome.COMPLETED
    assert ref.event is None and ref.end_time == DURATION
    assert np.all(np.asarray(traj.valid))
    assert int(traj.num_switches) == 0
    assert np.all(np.asarray(traj.mode) == sc.mode)
    assert np.all(ref.f_n > 0)
    if sc.mode == pushjax.Mode.ROLLING:
        assert np.max(np.abs(ref.slip)) < 1e-9
    elif sc.mode != pushjax.Mode.FRICTIONLESS:
        # A clear slip, of one sign, all the way.
        assert np.all(np.sign(ref.slip) == np.sign(sc.slip))
        assert np.min(np.abs(ref.slip)) > 0.1
    assert_agreement(system, traj, ref)


@pytest.mark.slow
def test_leaving_the_edge_matches_reference_crossing_time():
    sc = Scenario(0.0, 1.57, 1.0, "oblique")
    system, traj, ref = run_both(sc)
    assert ref.event == "edge_hi"
    assert 0.5 < ref.end_time < DURATION
    assert int(traj.outcome) == pushjax.Outcome.LEFT_EDGE
    assert abs(float(traj.end_time) - ref.end_time) <= TOL
    assert float(traj.final_state[1]) == pytest.approx(float(system.u_hi), abs=1e-9)
    assert_agreement(system, traj, ref)


@pytest.mark.slow
def test_separation_matches_reference_time():
    # Rolling, accelerated north: f_n reaches zero after the acceleration stops.
    sc = Scenario(np.inf, 1.57, 2.0, "north")
    system, traj, ref = run_both(sc)
    assert ref.event == "separation"
    assert int(traj.outcome) == pushjax.Outcome.SEPARATED
    assert abs(float(traj.end_time) - ref.end_time) <= TOL
    ok = np.asarray(traj.valid)
    for name in ("u", "theta", "omega"):
        got = np.asarray(getattr(traj, name))[ok]
        assert np.max(np.abs(got - getattr(ref, name)[ok])) <= TOL, name


def test_reference_support_friction_matches_closed_form():
    """The reference quadrature against pushjax's exact formulas (independent code).

    Instantaneous centres on a vertex, just off an edge's line, inside, outside and far
    away, plus pure translation.
    """
    body = maximal.body_geometry(HEPTAGON, 0)
    polygon = pushjax.Polygon(HEPTAGON)
    friction = maximal.SupportFriction(body.ccw)
    rng = np.random.default_rng(0)
    a, b = body.ccw[2], body.ccw[3]
    normal = np.array([a[1] - b[1], b[0] - a[0]]) / np.linalg.norm(b - a)
    centres = [
        body.ccw[4],
        0.3 * a + 0.7 * b + 1e-9 * normal,
        0.3 * a + 0.7 * b - 1e-6 * normal,
        2.0 * a - b + 1e-7 * normal,
        np.array([0.5, -0.2]),
        np.array([9.0, 4.0]),
        np.array([40.0, -30.0]),
    ]
    cases = [(np.array([c[1], -c[0]]) * w, w) for c in centres for w in (-2.0, 3.0)]
    cases += [(rng.normal(size=2) * 5, rng.normal() * 2) for _ in range(10)]
    cases += [(np.array([3.0, -4.0]), 0.0)]
    exact = jax.jit(pushjax.support_friction)
    for v, w in cases:
        force, torque = friction(v, w, SUPPORT_MU)
        exact_force, exact_torque = exact(polygon, v, w, SUPPORT_MU, 981.0)
        scale = SUPPORT_MU * 981.0
        assert np.max(np.abs(force - np.asarray(exact_force))) <= 1e-11 * scale
        assert abs(torque - float(exact_torque)) <= 1e-11 * scale * body.circumradius
    # Pure translation: F = -μ g v̂ and no torque about the centroid.
    force, torque = friction(np.array([3.0, -4.0]), 0.0, SUPPORT_MU)
    np.testing.assert_allclose(force, -SUPPORT_MU * 981.0 * np.array([0.6, -0.8]), rtol=1e-13)
    assert abs(torque) < 1e-11


def test_reference_geometry_matches_polygon():
    """Shoelace area, centroid, ρ and edge frame agree with `pushjax.Polygon`."""
    for vertices in (HEPTAGON, CW_HEPTAGON):
        body = maximal.body_geometry(vertices, 0)
        polygon = pushjax.Polygon(vertices)
        np.testing.assert_allclose(body.area, float(polygon.area), rtol=1e-14)
        np.testing.assert_allclose(body.centroid, np.asarray(polygon.origin), atol=1e-14)
        np.testing.assert_allclose(body.rho, float(polygon.radius_of_gyration), rtol=1e-14)
        np.testing.assert_allclose(body.d, float(polygon.edge_distance[0]), rtol=1e-14)
        np.testing.assert_allclose(body.t_b, np.asarray(polygon.edge_tangent[0]), atol=1e-15)
        np.testing.assert_allclose(
            [body.u_lo, body.u_hi],
            [float(polygon.edge_u_lo[0]), float(polygon.edge_u_hi[0])],
            atol=1e-14,
        )
