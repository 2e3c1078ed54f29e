"""The friction jet against nested automatic differentiation of `contact_friction`.

The jet's near-field branch differentiates the closed form in the instantaneous centre
by boundary integrals (the divergence theorem) and chains through c = Jv/ω by hand;
its far-field branch takes the moment expansion's derivatives in P = iωR/V as
bilinear forms of the power vectors and chains through P(v, ω) and V/|V| by hand, on
second-order jets. The reference is plain `jax.jacfwd` (twice) through
`pushjax.contact_friction`, i.e. through `support_friction` as the plant uses it,
which shares no derivative formula with the jet; the far branch is also checked
against a dense fan Gauss rule differentiated node by node (the dissipation's
per-node derivatives), which shares nothing with the expansion.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pushjax
from pushjax import PAPER_HEPTAGON
from pushjax._model._friction import FAR_FIELD_RATIO, _integrals_far_field

SYSTEM = pushjax.PushSystem(PAPER_HEPTAGON, edge=0, support_mu=0.3, contact_mu=0.0)
RADIUS = float(SYSTEM.polygon.circumradius)


def _reference(z):
    def f(z):
        return jnp.stack(pushjax.contact_friction(SYSTEM, 0.0, z[2], z[0], z[1]))

    return f(z), jax.jacfwd(f)(z), jax.jacfwd(jax.jacfwd(f))(z)


@jax.jit
def _both(z):
    jet = pushjax.friction_jet(SYSTEM, z[0], z[1], z[2])
    return (jet.value, jet.jacobian, jet.hessian), _reference(z)


# (v_T, v_n, ω): near field, far field, pure translation, both sides of the switch.
_SPEED = 5.0
_OMEGA_SWITCH = _SPEED / (FAR_FIELD_RATIO * RADIUS)
POINTS = [
    (0.1, 5.0, 0.3),
    (0.2, -3.0, 2.0),
    (-1.0, 4.0, -0.8),
    (0.1, 5.0, 1e-3),
    (1.0, 5.0, 0.0),
    (0.0, _SPEED, 1.001 * _OMEGA_SWITCH),
    (0.0, _SPEED, 0.999 * _OMEGA_SWITCH),
    (3.0, 0.5, 0.05),
]


def _far_reference(z):
    """Nested autodiff of `support_friction`'s far-field expansion itself, in the
    contact frame (as `contact_friction`): the accurate reference just inside the
    switch (the centre at 0.999 of the switch radius, where `support_friction` takes
    the closed form), where the expansion still converges (|P| = 0.1001, error
    ~1e-12) while the closed form's second derivatives lose digits to cancellation
    (H + c·G). Measured against this expansion in ∂²τ/∂ω² ≈ -11.29: nested autodiff of
    `support_friction` 8e-9 off, the jet 1.7e-8 (their difference, 2.5e-8, is at the
    tolerance below)."""
    t_b, n_b = SYSTEM.edge_tangent, SYSTEM.edge_normal
    scale = -SYSTEM.support_mu * SYSTEM.gravity / SYSTEM.polygon.area

    def f(z):
        lin, ang = _integrals_far_field(SYSTEM.polygon, -z[0] * t_b + z[1] * n_b, z[2])
        force = scale * lin
        return jnp.stack([-jnp.dot(force, t_b), jnp.dot(force, n_b), scale * ang])

    return f(z), jax.jacfwd(f)(z), jax.jacfwd(jax.jacfwd(f))(z)


@pytest.mark.parametrize("z", POINTS)
def test_jet_matches_nested_autodiff(z):
    got, ref = _both(jnp.array(z))
    if z == POINTS[5]:  # just inside the switch: the closed form's Hessian is the worse
        ref = jax.jit(_far_reference)(jnp.array(z))
    # The near-field closed form in c = Jv/ω loses digits by cancellation, more for each
    # derivative: up to 1.5e-13 (Jacobian) and 5e-12 (Hessian) relative at these points.
    for g, r, tol in zip(got, ref, (1e-13, 1e-11, 1e-9), strict=True):
        g, r = np.asarray(g), np.asarray(r)
        assert np.all(np.isfinite(g))
        np.testing.assert_allclose(g, r, rtol=tol, atol=tol * (1.0 + np.max(np.abs(r))))


def test_jet_at_rest_is_zero():
    got, ref = _both(jnp.zeros(3))
    for g, r in zip(got, ref, strict=True):
        assert np.all(np.asarray(g) == 0.0)
        assert np.all(np.asarray(r) == 0.0)


def test_hessian_is_symmetric():
    # Friction is the gradient of the dissipation ∫|v_q| dA, so its derivatives are
    # fully symmetric (in body coordinates; the contact-frame map is linear).
    got, _ = _both(jnp.array([0.3, 4.0, 0.02]))  # far field
    h = np.asarray(got[2])
    # The far field's chain rule builds each index pair its own way: symmetric to
    # round-off, well inside the 1e-9 the Hessian is checked to.
    np.testing.assert_allclose(h, np.transpose(h, (0, 2, 1)), atol=1e-9)


# Body-frame (v_x, v_y, ω) in the far field: ω = 0, both signs, up to the switch.
FAR_POINTS = [
    (0.3, 5.0, 0.0),
    (-3.0, 1.0, -0.04),
    (2.0, -2.0, 0.999 * math.hypot(2.0, -2.0) / (FAR_FIELD_RATIO * RADIUS)),
    (0.0, -4.0, -0.999 * 4.0 / (FAR_FIELD_RATIO * RADIUS)),
]


@pytest.mark.parametrize("y", FAR_POINTS)
def test_far_jet_matches_a_dense_quadrature_of_the_dissipation(y):
    """The expansion's value, Jacobian and Hessian against a 40×40-point fan Gauss rule
    per edge, differentiated node by node (`_node_jet`: the derivatives of |v_q|), up
    to the switch, where the expansion converges slowest."""
    from pushjax._model._friction_jet import _far_jet, _node_jet
    from tests.test_friction import _fan_gauss

    poly = SYSTEM.polygon
    nodes, weights = (jnp.asarray(a) for a in _fan_gauss(poly.ccw_vertices, np.zeros(2), 40))
    v, w = jnp.array(y[:2]), jnp.asarray(y[2])
    got = _far_jet(poly, v, w)
    ref = _node_jet(nodes, weights, v, w)
    # The expansion is truncated at P^12 (|P| < 1/10 in the far field): the value to
    # ~1e-14, but each derivative of the series loses a factor of about k: at the
    # switch, 6e-14 (Jacobian) and 2.7e-11 (Hessian) of the scale; the rule is
    # converged (60×60 points give the same digits).
    for g, r, tol in zip(got, ref, (1e-13, 1e-12, 1e-10), strict=True):
        g, r = np.asarray(g), np.asarray(r)
        assert np.all(np.isfinite(g))
        np.testing.assert_allclose(g, r, rtol=0, atol=tol * np.max(np.abs(r)))


@pytest.mark.parametrize("x", [(math.pi / 2, 0.4, 0.3, -0.2), (math.pi / 2 + 0.3, -1.1, 1e-3, 0.8)])
def test_jet_as_friction_argument_reproduces_the_field(x):
    """At its centre, the quadratic model gives the plant's own vector field, and its
    first and second derivatives there (the exact field's by nested `jax.jacfwd`
    through `support_friction`), in the near field and the far field."""
    x = jnp.array(x)
    v_F, a_F = jnp.array([0.0, 5.0]), jnp.array([0.0, 10.0])
    fin = pushjax.finger_in_contact_frame(SYSTEM, x[0], v_F, a_F)
    jet = pushjax.friction_jet(SYSTEM, x[3], fin.v_Fn - x[1] * x[2], x[2])

    def exact(y):
        return pushjax.frictionless_vector_field(SYSTEM, y, v_F, a_F)[0]

    def model(y):
        return pushjax.frictionless_vector_field(SYSTEM, y, v_F, a_F, friction=jet)[0]

    def first_order(y):  # the jet without its Hessian: the check must see it
        linear = jet._replace(hessian=jnp.zeros_like(jet.hessian))
        return pushjax.frictionless_vector_field(SYSTEM, y, v_F, a_F, friction=linear)[0]

    @jax.jit
    def derivatives(y):
        pairs = [(g(y), h(y)) for g, h in _up_to_second(exact, model)]
        return pairs, jax.jacfwd(jax.jacfwd(first_order))(y)

    pairs, hessian_without = derivatives(x)
    # The same tolerances as the jet against nested autodiff (`test_jet_matches_nested_
    # autodiff`): the field is the jet through smooth, O(1) maps of the state.
    for (e, m), tol in zip(pairs, (1e-13, 1e-11, 1e-9), strict=True):
        e, m = np.asarray(e), np.asarray(m)
        assert np.all(np.isfinite(m))
        np.testing.assert_allclose(m, e, rtol=tol, atol=tol * (1.0 + np.max(np.abs(e))))
    # Friction's second derivatives are a visible part of the field's (else the check
    # above would pass with any jet Hessian).
    exact_hessian = np.asarray(pairs[2][0])
    assert np.max(np.abs(np.asarray(hessian_without) - exact_hessian)) > 1e-3 * np.max(
        np.abs(exact_hessian)
    )


def _up_to_second(exact, model):
    """`(exact, model)` pairs of the functions, their Jacobians and their Hessians."""
    return [
        (exact, model),
        (jax.jacfwd(exact), jax.jacfwd(model)),
        (jax.jacfwd(jax.jacfwd(exact)), jax.jacfwd(jax.jacfwd(model))),
    ]


def _body_reference(v, w):
    """Value, Jacobian, Hessian of `support_friction` in `y = (v, ω)`, nested autodiff."""

    def f(y):
        force, torque = pushjax.support_friction(SYSTEM.polygon, y[:2], y[2], SYSTEM.support_mu)
        return jnp.concatenate([force, torque[None]])

    y = jnp.concatenate([jnp.asarray(v, float), jnp.asarray(w, float)[None]])
    return f(y), jax.jacfwd(f)(y), jax.jacfwd(jax.jacfwd(f))(y)


def _centre_velocity(c):
    """`(v, ω)` with instantaneous centre `c = Jv/ω` (ω = 1)."""
    return jnp.array([c[1], -c[0]]), jnp.asarray(1.0)


@pytest.mark.parametrize("edge", [0, 3, 5])
def test_closed_jet_on_an_edge_line_is_the_limit_from_both_sides(edge):
    """With the instantaneous centre on the line of an edge, outside the edge (h = 0),
    G's derivatives are smooth, but the closed form's asinh(τ/|h|) is not defined:
    the jet takes the log form (`_edge_log`). Its Hessian there must equal the mean of
    nested autodiff 1e-6 cm to either side of the line, where the closed form is
    exact (the autodiff of the closed form drops those terms at h = 0 itself)."""
    poly = SYSTEM.polygon
    a = np.asarray(poly.ccw_vertices[edge])
    b = np.asarray(poly.ccw_vertices[(edge + 1) % 7])
    t = (b - a) / np.linalg.norm(b - a)
    normal = np.array([t[1], -t[0]])
    centre = b + 2.0 * (b - a)  # on the line, beyond the edge's end
    got = pushjax.support_friction_jet(poly, *_centre_velocity(centre), SYSTEM.support_mu)
    sides = [_body_reference(*_centre_velocity(centre + d * normal)) for d in (1e-6, -1e-6)]
    for k, tol in zip(range(3), (1e-12, 1e-9, 1e-6), strict=True):
        g = np.asarray(got[k])
        ref = 0.5 * (np.asarray(sides[0][k]) + np.asarray(sides[1][k]))
        assert np.all(np.isfinite(g))
        np.testing.assert_allclose(g, ref, rtol=0, atol=tol * np.max(np.abs(ref)))


@pytest.mark.parametrize("where", ["vertex", "edge"])
def test_closed_jet_on_the_boundary_is_finite_with_finite_derivatives(where):
    """With the centre on the polygon's boundary the second derivatives of G are
    infinite (a log singularity); the jet stays finite there, its value and Jacobian
    equal nested autodiff of the closed form, and its own derivatives are finite."""
    poly = SYSTEM.polygon
    a, b = np.asarray(poly.ccw_vertices[0]), np.asarray(poly.ccw_vertices[1])
    centre = a if where == "vertex" else 0.5 * (a + b)
    v, w = _centre_velocity(centre)
    got = pushjax.support_friction_jet(poly, v, w, SYSTEM.support_mu)
    ref = _body_reference(v, w)
    for k in range(3):
        assert np.all(np.isfinite(np.asarray(got[k])))
    for k, tol in zip(range(2), (1e-12, 1e-9), strict=True):
        r = np.asarray(ref[k])
        np.testing.assert_allclose(np.asarray(got[k]), r, rtol=0, atol=tol * np.max(np.abs(r)))
    d = jax.jacfwd(lambda v: pushjax.support_friction_jet(poly, v, w, SYSTEM.support_mu))(v)
    assert all(np.all(np.isfinite(np.asarray(x))) for x in d)
