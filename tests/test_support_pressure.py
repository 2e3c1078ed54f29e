r"""Support pressure β: uniform pressure mixed with equal point supports at the vertices.

The law (`pushjax.support_friction(..., pressure=β)`; docs/model.md, "Support
pressure"), per unit mass, with q_i the vertex relative to the centroid and
v_i = v + ω J q_i:

    F = (1 - β) F_uniform - β (μ g / n) Σ_i v̂_i,
    τ = (1 - β) τ_uniform - β (μ g / n) Σ_i q_i × v̂_i.

References, each independent of pushjax's code:

- the vertex term: a plain NumPy loop over the vertices (`_vertex_loop`);
- the uniform term: the dense quadrature of `tests/reference/maximal.py`
  (`SupportFriction`, itself checked against the closed form to 1e-11);
- analytic limits: translation, rotation of a square about its centroid, the
  small-ω torque slope, and the dynamics' ∂ω̇/∂ω of an off-centre push;
- central finite differences for the derivatives, and one maximal-coordinate
  simulation (whose support friction is the reference's) at β = 0.5.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pushjax
from pushjax._cli._scenario import ScenarioError, parse_scenario
from pushjax._model._friction import FAR_FIELD_RATIO, _uniform_support_friction
from tests.reference import maximal

MU, GRAVITY = 0.3, 981.0
SCALE = MU * GRAVITY

# A non-symmetric heptagon (its vertex mean is not its centroid), an L-shape
# (non-convex) and a 4 × 4 square (centrally symmetric, half-side 2).
_ANGLES = np.linspace(0, 2 * np.pi, 8)[:-1] + 0.3
_RADII = np.array([3.0, 4.0, 3.5, 5.0, 4.0, 3.0, 4.5])
HEPTAGON = np.array([1.0, -2.0]) + _RADII[:, None] * np.stack(
    [np.cos(_ANGLES), np.sin(_ANGLES)], -1
)
L_SHAPE = np.array([[0, 0], [4, 0], [4, 1], [1, 1], [1, 4], [0, 4]], dtype=float)
SQUARE = np.array([[0, 0], [4, 0], [4, 4], [0, 4]], dtype=float)
HALF_SIDE = 2.0
SHAPES = {"heptagon": HEPTAGON, "L-shape": L_SHAPE, "square": SQUARE}


def _rot90(v):
    return np.array([-v[1], v[0]])


def _cross(a, b):
    return a[0] * b[1] - a[1] * b[0]


def _vertex_loop(body_vertices, v, omega, mu=MU, gravity=GRAVITY):
    """`(F, τ)` of point supports `μ g / n` at each vertex, one vertex at a time."""
    n = len(body_vertices)
    force, torque = np.zeros(2), 0.0
    for q in body_vertices:
        v_q = np.asarray(v, float) + omega * _rot90(q)
        speed = np.hypot(*v_q)
        if speed == 0.0:  # rotation about this vertex: it contributes zero (the convention)
            continue
        force -= (mu * gravity / n) * v_q / speed
        torque -= (mu * gravity / n) * _cross(q, v_q) / speed
    return force, torque


def _body(vertices):
    poly = pushjax.Polygon(vertices)
    return poly, np.asarray(vertices, float) - np.asarray(poly.origin)


def _ccw(body_vertices):
    return maximal.body_geometry(body_vertices, 0).ccw  # orientation from its shoelace


@jax.jit
def _f(poly, x):
    """`x = (v_x, v_y, ω, μ, β) ↦ (F_x, F_y, τ)` (one compile per vertex count)."""
    force, torque = pushjax.support_friction(poly, x[:2], x[2], x[3], GRAVITY, x[4])
    return jnp.concatenate([force, torque[None]])


_jac = jax.jit(jax.jacfwd(_f, argnums=1))


def _friction(poly, v, omega, beta, mu=MU):
    out = np.asarray(_f(poly, jnp.array([v[0], v[1], omega, mu, beta])))
    return out[:2], float(out[2])


def _assert_close(got, want, radius, rtol):
    (f, t), (f_ref, t_ref) = got, want
    assert np.linalg.norm(f - f_ref) <= rtol * max(np.linalg.norm(f_ref), 1e-3 * SCALE)
    assert abs(t - t_ref) <= rtol * max(abs(t_ref), 1e-3 * SCALE * radius)


def _cases(radius):
    """(v, ω): c inside, near, at a vertex's distance, far, ω = 0 and a random one."""
    rng = np.random.default_rng(7)
    out = []
    for c, omega in [
        (np.array([0.4, -0.3]), 1.5),
        (np.array([2.0, 1.0]) * radius / 2.2, -0.8),
        (1.7 * radius * np.array([0.6, 0.8]), 2.0),
        (0.99 * FAR_FIELD_RATIO * radius * np.array([0.6, -0.8]), 0.3),
        (1.01 * FAR_FIELD_RATIO * radius * np.array([0.6, -0.8]), 0.3),
        (300 * radius * np.array([-1.0, 0.0]), -0.05),
    ]:
        out.append((-omega * _rot90(c), omega))
    out.append((np.array([1.2, -3.0]), 0.0))
    out += [(rng.normal(size=2) * 4, rng.normal() * 2) for _ in range(6)]
    return out


# --- β = 0 is the existing law -------------------------------------------------------


def test_zero_pressure_is_the_uniform_law_bit_for_bit():
    """β = 0 (traced, as `PushSystem.support_pressure` is) returns exactly the uniform
    law, over random velocities and every regime (rest, ω = 0, v = 0, far), directly
    and through `contact_friction` (the path of the plant and of Table 1)."""
    system = pushjax.PushSystem(pushjax.PAPER_HEPTAGON, edge=0, support_mu=0.3, contact_mu=0.0)
    assert float(system.support_pressure) == 0.0
    poly = system.polygon
    rng = np.random.default_rng(11)
    vel = rng.normal(size=(400, 2)) * 5
    omega = rng.normal(size=400) * np.where(rng.random(400) < 0.3, 0.01, 2.0)
    omega[:40] = 0.0
    vel[40:50] = 0.0
    vel, omega = jnp.asarray(vel), jnp.asarray(omega)

    @jax.jit
    def both(beta):
        mixed = jax.vmap(lambda v, w: pushjax.support_friction(poly, v, w, MU, GRAVITY, beta))
        plain = jax.vmap(lambda v, w: _uniform_support_friction(poly, v, w, MU, GRAVITY))
        return mixed(vel, omega), plain(vel, omega)

    for got, want in zip(*both(jnp.asarray(0.0)), strict=True):
        np.testing.assert_array_equal(np.asarray(got), np.asarray(want))

    @jax.jit
    def contact(system):
        t_b, n_b = system.edge_tangent, system.edge_normal

        def old(v, w):  # contact_friction's frame maps around the uniform law
            force, torque = _uniform_support_friction(
                system.polygon, -v[0] * t_b + v[1] * n_b, w, system.support_mu, system.gravity
            )
            return -jnp.dot(force, t_b), jnp.dot(force, n_b), torque

        new = jax.vmap(lambda v, w: pushjax.contact_friction(system, 0.0, w, v[0], v[1]))
        return new(vel, omega), jax.vmap(old)(vel, omega)

    for got, want in zip(*contact(system), strict=True):
        np.testing.assert_array_equal(np.asarray(got), np.asarray(want))


# --- β = 1 and mixtures against independent formulations ---------------------------


@pytest.mark.parametrize("shape", list(SHAPES))
def test_full_pressure_against_vertex_loop(shape):
    poly, vb = _body(SHAPES[shape])
    radius = float(poly.circumradius)
    for v, omega in _cases(radius):
        got = _friction(poly, v, omega, 1.0)
        _assert_close(got, _vertex_loop(vb, v, omega), radius, rtol=1e-13)


@pytest.mark.parametrize("shape", list(SHAPES))
def test_mixture_against_quadrature_and_vertex_loop(shape):
    """β = 0.3: (1 - β) × dense quadrature of the uniform law + β × the vertex loop."""
    beta = 0.3
    poly, vb = _body(SHAPES[shape])
    uniform = maximal.SupportFriction(_ccw(vb))
    radius = float(poly.circumradius)
    for v, omega in _cases(radius):
        f_u, t_u = uniform(v, omega, MU, GRAVITY)
        f_v, t_v = _vertex_loop(vb, v, omega)
        want = ((1 - beta) * f_u + beta * f_v, (1 - beta) * t_u + beta * t_v)
        _assert_close(_friction(poly, v, omega, beta), want, radius, rtol=1e-10)


def test_reference_pressure_matches_pushjax():
    """The maximal-coordinate reference's own point supports (used below) agree."""
    poly, vb = _body(HEPTAGON)
    reference = maximal.SupportFriction(_ccw(vb), pressure=0.5)
    radius = float(poly.circumradius)
    for v, omega in _cases(radius):
        _assert_close(
            _friction(poly, v, omega, 0.5), reference(v, omega, MU, GRAVITY), radius, 1e-10
        )


# --- Limits ---------------------------------------------------------------------------


@pytest.mark.parametrize("beta", [0.0, 0.3, 1.0])
def test_translation_limit(beta):
    """ω = 0: F = -μ g v̂ for any β; τ = -β (μ g / n) (Σ q_i) × v̂ (nonzero here: the
    heptagon's vertex mean is not its centroid)."""
    poly, vb = _body(HEPTAGON)
    radius = float(poly.circumradius)
    q_sum = vb.sum(axis=0)
    assert np.linalg.norm(q_sum) > 0.1 * radius
    for angle in (0.3, 2.0, -2.5):
        vhat = np.array([np.cos(angle), np.sin(angle)])
        force, torque = _friction(poly, 2.5 * vhat, 0.0, beta)
        np.testing.assert_allclose(force, -SCALE * vhat, rtol=0, atol=1e-13 * SCALE)
        expected = -beta * SCALE / len(vb) * _cross(q_sum, vhat)
        assert abs(torque - expected) <= 1e-12 * SCALE * radius


@pytest.mark.parametrize("beta", [0.0, 0.5, 1.0])
def test_square_rotating_about_its_centroid(beta):
    """v = 0: F = 0 by central symmetry, and τ = -μ g sign(ω) × (mean lever arm):
    (1 - β) a (√2 + asinh 1)/3 (the mean |q| over the square) + β a √2 (the corners)."""
    poly, _ = _body(SQUARE)
    a = HALF_SIDE
    arm = (1 - beta) * a * (np.sqrt(2) + np.arcsinh(1.0)) / 3 + beta * a * np.sqrt(2)
    for omega in (1.3, -0.4):
        force, torque = _friction(poly, np.zeros(2), omega, beta)
        np.testing.assert_allclose(force, 0.0, atol=1e-12 * SCALE)
        np.testing.assert_allclose(torque, -SCALE * np.sign(omega) * arm, rtol=1e-12)


def test_at_rest_is_zero_with_zero_derivatives():
    poly, _ = _body(HEPTAGON)
    x = jnp.array([0.0, 0.0, 0.0, MU, 0.5])
    assert np.all(np.asarray(_f(poly, x)) == 0.0)
    assert np.all(np.asarray(_jac(poly, x)) == 0.0)


# --- Turning under a push -------------------------------------------------------------
#
# Why point supports make a pushed square turn less, derived rather than assumed.
# Near translation (ε = ω/|v| small) each point's direction is v̂_q ≈ v̂ + ε(I - v̂v̂ᵀ)Jq,
# so the torque is τ ≈ -(μ g/|v|) ω m₂ - β (μ g/n)(Σ q_i) × v̂, with the second moment
# m₂ = (1 - β) (1/A)∫(q·v̂)² dA + β (1/n) Σ (q_i·v̂)². For the square of half-side a,
# Σ q_i = 0 and m₂ = (1 - β) a²/3 + β a² for every direction: the corners resist
# rotation three times as strongly as the uniform disk of support does, and add no
# torque in pure translation. The force changes only at O(ε²) (∫ q dA = Σ q_i = 0). In
# frictionless contact ω̇ = (u(K - F_n) + τ)/(u² + ρ²), so at the translating state
# ω̇ is the same for every β, and ∂ω̇/∂ω = -(μ g/|v|) m₂/(u² + ρ²) (K, F_n and τ have
# no first-order dependence on ω through v_n there): larger braking for larger β.
# It does *not* follow that |ω̇| is always smaller: once ω̇ changes sign the braking
# makes it larger in magnitude. What holds is that ω grows less: |ω| and |θ| stay
# smaller along the push, checked by simulation below. (For a polygon whose vertex
# mean is off the centroid the β term adds a translation torque of either sign, so the
# claim is about the square, not every shape.)


def _square_push(beta):
    system = pushjax.PushSystem(
        SQUARE, edge=0, finger_radius=1.0, support_mu=MU, contact_mu=0.0, support_pressure=beta
    )
    push = pushjax.Push([0.0, 5.0], [])
    return system, push, pushjax.initial_state(system, push, 1.0, np.pi / 2)


@pytest.mark.parametrize("beta", [0.0, 0.5, 1.0])
def test_square_push_turning_rate_analytic(beta):
    system, _, state0 = _square_push(beta)
    v_F = jnp.array([0.0, 5.0])
    u, a = 1.0, HALF_SIDE
    rho2 = 2 * a**2 / 3
    assert float(system.rho) ** 2 == pytest.approx(rho2, rel=1e-14)

    def omega_dot(x):
        return pushjax.frictionless_vector_field(system, x, v_F, jnp.zeros(2))[0][2]

    # Translating at v = v_F (along n): F_n = -μ g, τ = 0, K = 0.
    np.testing.assert_allclose(omega_dot(state0), u * SCALE / (u**2 + rho2), rtol=1e-13)
    m2 = (1 - beta) * a**2 / 3 + beta * a**2
    slope = jax.jacfwd(omega_dot)(state0)[2]
    np.testing.assert_allclose(slope, -(SCALE / 5.0) * m2 / (u**2 + rho2), rtol=1e-11)


@pytest.mark.slow
def test_square_pushed_off_centre_turns_less_on_point_supports():
    """Simulated 0.5 s frictionless push at 5 cm/s, contact 1 cm off-centre: with all
    the weight on the corners (β = 1) the square turns less at every sample."""
    runs = {}
    for beta in (0.0, 1.0):
        system, push, state0 = _square_push(beta)
        traj = pushjax.simulate(system, push, state0, 0.5, num_samples=11)
        assert int(traj.outcome) == pushjax.Outcome.COMPLETED
        runs[beta] = traj
    uniform, corners = runs[0.0], runs[1.0]
    theta0 = float(uniform.theta[0])
    assert float(corners.theta[0]) == theta0
    turn_u = np.abs(np.asarray(uniform.theta)[1:] - theta0)
    turn_c = np.abs(np.asarray(corners.theta)[1:] - theta0)
    assert np.all(turn_c < turn_u) and turn_u[-1] > 0.1
    assert np.all(np.abs(np.asarray(corners.omega)[1:]) < np.abs(np.asarray(uniform.omega)[1:]))


# --- Derivatives against finite differences ------------------------------------------


def _central_difference(f, x, steps):
    """Richardson-extrapolated central differences (error O(h⁴)), column per input."""
    cols = []
    for i, h in enumerate(steps):
        e = np.zeros_like(x)
        e[i] = 1.0

        def diff(h, e=e):
            return (np.asarray(f(x + h * e)) - np.asarray(f(x - h * e))) / (2 * h)

        cols.append((4 * diff(h / 2) - diff(h)) / 3)
    return np.stack(cols, axis=1)


def _steps(x, radius):
    speed = np.linalg.norm(x[:2]) + abs(x[2]) * radius
    return 1e-4 * np.array([speed, speed, speed / radius, 0.1, 0.1])


@pytest.mark.parametrize("beta", [0.0, 0.4, 1.0])
@pytest.mark.parametrize("where", ["c inside", "c outside", "far", "omega = 0"])
def test_derivatives_match_finite_differences(where, beta):
    """jacfwd in (v, ω, μ, β) against central differences; the β column also against
    the exact difference F(β = 1) - F(β = 0) (the law is affine in β)."""
    poly, _ = _body(HEPTAGON)
    radius = float(poly.circumradius)
    c, omega = {
        "c inside": (np.array([0.5, -0.8]), 1.1),
        "c outside": (1.6 * radius * np.array([0.8, 0.6]), -0.7),
        "far": (40 * radius * np.array([0.8, 0.6]), 0.1),
        "omega = 0": (None, 0.0),
    }[where]
    v = np.array([1.2, -0.5]) if c is None else -omega * _rot90(c)
    x = np.array([*v, omega, MU, beta])
    jf = np.asarray(_jac(poly, jnp.asarray(x)))
    assert np.all(np.isfinite(jf))
    jd = _central_difference(lambda z: _f(poly, jnp.asarray(z)), x, _steps(x, radius))
    np.testing.assert_allclose(jf, jd, rtol=1e-7, atol=1e-7 * np.abs(jd).max())
    ends = [np.asarray(_f(poly, jnp.asarray([*x[:4], b]))) for b in (0.0, 1.0)]
    np.testing.assert_allclose(jf[:, 4], ends[1] - ends[0], rtol=1e-12, atol=1e-12 * SCALE)


def test_torque_slope_at_zero_omega():
    """dτ/dω at ω = 0: -(μ g/|v|) [(1 - β)(1/A)∫(q·v̂)² dA + β (1/n)Σ(q_i·v̂)²], with
    the area moment by a NumPy edge-midpoint rule on a fan (exact for quadratics)."""
    poly, vb = _body(HEPTAGON)
    ccw = _ccw(vb)
    second = np.zeros((2, 2))
    for k in range(1, len(ccw) - 1):
        p = np.array([ccw[0], ccw[k], ccw[k + 1]])
        area = 0.5 * _cross(p[1] - p[0], p[2] - p[0])
        mids = (p + np.roll(p, -1, axis=0)) / 2
        second += area / 3 * mids.T @ mids
    vel = np.array([1.2, -0.5])
    speed = np.linalg.norm(vel)
    vhat = vel / speed
    beta = 0.6
    m2 = (1 - beta) * vhat @ second @ vhat / float(poly.area) + beta * np.mean((vb @ vhat) ** 2)
    jf = np.asarray(_jac(poly, jnp.asarray([*vel, 0.0, MU, beta])))
    np.testing.assert_allclose(jf[2, 2], -SCALE * m2 / speed, rtol=1e-12)


def test_derivatives_at_rotation_about_a_vertex():
    """v_k = 0 exactly (rotation about vertex k): that vertex's direction is set-valued.

    - Its term is taken as zero, the midpoint of its one-sided limits: along a line
      y + h δ, v_k = h d with d = A_k δ, so the term is -(β μ g/n)(d̂, q_k × d̂) sign(h).
      Hence the one-sided jump f(y + hδ) - f(y) - h J δ → that term as h → 0+, and the
      symmetric second difference f(y + hδ) + f(y - hδ) - 2 f(y) → 0.
    - jacfwd is finite, and is the derivative of everything else (smooth there): it
      matches central differences of f minus the NumPy term of vertex k.
    """
    beta = 0.5
    poly, vb = _body(HEPTAGON)
    radius = float(poly.circumradius)
    n = len(vb)
    k = 2
    q_k = np.asarray(poly.ccw_vertices)[k]
    # A power of two, so that ω q_k is exact and v_k = 0 exactly even where XLA fuses
    # v - ω q into one FMA (for other ω it leaves the rounding error of ω q_k, ~1e-16:
    # then the vertex is not at rest and its derivative is ~1/|v_k|, as it should be).
    omega = 0.5
    v = np.array([omega * q_k[1], -omega * q_k[0]])  # v + ω J q_k = 0 exactly
    assert np.all(v + omega * _rot90(q_k) == 0.0)
    x = np.array([*v, omega, MU, beta])

    def term_k(z):
        v_k = z[:2] + z[2] * _rot90(q_k)
        if not v_k.any():  # still at rest (a step in μ or β): zero, as pushjax's
            return np.zeros(3)
        d = v_k / np.linalg.norm(v_k)
        return -(z[4] * z[3] * GRAVITY / n) * np.array([*d, _cross(q_k, d)])

    def f(z):
        return np.asarray(_f(poly, jnp.asarray(z)))

    jf = np.asarray(_jac(poly, jnp.asarray(x)))
    assert np.all(np.isfinite(jf))
    # Columns v, ω: f without vertex k is smooth (the uniform law is C¹ with c on a
    # vertex: its derivative kernel ~ 1/|q - c| is integrable), so FD to ~h log h.
    steps = 1e-7 * (np.linalg.norm(v) + abs(omega) * radius) * np.array([1.0, 1.0, 1 / radius])
    jd = _central_difference(lambda z: f(z) - term_k(z), x, [*steps, 1e-4, 1e-4])
    np.testing.assert_allclose(jf, jd, rtol=1e-4, atol=1e-4 * np.abs(jd).max())
    # The one-sided behaviour along a generic direction in (v, ω).
    delta = np.array([0.3, -0.7, 0.11, 0.0, 0.0])
    h = 1e-6
    jump = term_k(x + h * delta)
    one_sided = f(x + h * delta) - f(x) - h * jf @ delta
    np.testing.assert_allclose(one_sided, jump, atol=1e-5 * SCALE * radius)
    assert np.linalg.norm(jump) > 0.01 * SCALE
    second = f(x + h * delta) + f(x - h * delta) - 2 * f(x)
    np.testing.assert_allclose(second, 0.0, atol=1e-5 * SCALE * radius)


# --- The friction jet (GHO observer) -------------------------------------------------


JET_SYSTEM = pushjax.PushSystem(
    pushjax.PAPER_HEPTAGON, edge=0, support_mu=0.3, contact_mu=0.0, support_pressure=0.5
)


@jax.jit
def _jet_and_reference(z):
    jet = pushjax.friction_jet(JET_SYSTEM, z[0], z[1], z[2])

    def f(z):
        return jnp.stack(pushjax.contact_friction(JET_SYSTEM, 0.0, z[2], z[0], z[1]))

    return (jet.value, jet.jacobian, jet.hessian), (
        f(z),
        jax.jacfwd(f)(z),
        jax.jacfwd(jax.jacfwd(f))(z),
    )


@pytest.mark.parametrize(
    "z", [(0.1, 5.0, 0.3), (-1.0, 4.0, -0.8), (1.0, 5.0, 0.0), (0.3, 4.0, 0.02)]
)
def test_friction_jet_includes_point_supports(z):
    """`friction_jet` at β = 0.5 against nested autodiff of `contact_friction` (near
    field, ω = 0, far field); the vertex term is smooth there (every v_i ≠ 0)."""
    got, ref = _jet_and_reference(jnp.array(z))
    for g, r, tol in zip(got, ref, (1e-13, 1e-11, 1e-9), strict=True):
        g, r = np.asarray(g), np.asarray(r)
        assert np.all(np.isfinite(g))
        np.testing.assert_allclose(g, r, rtol=tol, atol=tol * (1.0 + np.max(np.abs(r))))
    # The point supports are a visible part of the jet (else the check passes at β = 0).
    uniform = pushjax.PushSystem(pushjax.PAPER_HEPTAGON, edge=0, support_mu=0.3)
    plain = pushjax.friction_jet(uniform, *z)
    assert np.max(np.abs(np.asarray(plain.jacobian) - np.asarray(got[1]))) > 1e-3 * np.max(
        np.abs(np.asarray(got[1]))
    )


def test_gho_map_jacobian_with_point_supports():
    """The GHO observer (which differentiates the jet) at β = 0.5, rolling contact:
    Φ and ∂Φ/∂x against nested `jax.jacfwd` through the exact `contact_friction`."""
    system = pushjax.PushSystem(
        pushjax.PAPER_HEPTAGON,
        edge=0,
        finger_radius=1.3,
        support_mu=0.3,
        contact_mu=np.inf,
        support_pressure=0.5,
    )
    push = pushjax.Push([0.3, 5.0], [[0.5, 1.0, 10.0]])
    obs = pushjax.GHOObserver(system, push, 10.0, map_inputs="current")
    _, v_F, a_F = pushjax.finger_motion(push, 0.2)

    def field(y):
        return pushjax.rolling_vector_field(system, y, v_F, a_F)[0]

    phi = pushjax.lie_derivatives(lambda y: y[0], field, obs.order - 1)
    x = jnp.array([1.3 * np.pi / 2 + 0.1, 0.6, 0.4])
    ref = jax.jit(lambda x: (phi(x), jax.jacfwd(phi)(x)))(x)
    got = jax.jit(lambda x: pushjax.observer_map_jacobian(obs, 0.2, x))(x)
    for g, r in zip(got, ref, strict=True):
        scale = 1.0 + np.max(np.abs(np.asarray(r)))
        np.testing.assert_allclose(g, r, rtol=1e-10, atol=1e-11 * scale)


# --- A maximal-coordinate simulation at β = 0.5 --------------------------------------


MAXIMAL_HEPTAGON = [[0, 0], [6, 0], [7, 2.5], [5.5, 5], [2.5, 5.5], [-0.5, 4], [-1, 1.5]]


@pytest.mark.slow
def test_matches_maximal_coordinates_with_point_supports():
    """Rolling push, accelerated north for 0.5 s, β = 0.5: pushjax's reduced simulation
    against the reference's free rigid body (its own quadrature and vertex loop)."""
    beta, contact, normal_angle = 0.5, 1.0, 1.27
    velocity_f = (0.0, 5.0)
    accelerations = [[0.5, 0.0, 10.0], [0.5, 0.0, 0.0]]
    system = pushjax.PushSystem(
        MAXIMAL_HEPTAGON, 0, 1.0, MU, np.inf, GRAVITY, support_pressure=beta
    )
    push = pushjax.Push(velocity_f, accelerations)
    body = maximal.body_geometry(MAXIMAL_HEPTAGON, 0)
    velocity = maximal.initial_velocity(
        body, 1.0, (0.0, 0.0), velocity_f, contact, normal_angle, 0.0, 0.0
    )
    state0 = pushjax.initial_state(system, push, contact, normal_angle, velocity=velocity)
    traj = pushjax.simulate(system, push, state0, 1.0, num_samples=100)
    ref = maximal.simulate_maximal(
        MAXIMAL_HEPTAGON,
        0,
        1.0,
        MU,
        np.inf,
        velocity_f,
        accelerations,
        contact=contact,
        normal_angle=normal_angle,
        velocity=velocity,
        t_eval=np.asarray(traj.t),
        duration=1.0,
        support_pressure=beta,
    )
    assert int(traj.outcome) == pushjax.Outcome.COMPLETED
    assert ref.event is None and np.all(np.asarray(traj.valid))
    for name in ("u", "theta", "x", "y", "omega"):
        diff = np.max(np.abs(np.asarray(getattr(traj, name)) - getattr(ref, name)))
        assert diff <= 1e-6, (name, diff)
    f_n = np.asarray(traj.f_n) / float(system.mass)
    assert np.max(np.abs(f_n - ref.f_n) / np.abs(ref.f_n)) <= 1e-6
    # β matters here: the uniform law's push differs by far more than the tolerance.
    uniform = pushjax.simulate(
        pushjax.PushSystem(MAXIMAL_HEPTAGON, 0, 1.0, MU, np.inf, GRAVITY),
        push,
        state0,
        1.0,
        num_samples=100,
    )
    assert np.max(np.abs(np.asarray(uniform.theta) - ref.theta)) > 1e-3


# --- Bad input ------------------------------------------------------------------------


@pytest.mark.parametrize("beta", [-0.1, 1.5, float("nan"), float("inf"), "half", True])
def test_bad_pressure_raises_naming_its_key(beta):
    with pytest.raises(pushjax.InputError, match=r"friction\.pressure"):
        pushjax.PushSystem(SQUARE, edge=0, support_pressure=beta)


def _scenario(**friction):
    return {
        "object": {"vertices": SQUARE.tolist(), "contact_edge": 0},
        "finger": {"radius": 1.0},
        "friction": {"support": 0.3, "contact": 0.0, **friction},
        "push": {"velocity": [0.0, 5.0], "duration": 0.5},
        "initial": {"contact": 0.5, "normal_angle": 90.0},
    }


def test_scenario_pressure_key():
    assert float(parse_scenario(_scenario()).system.support_pressure) == 0.0
    assert float(parse_scenario(_scenario(pressure=0.25)).system.support_pressure) == 0.25
    for bad in (1.5, -1, "x"):
        with pytest.raises(ScenarioError, match=r"friction\.pressure"):
            parse_scenario(_scenario(pressure=bad))
