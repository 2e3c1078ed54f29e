r"""Regressions of the simulator's events (issue 9), and its shared solve and root finder.

- Rolling-only contact ($\mu_c = \infty$) whose rolling force is tensile at a segment
  start separates there; it used to "slide" with the zero friction that the sliding
  field uses for an infinite $\mu_c$, and ran on frictionless.
- A sliding push whose denominator $D = \rho^2 + u(u + \sigma\mu_c d)$ falls to zero
  within a segment (Painlevé) ends `INCONSISTENT` just before the zero.
- `EventBisection` is an `optimistix.AbstractRootFinder` that brackets per lane and
  never raises; `solve_fixed_mode` lands its steps on the jumps it is given.

The references are independent of pushjax: the polygon's ρ² and centroid from
`conftest.polygon_reference`, the model's rolling force written out from MODEL.md,
the sliding denominator's roots by the quadratic formula, and closed-form solutions.
Both pushes have one acceleration segment and `NUM_SAMPLES` samples, so `simulate`
compiles once for the file.
"""

import ast
import math
import pathlib

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest
from conftest import polygon_reference

import pushjax
from pushjax import Mode, Outcome
from pushjax._simulation._events import PAINLEVE_MARGIN, EventBisection
from pushjax._simulation._solve import solve_fixed_mode

NUM_SAMPLES = 41
GRAVITY = 981.0
SUPPORT_MU = 0.3
N = np.array([0.0, 1.0])  # contact normal n at t = 0 (normal_angle = π/2)
T = np.array([-1.0, 0.0])  # T = J n
# PAPER_HEPTAGON's edge 0 runs from (0, 0) to (6, 0): its inward normal is +y, so d is
# the centroid's height and u = x - x_c along the edge. With n = (0, 1) the body frame
# is the world frame (θ = φ - angle(n_b) = 0).
AREA, CENTROID, RHO2 = polygon_reference(pushjax.PAPER_HEPTAGON)
D_EDGE = CENTROID[1]


def _system(contact_mu):
    return pushjax.PushSystem(
        pushjax.PAPER_HEPTAGON,
        edge=0,
        finger_radius=1.0,
        support_mu=SUPPORT_MU,
        contact_mu=contact_mu,
        gravity=GRAVITY,
    )


def _simulate(system, push, state0, duration):
    return pushjax.simulate(system, push, state0, jnp.asarray(duration), num_samples=NUM_SAMPLES)


def test_rolling_only_contact_with_tensile_rolling_force_separates():
    """μ_c = ∞, u₀ = 2 cm, the finger at 5 cm/s north, accelerating by (3000, 300) cm/s².

    At t = 0 the object moves with the finger (ω = 0), so support friction is
    F = -μ g v̂ = (0, -μ g) and τ = 0. Rolling (MODEL.md) with a_Fn = 300,
    a_FT = -3000, F_n = -μ g, F_T = 0:
    ω̇ = (u a_Fn - d a_FT - u F_n)/(u² + d² + ρ²) and f_n = a_Fn - u ω̇ - F_n < 0.
    Rolling only has no other mode, so the push separates at t = 0. (It used to
    report `left_edge` at 0.0276 s, in frictionless "sliding" throughout.)
    """
    system = _system(math.inf)
    push = pushjax.Push([0.0, 5.0], [[0.05, 3000.0, 300.0]])
    state0 = pushjax.initial_state(system, push, contact=2.0, normal_angle=np.pi / 2)
    u0, a_F = 2.0, np.array([3000.0, 300.0])
    a_Fn, a_FT, F_n = a_F @ N, a_F @ T, -SUPPORT_MU * GRAVITY
    omega_dot = (u0 * a_Fn - D_EDGE * a_FT - u0 * F_n) / (u0**2 + D_EDGE**2 + RHO2)
    f_n = a_Fn - u0 * omega_dot - F_n
    assert f_n < -400  # clearly tensile: not a round-off case

    traj = _simulate(system, push, state0, 0.05)
    assert Outcome(int(traj.outcome)) == Outcome.SEPARATED
    assert float(traj.end_time) == 0.0
    assert int(traj.num_switches) == 0
    valid = np.asarray(traj.valid)
    assert valid[0] and not valid[1:].any()
    # The reported force at the end is rolling's, the one that is tensile.
    assert int(traj.mode[0]) == Mode.ROLLING
    mass = float(system.mass)
    np.testing.assert_allclose(float(traj.f_n[0]) / mass, f_n, rtol=1e-10)


def _sliding_denominator(u, mu_c, sigma=1.0):
    """MODEL.md's sliding denominator ρ² + u (u + σ μ_c d), from the reference geometry."""
    return RHO2 + u * (u + sigma * mu_c * D_EDGE)


def test_sliding_into_the_painleve_region_is_inconsistent():
    """Sliding with μ_c = 1.98 (above 2ρ/d ≈ 1.97) from u₀ = -2.9 cm at a slip of 200 cm/s.

    For σ = +1 the denominator D(u) = ρ² + u(u + μ_c d) is negative between the roots
    of the quadratic, the lower one u* ≈ -2.729 cm on the edge: the contact slides from
    D(u₀) > 0 towards it. On the way, ω settles where ω̇ stays bounded, and f_n tends
    to a small positive limit: the trajectory runs into the singular point D = 0 with a
    bounded force (Génot and Brogliato 1999). Before the Painlevé event, the solver
    stepped through the pole (ω jumped from 0.04 to 25 rad/s) and the push was
    reported `SEPARATED`. Now it ends `INCONSISTENT` where D = `PAINLEVE_MARGIN` ρ²,
    within a microsecond of the sign change, with finite forces.
    """
    mu_c = 1.98
    system = _system(mu_c)
    push = pushjax.Push([0.0, 5.0], [[0.5, 0.0, 10.0]])
    u0, slip0 = -2.9, 200.0
    # Moving with the finger along n, and 200 cm/s along T: slip v_T - d ω - v_FT = 200.
    state0 = pushjax.initial_state(system, push, u0, np.pi / 2, velocity=5 * N + slip0 * T)
    b = mu_c * D_EDGE
    u_star = (-b - math.sqrt(b * b - 4 * RHO2)) / 2
    u_lo = -CENTROID[0]
    # The denominator changes sign on the edge, ahead of the contact.
    assert u_lo < u0 < u_star
    assert _sliding_denominator(u0, mu_c) > 0.1
    assert _sliding_denominator(u_star + 0.01, mu_c) < -1e-3

    traj = _simulate(system, push, state0, 0.01)
    assert Outcome(int(traj.outcome)) == Outcome.INCONSISTENT
    assert int(traj.num_switches) == 0
    valid = np.asarray(traj.valid)
    assert np.all(np.asarray(traj.mode)[valid] == Mode.SLIDING_POSITIVE)
    t, s, u, omega, v_T = (
        np.asarray(getattr(traj, k))[valid] for k in ("t", "s", "u", "omega", "v_T")
    )
    # Still clearly slipping, and u increasing towards u*: D decreasing to 0.
    # v_F = (0, 5 + 10 t) and T = (-sin φ, cos φ) with φ = s / r, r = 1.
    v_FT = (5.0 + 10.0 * t) * np.cos(s)
    slip = v_T - D_EDGE * omega - v_FT
    assert np.all(slip > 150)
    assert np.all(np.diff(u) > 0)
    denominators = _sliding_denominator(u, mu_c)
    assert np.all(np.diff(denominators) < 0)
    # It ends where D = PAINLEVE_MARGIN ρ², just before u*, which at the current rate
    # u̇ = slip - r ω it would reach within a microsecond.
    u_end = float(traj.final_state[1])
    np.testing.assert_allclose(_sliding_denominator(u_end, mu_c), PAINLEVE_MARGIN * RHO2, rtol=1e-3)
    assert 0 < (u_star - u_end) / (slip[-1] - omega[-1]) < 1e-6
    # The forces there are finite, and f_n is positive: no separation.
    f_n = np.asarray(traj.f_n)[valid]
    assert np.all(np.isfinite(f_n)) and np.all(f_n > 0)


def test_event_bisection_brackets_each_lane_and_never_raises():
    """Roots of increasing and decreasing functions, and a bracket without a sign change.

    optimistix's `Bisection(flip="detect")` raises on the last; diffrax hands every
    lane of a vmapped batch to the root finder once any lane has an event.
    """
    finder = EventBisection(rtol=1e-14, atol=1e-13)
    assert isinstance(finder, optx.AbstractRootFinder)

    def root(fn, lower, upper, args=None):
        options = dict(lower=lower, upper=upper)
        sol = optx.root_find(fn, finder, upper, args, options=options, throw=False)
        return sol.value, sol.result == optx.RESULTS.successful

    for fn, expected in [
        (lambda t, args: t**2 - 2.0, math.sqrt(2.0)),  # increasing
        (lambda t, args: 2.0 - t**2, math.sqrt(2.0)),  # decreasing
    ]:
        value, successful = root(fn, jnp.asarray(1.0), jnp.asarray(2.0))
        assert bool(successful)
        assert abs(float(value) - expected) <= 1e-13 + 1e-14 * expected

    # Per lane: one increasing, one decreasing, one with no root (it shrinks onto an end).
    def lanes(t, args):
        return jnp.stack([t - 0.3, 0.7 - t, t + 5.0])[args]

    values, successful = jax.vmap(lambda k: root(lanes, jnp.asarray(0.0), jnp.asarray(1.0), k))(
        jnp.arange(3)
    )
    assert np.all(np.asarray(successful))
    np.testing.assert_allclose(np.asarray(values)[:2], [0.3, 0.7], rtol=0, atol=2e-13)
    assert 0.0 <= float(values[2]) <= 1.0


def test_solve_fixed_mode_lands_on_jumps():
    """y' = a(t) y with a piecewise constant, jumping at 0.3 and 0.7 s: y = exp(∫ a).

    Saved at `ts` and at the end (a pair), and as dense output; both match the exact
    solution to the tolerances' order. No jumps (an empty array) is a plain solve.
    """
    jumps = jnp.array([0.3, 0.7])
    rates = jnp.array([1.0, -2.0, 0.5])

    def rate(t):
        return rates[jnp.searchsorted(jumps, t, side="right")]

    def exact(t):
        t = np.asarray(t)
        integral = (
            np.minimum(t, 0.3) * 1.0
            - 2.0 * np.clip(t - 0.3, 0.0, 0.4)
            + 0.5 * np.maximum(t - 0.7, 0.0)
        )
        return np.exp(integral)

    term = diffrax.ODETerm(lambda t, y, args: rate(t) * y)
    ts = jnp.linspace(0.0, 1.0, 11)
    settings = dict(rtol=1e-10, atol=1e-10, max_steps=1000)
    sol = solve_fixed_mode(
        term, jnp.asarray(1.0), 0.0, 1.0, jumps=jumps, ts=ts, save_t1=True, **settings
    )
    assert sol.result == diffrax.RESULTS.successful
    (t_samples, t_end), (y_samples, y_end) = sol.ts, sol.ys
    np.testing.assert_allclose(t_samples, ts)
    np.testing.assert_allclose(y_samples, exact(ts), rtol=1e-8)
    assert float(t_end[-1]) == 1.0
    np.testing.assert_allclose(y_end[-1], exact(1.0), rtol=1e-8)

    dense = solve_fixed_mode(term, jnp.asarray(1.0), 0.0, 1.0, jumps=jumps, dense=True, **settings)
    np.testing.assert_allclose(jax.vmap(dense.evaluate)(ts), exact(ts), rtol=1e-8)

    smooth = diffrax.ODETerm(lambda t, y, args: -y)
    plain = solve_fixed_mode(
        smooth, jnp.asarray(1.0), 0.0, 1.0, jumps=jnp.zeros(0), ts=ts, **settings
    )
    np.testing.assert_allclose(plain.ys, np.exp(-np.asarray(ts)), rtol=1e-8)

    with pytest.raises(ValueError, match="nothing to save"):
        solve_fixed_mode(smooth, jnp.asarray(1.0), 0.0, 1.0, **settings)


def test_simulation_imports_no_private_modules_of_other_packages():
    """No `from optimistix._solver... import _X`: only public names of other packages."""
    root = pathlib.Path(pushjax.__file__).parent / "_simulation"
    offending = []
    for path in sorted(root.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == 0:
                if node.module == "__future__":
                    continue
                names = [node.module or "", *(a.name for a in node.names)]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            if any(part.startswith("_") for name in names for part in name.split(".")):
                offending.append(f"{path.name}:{node.lineno}")
    assert not offending, offending
