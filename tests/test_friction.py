r"""Support friction against independent quadratures of its definition.

The definition (docs/model.md, the paper's Γ), per unit mass, with q relative to the centroid:

    F = -(μ g / A) ∫_B v̂_q dA,   τ = -(μ g / A) ∫_B q × v̂_q dA,   v_q = v + ω J q.

References, chosen per regime because each is accurate only in its own:

- `_ref_near` (instantaneous centre c = J v / ω near or inside the polygon): a fan of
  signed triangles (c, V_k, V_k+1). In polar coordinates about c the integrand depends
  on the direction only, so the radial integral is done by hand (a collapsed / Duffy
  map) and the angular one by adaptive `scipy.integrate.quad`, with the angle
  parametrised by the position along the edge's line (bounded integrands, even for the
  sliver triangles of a c near an edge). This cancels like (|c|/R)² for far c, so it
  is used for |c| < 3R only.
- `_ref_smooth` (c at least 3R away, or ω = 0): a 48×48 product Gauss rule on a fan of
  positive triangles from an interior (kernel) point, in NumPy. The integrand is
  analytic on the polygon there.
- The translation limit ω = 0 exactly: ∫ v̂ dA = A v/|v| and zero torque.
- For |c| ≫ R, the expansion of the torque in ε = ω/|v|: first order
  τ ≈ -(μ g/A) ε ∫ (q·v̂)² dA (docs/model.md's formula; the projection on v̂, not on v̂⊥, is
  checked below), plus the second-order third-moment term.

Errors are relative to the reference, with a floor of 1e-3 of the natural scale (μ g for
the force, μ g R for the torque, R the circumradius) where the reference is near zero.
"""

import warnings
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import star_polygons
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate

import pushjax
from pushjax._model._friction import FAR_FIELD_RATIO

MU, GRAVITY = 0.3, 981.0

# A non-symmetric heptagon, star-shaped about STAR_CENTRE, and an L-shape (non-convex;
# its corner square is its kernel).
_ANGLES = np.linspace(0, 2 * np.pi, 8)[:-1] + 0.3
_RADII = np.array([3.0, 4.0, 3.5, 5.0, 4.0, 3.0, 4.5])
STAR_CENTRE = np.array([1.0, -2.0])
HEPTAGON = STAR_CENTRE + _RADII[:, None] * np.stack([np.cos(_ANGLES), np.sin(_ANGLES)], -1)
L_SHAPE = np.array([[0, 0], [4, 0], [4, 1], [1, 1], [1, 4], [0, 4]], dtype=float)
L_KERNEL = np.array([0.5, 0.5])


def _rot90(v):
    return np.array([-v[1], v[0]])


def _ccw(vertices):
    """The vertices in counter-clockwise order (the signed fans below need it)."""
    v = np.asarray(vertices, dtype=float)
    signed = np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1])
    return v if signed > 0 else v[::-1]


# --- References ---------------------------------------------------------------------


def _ref_near(vertices, c, sign):
    """`(∫v̂ dA, ∫q×v̂ dA)` for the rotation `v_q = ω J (q - c)`, `sign = sign(ω)`.

    Signed triangle (c, a, b) for each ccw edge, in polar coordinates about c,
    `q = c + r ê(θ)`: `v̂ = sign J ê` and `q × v̂ = sign (c·ê + r)`, and the radial
    integrals are exact, `∫ v̂ = sign J ∫ ê R²/2 dθ`, `∫ q×v̂ = sign ∫ (c·ê R²/2 + R³/3) dθ`,
    with `R(θ)` the distance to the edge's line. The angle is parametrised by the
    position τ along the line (foot of the perpendicular at τ = 0, signed distance h):
    `R² = h² + τ²`, `dθ = h dτ / R²`. So `∫ ê R²/2 dθ = (h/2) ∫ ê dτ` and
    `∫ R³/3 dθ = (h/3) ∫ R dτ`: bounded integrands, even for slivers (c near the line),
    integrated by adaptive `scipy.integrate.quad` with a break point at the foot.
    """
    vertices = _ccw(vertices)
    n = len(vertices)
    g, moment = np.zeros(2), 0.0
    for k in range(n):
        a, b = vertices[k] - c, vertices[(k + 1) % n] - c
        length = np.linalg.norm(b - a)
        t = (b - a) / length
        h = (a[0] * b[1] - a[1] * b[0]) / length  # signed: > 0 for a ccw triangle
        if h == 0.0:  # c on the edge's line: a triangle of zero area
            continue
        foot = a - (a @ t) * t
        tau_a, tau_b = a @ t, b @ t
        points = [0.0] if tau_a < 0.0 < tau_b else None
        kw = {"epsabs": 1e-15 * length**2, "epsrel": 1e-13, "limit": 200, "points": points}

        def e_hat(tau, i, foot=foot, t=t, h=h):
            return (foot[i] + tau * t[i]) / np.hypot(h, tau)

        with warnings.catch_warnings():
            # quad reports round-off when it reaches ~1e-15, below what is asserted.
            warnings.simplefilter("ignore", integrate.IntegrationWarning)
            gx = integrate.quad(lambda tau: e_hat(tau, 0), tau_a, tau_b, **kw)[0]
            gy = integrate.quad(lambda tau: e_hat(tau, 1), tau_a, tau_b, **kw)[0]
            r_int = integrate.quad(lambda tau, h=h: np.hypot(h, tau), tau_a, tau_b, **kw)[0]
        gk = 0.5 * h * np.array([gx, gy])
        g += gk
        moment += c @ gk + h * r_int / 3
    return sign * _rot90(g), sign * moment


def _fan_gauss(vertices, apex, order):
    """Nodes and signed weights of a collapsed product Gauss rule on the fan from `apex`."""
    vertices = _ccw(vertices)
    x, w = np.polynomial.legendre.leggauss(order)
    x, w = 0.5 * (x + 1), 0.5 * w
    xx, yy = np.meshgrid(x, x, indexing="ij")
    ww = np.outer(w, w) * xx
    nodes, weights = [], []
    for k in range(len(vertices)):
        a, b = vertices[k] - apex, vertices[(k + 1) % len(vertices)] - apex
        q = apex + xx[..., None] * ((1 - yy)[..., None] * a + yy[..., None] * b)
        nodes.append(q.reshape(-1, 2))
        weights.append((ww * (a[0] * b[1] - a[1] * b[0])).ravel())
    return np.concatenate(nodes), np.concatenate(weights)


def _ref_smooth(vertices, apex, v, omega, order=48):
    """`(∫v̂ dA, ∫q×v̂ dA)` by the product Gauss rule; `v_q` must not vanish on B."""
    q, w = _fan_gauss(vertices, apex, order)
    vq = v[None, :] + omega * np.stack([-q[:, 1], q[:, 0]], axis=-1)
    vhat = vq / np.linalg.norm(vq, axis=1, keepdims=True)
    return w @ vhat, w @ (q[:, 0] * vhat[:, 1] - q[:, 1] * vhat[:, 0])


def _second_moment(vertices):
    """`∫ q qᵀ dA` (q relative to the centroid) by the edge-midpoint rule on a fan."""
    v = _ccw(vertices)
    m = np.zeros((2, 2))
    for k in range(1, len(v) - 1):
        p = np.array([v[0], v[k], v[k + 1]])
        e1, e2 = p[1] - p[0], p[2] - p[0]
        a = 0.5 * (e1[0] * e2[1] - e1[1] * e2[0])
        mids = (p + np.roll(p, -1, axis=0)) / 2
        m += a / 3 * mids.T @ mids
    return m


def _far_torque_series(vertices, apex, v, omega):
    """`∫ q×v̂ dA` to second order in `ε = ω/|v|` (q relative to the centroid).

    With `e = v̂`, `α = q×e`: `|e + εJq|⁻¹ = 1 - εα + ε²(3α²/2 - |q|²/2) + O(ε³)`, so
    `q×v̂_q = α + ε(q·e)² - (3/2)ε² α (q·e)² + O(ε³)`; the moments are polynomials,
    integrated exactly by the Gauss rule (∫α dA = 0 about the centroid).
    """
    q, w = _fan_gauss(vertices, apex, 8)
    e = v / np.linalg.norm(v)
    eps = omega / np.linalg.norm(v)
    along = q @ e
    alpha = q[:, 0] * e[1] - q[:, 1] * e[0]
    return eps * (w @ along**2) - 1.5 * eps**2 * (w @ (alpha * along**2))


def _body(vertices, apex):
    poly = pushjax.Polygon(vertices)
    origin = np.asarray(poly.origin)
    return poly, np.asarray(vertices) - origin, np.asarray(apex) - origin


_support_friction = jax.jit(pushjax.support_friction)  # one compile per vertex count


def _friction(poly, v, omega):
    force, torque = _support_friction(poly, jnp.asarray(v), omega, MU, GRAVITY)
    return np.asarray(force), float(torque)


def _assert_matches(poly, v, omega, lin_ref, ang_ref, rtol=1e-9):
    """Compare pushjax with a reference `(∫v̂, ∫q×v̂)`; return the relative errors."""
    scale = -MU * GRAVITY / float(poly.area)
    force, torque = _friction(poly, v, omega)
    radius = float(poly.circumradius)
    f_ref, t_ref = scale * np.asarray(lin_ref), scale * ang_ref
    err_f = np.linalg.norm(force - f_ref) / max(np.linalg.norm(f_ref), 1e-3 * MU * GRAVITY)
    err_t = abs(torque - t_ref) / max(abs(t_ref), 1e-3 * MU * GRAVITY * radius)
    assert err_f <= rtol, (err_f, force, f_ref)
    assert err_t <= rtol, (err_t, torque, t_ref)
    return err_f, err_t


def test_references_agree():
    """The two quadratures agree where both are accurate (guards the references)."""
    poly, vb, apex = _body(HEPTAGON, STAR_CENTRE)
    radius, area = float(poly.circumradius), float(poly.area)
    for c in (2.0 * radius * np.array([0.6, 0.8]), 3.0 * radius * np.array([-1.0, 0.0])):
        omega = -1.3
        lin_n, ang_n = _ref_near(vb, c, np.sign(omega))
        lin_s, ang_s = _ref_smooth(vb, apex, -omega * _rot90(c), omega)
        np.testing.assert_allclose(lin_n, lin_s, rtol=0, atol=1e-13 * area)
        np.testing.assert_allclose(ang_n, ang_s, rtol=0, atol=1e-13 * area * radius)
    # The Gauss rule integrates the constant v̂ of a translation exactly.
    lin, ang = _ref_smooth(vb, apex, np.array([0.6, -0.8]), 0.0)
    np.testing.assert_allclose(lin, area * np.array([0.6, -0.8]), rtol=1e-14)
    assert abs(ang) < 1e-13 * area * radius


# --- Closed form on random polygons -------------------------------------------------


@settings(max_examples=25, deadline=None)
@given(
    star_polygons(),
    st.integers(0, 100),
    st.floats(0.0, 1.0),
    st.floats(0.0, 1.0),
    st.floats(0.1, 5.0),
    st.booleans(),
)
def test_closed_form_centre_inside(case, k, x, y, omega, negative):
    """c inside the polygon: a random point of a random triangle of the star fan."""
    v, centre, poly = case
    n = len(v)
    a, b = v[k % n], v[(k + 1) % n]
    if x + y > 1:
        x, y = 1 - x, 1 - y
    c_world = centre + x * (a - centre) + y * (b - centre)
    c = c_world - np.asarray(poly.origin)
    omega = -omega if negative else omega
    vel = -omega * _rot90(c)  # so that J v / ω = c
    lin, ang = _ref_near(v - np.asarray(poly.origin), c, np.sign(omega))
    _assert_matches(poly, vel, omega, lin, ang)


@settings(max_examples=25, deadline=None)
@given(star_polygons(), st.floats(0, 2 * np.pi), st.floats(0.0, 2.5), st.floats(-4.0, 4.0))
def test_closed_form_centre_anywhere_near(case, direction, distance, omega):
    """c anywhere within 2.5 circumradii: inside, across the boundary, outside."""
    v, _, poly = case
    if abs(omega) < 1e-3:
        omega = 1.0
    radius = float(poly.circumradius)
    c = distance * radius * np.array([np.cos(direction), np.sin(direction)])
    lin, ang = _ref_near(v - np.asarray(poly.origin), c, np.sign(omega))
    _assert_matches(poly, -omega * _rot90(c), omega, lin, ang)


@settings(max_examples=25, deadline=None)
@given(star_polygons(), st.floats(0, 2 * np.pi), st.floats(np.log(3.0), np.log(1e4)))
def test_far_centre_against_smooth_quadrature(case, direction, log_distance):
    """3R ≤ |c| ≤ 1e4 R: both sides of the far-field switch at 10R."""
    v, centre, poly = case
    radius = float(poly.circumradius)
    c = np.exp(log_distance) * radius * np.array([np.cos(direction), np.sin(direction)])
    omega = 0.7
    vel = -omega * _rot90(c)
    origin = np.asarray(poly.origin)
    lin, ang = _ref_smooth(v - origin, centre - origin, vel, omega)
    _assert_matches(poly, vel, omega, lin, ang)


@settings(max_examples=25, deadline=None)
@given(star_polygons(), st.floats(0, 2 * np.pi), st.floats(1e-3, 10.0))
def test_translation_limit(case, direction, speed):
    """ω = 0 exactly: ∫v̂ dA = A v/|v| (so F = -μ g v̂) and zero torque."""
    _, _, poly = case
    vhat = np.array([np.cos(direction), np.sin(direction)])
    force, torque = _friction(poly, speed * vhat, 0.0)
    np.testing.assert_allclose(force, -MU * GRAVITY * vhat, rtol=0, atol=1e-13 * MU * GRAVITY)
    assert abs(torque) <= 1e-13 * MU * GRAVITY * float(poly.circumradius)


# --- Regimes of the instantaneous centre, one polygon at a time -------------------------


def _centres(vb, radius):
    """Named instantaneous centres (body frame) for a polygon with body vertices `vb`."""
    mid = 0.5 * (vb[2] + vb[3])
    outward = -_rot90(vb[3] - vb[2]) / np.linalg.norm(vb[3] - vb[2])  # for ccw vertices
    u = np.array([0.6, -0.8])
    return {
        "centroid": np.zeros(2),
        "0.3 V1 + 0.2 V4": 0.3 * vb[1] + 0.2 * vb[4],
        "edge midpoint": mid,
        "edge, generic point": vb[2] + 0.2371 * (vb[3] - vb[2]),
        "vertex": vb[2],
        "edge line, outside": vb[2] + 1.5 * (vb[2] - vb[3]),
        "just outside (1e-9 R)": mid + 1e-9 * radius * outward,
        "just inside (1e-9 R)": mid - 1e-9 * radius * outward,
        "outside (1.01 vertex)": 1.01 * vb[4],
        "2.5 R": 2.5 * radius * u,
        "9.99 R": 9.99 * radius * u,
        "switch, near side": FAR_FIELD_RATIO * radius * u * (1 - 1e-12),
        "switch, far side": FAR_FIELD_RATIO * radius * u * (1 + 1e-12),
        "10.01 R": 10.01 * radius * u,
        "100 R": 100 * radius * u,
        "1e4 R": 1e4 * radius * u,
    }


CENTRE_NAMES = list(_centres(HEPTAGON, 1.0))


@pytest.mark.parametrize("shape", ["heptagon", "heptagon cw", "L-shape"])
@pytest.mark.parametrize("name", CENTRE_NAMES)
def test_instantaneous_centre_regimes(shape, name):
    verts, apex = {"heptagon": (HEPTAGON, STAR_CENTRE), "L-shape": (L_SHAPE, L_KERNEL)}.get(
        shape, (HEPTAGON[::-1], STAR_CENTRE)
    )
    poly, vb, apex_b = _body(verts, apex)
    ccw = vb if float(poly.orientation) > 0 else vb[::-1]
    radius = float(poly.circumradius)
    c = _centres(ccw, radius)[name]
    for omega in (2.0, -0.5):
        vel = -omega * _rot90(c)
        if np.linalg.norm(c) < 3 * radius:
            lin, ang = _ref_near(vb, c, np.sign(omega))
        else:
            lin, ang = _ref_smooth(vb, apex_b, vel, omega)
        _assert_matches(poly, vel, omega, lin, ang)


@pytest.mark.parametrize("distance", [1e6, 1e8, 1e12])
def test_very_far_centre_torque_series(distance):
    """|c| ≫ R: τ from its expansion in ω/|v| (relative error O(R/|c|)² from the
    truncation), and F → -μ g v̂.

    The torque is ~R/|c| of its scale μ g R, and pushjax computes it as Σ w q×v̂ with
    Σ w q = 0 only to round-off: its error is ~1e-16 μ g R absolute, so relative to τ
    itself it grows like 1e-16 |c|/R. Hence the absolute floor.
    """
    poly, vb, apex = _body(HEPTAGON, STAR_CENTRE)
    radius, area = float(poly.circumradius), float(poly.area)
    vhat = np.array([0.28, -0.96])
    speed = 3.0
    for omega in (speed / (distance * radius), -speed / (distance * radius)):
        force, torque = _friction(poly, speed * vhat, omega)
        expected = -(MU * GRAVITY / area) * _far_torque_series(vb, apex, speed * vhat, omega)
        np.testing.assert_allclose(torque, expected, rtol=1e-9, atol=1e-15 * MU * GRAVITY * radius)
        # The first-order term alone, with the midpoint-rule second moment.
        first = -(MU * GRAVITY / area) * (omega / speed) * vhat @ _second_moment(vb) @ vhat
        np.testing.assert_allclose(
            torque, first, rtol=2 * radius / distance, atol=1e-15 * MU * GRAVITY * radius
        )
        np.testing.assert_allclose(
            force, -MU * GRAVITY * vhat, rtol=0, atol=10 * MU * GRAVITY / distance
        )


def test_at_rest_is_zero():
    """v = 0, ω = 0: Coulomb friction is set-valued; pushjax returns exactly zero."""
    poly = pushjax.Polygon(HEPTAGON)
    force, torque = _friction(poly, np.zeros(2), 0.0)
    assert np.all(force == 0.0) and torque == 0.0


def test_pure_rotation_about_centroid():
    """v = 0, ω ≠ 0 (c at the centroid): compare with the fan quadrature."""
    poly, vb, _ = _body(HEPTAGON, STAR_CENTRE)
    lin, ang = _ref_near(vb, np.zeros(2), 1.0)
    _assert_matches(poly, np.zeros(2), 3.0, lin, ang)


def test_linear_in_mu_and_gravity():
    poly = pushjax.Polygon(HEPTAGON)
    v = jnp.array([0.4, -1.1])
    f1, t1 = _support_friction(poly, v, 0.8, 0.3, 981.0)
    f2, t2 = _support_friction(poly, v, 0.8, 0.6, 100.0)
    np.testing.assert_allclose(f2, f1 * (0.6 * 100.0) / (0.3 * 981.0), rtol=1e-14)
    np.testing.assert_allclose(t2, t1 * (0.6 * 100.0) / (0.3 * 981.0), rtol=1e-14)
    f0, t0 = _support_friction(poly, v, 0.8, 0.0)
    assert np.all(f0 == 0.0) and t0 == 0.0


# --- Gradients ----------------------------------------------------------------------


class _Derivatives(NamedTuple):
    """Jitted `x = (v_x, v_y, ω) ↦ (F_x, F_y, τ)` and its derivatives, for one polygon."""

    f: Callable
    jacfwd: Callable
    grads: Callable  # rows: jax.grad (reverse mode) of each output


def _derivatives(poly):
    def f(x):
        force, torque = pushjax.support_friction(poly, x[:2], x[2], MU, GRAVITY)
        return jnp.concatenate([force, torque[None]])

    def grads(x):
        return jnp.stack([jax.grad(lambda z, i=i: f(z)[i])(x) for i in range(3)])

    return _Derivatives(*(jax.jit(g) for g in (f, jax.jacfwd(f), grads)))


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


def _gradient_cases():
    poly = pushjax.Polygon(HEPTAGON)
    radius = float(poly.circumradius)
    u = np.array([0.6, 0.8])
    k = FAR_FIELD_RATIO
    cases = {
        "c inside": (0.3 * np.asarray(poly.vertices)[1], 1.7),
        "c outside, 2R": (2 * radius * u, -0.9),
        "c at 0.99 K R": (0.99 * k * radius * u, 0.7),
        "c at 1.01 K R": (1.01 * k * radius * u, 0.7),
        "c at 100 K R": (100 * k * radius * u, -0.7),
    }
    return {name: np.concatenate([-w * _rot90(c), [w]]) for name, (c, w) in cases.items()}


@pytest.fixture(scope="module")
def heptagon_friction():
    poly = pushjax.Polygon(HEPTAGON)
    return poly, _derivatives(poly)


def _check_jacobians(d, x, rtol, radius):
    """jacfwd and grad agree, and match FD with steps ~1e-4 of the velocity scale.

    FD steps: 1e-4 (|v| + |ω| R) for v and that over R for ω, so that |c| changes by
    ~1e-3 relative and the differences stay on one side of the far-field switch (or,
    at ω = 0, stay at |c| ≥ 1e4 R).
    """
    x = np.asarray(x, dtype=float)
    jf = np.asarray(d.jacfwd(jnp.asarray(x)))
    gr = np.asarray(d.grads(jnp.asarray(x)))
    assert np.all(np.isfinite(jf)) and np.all(np.isfinite(gr))
    speed = np.linalg.norm(x[:2]) + abs(x[2]) * radius
    steps = 1e-4 * speed * np.array([1.0, 1.0, 1 / radius])
    jd = _central_difference(d.f, x, steps)
    np.testing.assert_allclose(jf, jd, rtol=rtol, atol=rtol * np.abs(jd).max())
    # Forward and reverse mode round differently (the closed form cancels near the
    # switch, to ~3e-11 relative in the derivative).
    np.testing.assert_allclose(gr, jf, rtol=1e-9, atol=1e-10 * np.abs(jf).max())
    return jf, jd


@pytest.mark.parametrize("name", list(_gradient_cases()))
def test_gradients_match_finite_differences(heptagon_friction, name):
    poly, d = heptagon_friction
    _check_jacobians(d, _gradient_cases()[name], rtol=1e-7, radius=float(poly.circumradius))


def test_gradients_exactly_at_far_field_switch(heptagon_friction):
    """|c| = K R exactly (closed form still used): FD straddles the switch."""
    poly, d = heptagon_friction
    radius = float(poly.circumradius)
    omega = 1.0
    x = np.array([FAR_FIELD_RATIO * radius * omega, 0.0, omega])
    assert np.sum(x[:2] ** 2) == (FAR_FIELD_RATIO * radius * omega) ** 2
    jf, _ = _check_jacobians(d, x, rtol=1e-7, radius=radius)
    # The derivative is continuous across the switch: compare with the far branch.
    x_far = x * np.array([1 + 1e-12, 1.0, 1.0])
    j_far = np.asarray(d.jacfwd(jnp.asarray(x_far)))
    np.testing.assert_allclose(jf, j_far, rtol=1e-9, atol=1e-9 * np.abs(jf).max())


def test_gradients_exactly_at_zero_omega(heptagon_friction):
    """ω = 0: dF/dv = -μ g (I - v̂v̂ᵀ)/|v|, dF/dω = 0, dτ/dv = 0 and
    dτ/dω = -(μ g/A)(1/|v|) ∫ (q·v̂)² dA (derivation: v̂_q ≈ v̂ + (ω/|v|)(I - v̂v̂ᵀ) J q,
    and q × (I - v̂v̂ᵀ) J q = |q|² - (q×v̂)² = (q·v̂)²)."""
    poly, d = heptagon_friction
    area = float(poly.area)
    vel = np.array([1.2, -0.5])
    speed = np.linalg.norm(vel)
    vhat = vel / speed
    x = np.concatenate([vel, [0.0]])
    jf, _ = _check_jacobians(d, x, rtol=1e-7, radius=float(poly.circumradius))
    second = _second_moment(np.asarray(poly.vertices))
    expected = np.zeros((3, 3))
    expected[:2, :2] = -MU * GRAVITY * (np.eye(2) - np.outer(vhat, vhat)) / speed
    expected[2, 2] = -(MU * GRAVITY / area) * vhat @ second @ vhat / speed
    np.testing.assert_allclose(jf, expected, rtol=0, atol=1e-12 * np.abs(expected).max())


def test_small_omega_torque_slope_uses_velocity_projection():
    """docs/model.md's slope uses (q·v̂)², not (q·v̂⊥)²: distinguishable on a 4×1 rectangle."""
    a, b = 4.0, 1.0
    d = _derivatives(pushjax.Polygon([[0, 0], [a, 0], [a, b], [0, b]]))
    speed = 2.0  # v̂ along the long side

    def torque(w):
        return float(d.f(jnp.array([speed, 0.0, w]))[2])

    h = 1e-3  # |c| = speed / h = 2000: far field on both sides
    d1, d2 = ((torque(s) - torque(-s)) / (2 * s) for s in (h, h / 2))
    slope_fd = (4 * d2 - d1) / 3
    slope_ad = float(d.jacfwd(jnp.array([speed, 0.0, 0.0]))[2, 2])
    along = -(MU * GRAVITY / (a * b)) * (a**3 * b / 12) / speed  # ∫ (q·v̂)² = a³b/12
    across = -(MU * GRAVITY / (a * b)) * (a * b**3 / 12) / speed
    np.testing.assert_allclose(slope_fd, along, rtol=1e-9)
    np.testing.assert_allclose(slope_ad, along, rtol=1e-12)
    assert abs(slope_ad - across) > 0.5 * abs(along)


def test_gradients_at_rest_are_finite_and_zero(heptagon_friction):
    """At rest the value is zero by convention and so are its derivatives (finite, no NaN)."""
    _, d = heptagon_friction
    x = jnp.zeros(3)
    assert np.all(np.asarray(d.f(x)) == 0.0)
    for jac in (d.jacfwd, d.grads):
        assert np.all(np.asarray(jac(x)) == 0.0)


@pytest.mark.parametrize("where", ["edge midpoint", "vertex", "edge line, outside"])
def test_gradients_with_centre_on_an_edge_line(heptagon_friction, where):
    """G and H are C¹ in c (the derivative kernel ~ 1/|q - c| is integrable), so FD
    must agree with autodiff even with c on the boundary (to ~h log h)."""
    poly, d = heptagon_friction
    c = _centres(np.asarray(poly.ccw_vertices), float(poly.circumradius))[where]
    omega = 0.7
    x = np.concatenate([-omega * _rot90(c), [omega]])
    jf = np.asarray(d.jacfwd(jnp.asarray(x)))
    assert np.all(np.isfinite(jf))
    jd = _central_difference(d.f, x, 1e-7 * np.array([1.0, 1.0, 0.2]))
    np.testing.assert_allclose(jf, jd, rtol=1e-4, atol=1e-4 * np.abs(jd).max())


# --- Batching -----------------------------------------------------------------------


def test_vmap_and_jit_equal_a_loop(heptagon_friction):
    poly, _ = heptagon_friction
    radius = float(poly.circumradius)
    rng = np.random.default_rng(0)
    vel = rng.normal(size=(12, 2)) * 3.0
    omega = rng.normal(size=12)
    # Regimes: at rest, ω = 0, pure rotation, exactly at the switch, far.
    vel[0], omega[0] = 0.0, 0.0
    omega[1] = 0.0
    vel[2] = 0.0
    vel[3], omega[3] = [FAR_FIELD_RATIO * radius, 0.0], 1.0
    omega[4] = 1e-6

    def one(v, w):
        return pushjax.support_friction(poly, v, w, MU, GRAVITY)

    batched = jax.jit(jax.vmap(one))(jnp.asarray(vel), jnp.asarray(omega))
    # A loop of single-sample calls (jitted once, to keep the suite fast); batched and
    # single programs may fuse and round differently.
    for i in range(len(omega)):
        force, torque = _friction(poly, vel[i], omega[i])
        np.testing.assert_allclose(batched[0][i], force, rtol=1e-13, atol=1e-13 * MU * GRAVITY)
        np.testing.assert_allclose(
            batched[1][i], torque, rtol=1e-13, atol=1e-13 * MU * GRAVITY * radius
        )
    # A batch of Jacobians is finite everywhere, at rest and ω = 0 included.
    jac = jax.jit(jax.vmap(jax.jacfwd(one, argnums=(0, 1))))(jnp.asarray(vel), jnp.asarray(omega))
    assert all(np.all(np.isfinite(np.asarray(j))) for j in jax.tree.leaves(jac))


# --- The far-field expansion in complex moments ---------------------------------------


def test_complex_moments_exactly_in_rational_arithmetic():
    """`Polygon.complex_moments` of the L-shape (non-convex) against exact rational
    integration over its two rectangles: `(x' + i y')^k (x' - i y')^l`, `x' = x - c_x`,
    expanded binomially into monomials `x'^a y'^b`, each integrated in closed form."""
    from fractions import Fraction
    from math import comb

    from pushjax._model._geometry import MOMENT_ORDER

    poly = pushjax.Polygon(L_SHAPE)
    cx, cy = Fraction(19, 14), Fraction(19, 14)  # the L-shape's centroid, area 7
    np.testing.assert_allclose(np.asarray(poly.origin), [float(cx), float(cy)], atol=1e-14)
    rectangles = [(0, 4, 0, 1), (0, 1, 1, 4)]

    def power_integral(lo, hi, c, a):
        return ((hi - c) ** (a + 1) - (lo - c) ** (a + 1)) / (a + 1)

    def moment(k, j_max):  # ∫ z^k z̄^j_max dA as (re, im), exact
        re, im = Fraction(0), Fraction(0)
        for i in range(k + 1):  # z^k = Σ C(k,i) x'^(k-i) (i y')^i
            for j in range(j_max + 1):  # z̄^m = Σ C(m,j) x'^(m-j) (-i y')^j
                unit = [1, 1j, -1, -1j][(i + 3 * j) % 4]  # i^i (-i)^j
                area = sum(
                    power_integral(x0, x1, cx, k + j_max - i - j)
                    * power_integral(y0, y1, cy, i + j)
                    for x0, x1, y0, y1 in rectangles
                )
                term = comb(k, i) * comb(j_max, j) * area
                re, im = re + int(unit.real) * term, im + int(unit.imag) * term
        return re, im

    radius = float(poly.circumradius)
    moments = np.asarray(poly.complex_moments)
    for k in range(MOMENT_ORDER + 1):
        for m in range(MOMENT_ORDER + 2):
            re, im = moment(k, m)
            exact = complex(float(re / 7), float(im / 7)) / radius ** (k + m)
            got = moments[0, k, m] + 1j * moments[1, k, m]
            assert abs(got - exact) <= 1e-13, (k, m, got, exact)


@settings(max_examples=25, deadline=None)
@given(star_polygons(), st.floats(0, 2 * np.pi), st.floats(-1.0, 1.0))
def test_far_field_expansion_to_round_off_up_to_the_switch(case, direction, fraction):
    """`|ω| R/|v|` up to `1/FAR_FIELD_RATIO` (the switch, where the series converges
    slowest): the expansion alone against the 48×48 Gauss rule, to 1e-13 of the scale."""
    from pushjax._model._friction import _integrals_far_field

    v, centre, poly = case
    radius, area = float(poly.circumradius), float(poly.area)
    vel = 3.0 * np.array([np.cos(direction), np.sin(direction)])
    omega = fraction * 3.0 / (FAR_FIELD_RATIO * radius)
    origin = np.asarray(poly.origin)
    lin_ref, ang_ref = _ref_smooth(v - origin, centre - origin, vel, omega)
    lin, ang = _integrals_far_field(poly, jnp.asarray(vel), jnp.asarray(omega))
    np.testing.assert_allclose(np.asarray(lin), lin_ref, rtol=0, atol=1e-13 * area)
    assert abs(float(ang) - ang_ref) <= 1e-13 * area * radius
