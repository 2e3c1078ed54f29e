"""Polygon and Finger geometry, and the validation of PushSystem's inputs."""

import re
from fractions import Fraction

import numpy as np
import pytest
from conftest import polygon_reference, star_polygons
from hypothesis import given, settings

import pushjax

# --- Mass properties ----------------------------------------------------------------


@pytest.mark.parametrize("a, b", [(4.0, 2.0), (1.0, 1.0), (10.0, 0.1)])
def test_rectangle_analytic(a, b):
    x0, y0 = 1.5, -2.0
    poly = pushjax.Polygon([[x0, y0], [x0 + a, y0], [x0 + a, y0 + b], [x0, y0 + b]])
    np.testing.assert_allclose(poly.area, a * b, rtol=1e-14)
    np.testing.assert_allclose(poly.origin, [x0 + a / 2, y0 + b / 2], rtol=1e-14)
    np.testing.assert_allclose(poly.radius_of_gyration**2, (a**2 + b**2) / 12, rtol=1e-13)
    np.testing.assert_allclose(poly.circumradius, np.hypot(a, b) / 2, rtol=1e-14)
    np.testing.assert_allclose(poly.vertices.mean(axis=0), 0.0, atol=1e-14)


def test_triangle_analytic():
    # Any triangle: rho² = (a² + b² + c²)/36 with a, b, c its side lengths.
    p = np.array([[0.3, -1.0], [4.1, 0.2], [1.0, 2.7]])
    sides2 = np.sum((p - np.roll(p, 1, axis=0)) ** 2, axis=1)
    cross = (p[1] - p[0])[0] * (p[2] - p[0])[1] - (p[1] - p[0])[1] * (p[2] - p[0])[0]
    for verts in (p, p[::-1]):
        poly = pushjax.Polygon(verts)
        np.testing.assert_allclose(poly.area, abs(cross) / 2, rtol=1e-14)
        np.testing.assert_allclose(poly.origin, p.mean(axis=0), rtol=1e-14)
        np.testing.assert_allclose(poly.radius_of_gyration**2, sides2.sum() / 36, rtol=1e-13)


@settings(max_examples=30, deadline=None)
@given(star_polygons())
def test_mass_properties_match_triangulation(case):
    v, _, poly = case
    area, centroid, rho2 = polygon_reference(v)
    scale = np.max(np.abs(v))
    np.testing.assert_allclose(poly.area, area, rtol=1e-12)
    np.testing.assert_allclose(poly.origin, centroid, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(poly.radius_of_gyration**2, rho2, rtol=1e-11)
    np.testing.assert_allclose(poly.vertices, v - centroid, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(
        poly.circumradius, np.max(np.linalg.norm(v - centroid, axis=1)), rtol=1e-12
    )
    orientation = (
        1.0 if np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1]) > 0 else -1.0
    )
    assert float(poly.orientation) == orientation


# --- Edge quantities ----------------------------------------------------------------


def test_rectangle_edges_by_hand():
    poly = pushjax.Polygon([[0, 0], [4, 0], [4, 2], [0, 2]])  # ccw, centroid (2, 1)
    np.testing.assert_allclose(poly.edge_tangent, [[1, 0], [0, 1], [-1, 0], [0, -1]], atol=1e-15)
    np.testing.assert_allclose(poly.edge_normal, [[0, 1], [-1, 0], [0, -1], [1, 0]], atol=1e-15)
    np.testing.assert_allclose(poly.edge_distance, [1, 2, 1, 2], rtol=1e-15)
    np.testing.assert_allclose(poly.edge_u_lo, [-2, -1, -2, -1], rtol=1e-15)
    np.testing.assert_allclose(poly.edge_u_hi, [2, 1, 2, 1], rtol=1e-15)


def test_triangle_edges_by_hand():
    # Triangle (0,0), (4,0), (1,3): centroid (5/3, 1). Edge lines y = 0, x + y = 4, y = 3x.
    s2, s10 = np.sqrt(2), np.sqrt(10)
    poly = pushjax.Polygon([[0, 0], [4, 0], [1, 3]])
    np.testing.assert_allclose(
        poly.edge_tangent, [[1, 0], [-1 / s2, 1 / s2], [-1 / s10, -3 / s10]], atol=1e-15
    )
    np.testing.assert_allclose(
        poly.edge_normal, [[0, 1], [-1 / s2, -1 / s2], [3 / s10, -1 / s10]], atol=1e-15
    )
    np.testing.assert_allclose(poly.edge_distance, [1, 4 / (3 * s2), 4 / s10], rtol=1e-14)
    np.testing.assert_allclose(
        poly.edge_u_lo, [-5 / 3, -10 / (3 * s2), -16 / (3 * s10)], rtol=1e-14
    )
    np.testing.assert_allclose(poly.edge_u_hi, [7 / 3, 8 / (3 * s2), 14 / (3 * s10)], rtol=1e-14)


@settings(max_examples=30, deadline=None)
@given(star_polygons())
def test_edge_frame_is_consistent(case):
    """t_b ccw unit, n_b = J t_b points inward, and -d n_b + u t_b spans edge k exactly."""
    v, centre, poly = case
    n = len(v)
    vb = np.asarray(poly.vertices)
    t_b, n_b = np.asarray(poly.edge_tangent), np.asarray(poly.edge_normal)
    d = np.asarray(poly.edge_distance)
    np.testing.assert_allclose(np.linalg.norm(t_b, axis=1), 1.0, rtol=1e-14)
    np.testing.assert_allclose(n_b, np.stack([-t_b[:, 1], t_b[:, 0]], axis=1), atol=1e-15)
    # The star centre is inside, so it is on the inner side of every edge.
    c_body = centre - np.asarray(poly.origin)
    for k in range(n):
        a, b = vb[k], vb[(k + 1) % n]
        assert (c_body - a) @ n_b[k] > 0
        lo = -d[k] * n_b[k] + float(poly.edge_u_lo[k]) * t_b[k]
        hi = -d[k] * n_b[k] + float(poly.edge_u_hi[k]) * t_b[k]
        # t_b points ccw: from a to b for ccw input, from b to a for cw input.
        start, end = (a, b) if float(poly.orientation) > 0 else (b, a)
        np.testing.assert_allclose(lo, start, atol=1e-12)
        np.testing.assert_allclose(hi, end, atol=1e-12)
    assert np.all(poly.edge_u_lo < poly.edge_u_hi)
    ccw = np.asarray(poly.ccw_vertices)
    signed = np.sum(ccw[:, 0] * np.roll(ccw[:, 1], -1) - np.roll(ccw[:, 0], -1) * ccw[:, 1])
    assert signed > 0


@settings(max_examples=30, deadline=None)
@given(star_polygons())
def test_ccw_and_cw_input_give_same_edges(case):
    """Reversing the input maps edge k to edge n-2-k (the same geometric edge)."""
    v, _, poly = case
    rev = pushjax.Polygon(v[::-1])
    n = len(v)
    k = np.arange(n)
    same = (n - 2 - k) % n
    assert float(rev.orientation) == -float(poly.orientation)
    np.testing.assert_allclose(rev.area, poly.area, rtol=1e-14)
    np.testing.assert_allclose(rev.radius_of_gyration, poly.radius_of_gyration, rtol=1e-13)
    np.testing.assert_allclose(rev.origin, poly.origin, atol=1e-13)
    for name in ("edge_tangent", "edge_normal", "edge_distance", "edge_u_lo", "edge_u_hi"):
        np.testing.assert_allclose(
            getattr(rev, name), getattr(poly, name)[same], atol=1e-12, err_msg=name
        )
    # Both keep the vertices in the given order, and agree on the ccw order.
    np.testing.assert_allclose(rev.vertices, poly.vertices[::-1], atol=1e-13)
    ccw_rev, ccw = np.asarray(rev.ccw_vertices), np.asarray(poly.ccw_vertices)
    shift = int(np.argmin(np.linalg.norm(ccw_rev - ccw[0], axis=1)))
    np.testing.assert_allclose(np.roll(ccw_rev, -shift, axis=0), ccw, atol=1e-13)


# --- Polygon validation -------------------------------------------------------------


def _segments_cross_exact(p1, p2, q1, q2):
    """Closed-segment intersection in exact rational arithmetic (integer inputs)."""
    p1, p2, q1, q2 = ([Fraction(x) for x in p] for p in (p1, p2, q1, q2))

    def orient(a, b, c):
        val = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
        return (val > 0) - (val < 0)

    def within(a, b, c):
        return min(a[0], b[0]) <= c[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= c[1] <= max(
            a[1], b[1]
        )

    o = [orient(p1, p2, q1), orient(p1, p2, q2), orient(q1, q2, p1), orient(q1, q2, p2)]
    if o[0] * o[1] < 0 and o[2] * o[3] < 0:
        return True
    pairs = [(p1, p2, q1), (p1, p2, q2), (q1, q2, p1), (q1, q2, p2)]
    return any(oi == 0 and within(*pr) for oi, pr in zip(o, pairs))


def _first_crossing(v):
    n = len(v)
    for i in range(n):
        for j in range(i + 2, n):
            if i == 0 and j == n - 1:
                continue
            if _segments_cross_exact(v[i], v[(i + 1) % n], v[j], v[(j + 1) % n]):
                return i, j
    return None


@pytest.mark.parametrize(
    "vertices",
    [
        [[0, 0], [1, 1], [1, 0], [0, 1]],  # bow tie: edges 0 and 2
        [[1, 1], [1, 0], [0, 1], [0, 0]],  # the same, rolled: edges 1 and 3
        [[0, 0], [4, 0], [4, 4], [2, 0], [0, 4]],  # vertex 3 touches edge 0
        [[0, 0], [6, 0], [6, 4], [2, 4], [2, 1], [4, 1], [4, 6], [0, 6]],  # edges 2 and 5
        [[0, 0], [4, 0], [4, 1], [2, 1], [2, 0], [1, 0], [1, 2], [0, 2]],  # collinear overlap
    ],
)
def test_self_intersection_names_the_edges(vertices):
    expected = _first_crossing(vertices)
    assert expected is not None
    with pytest.raises(ValueError, match="the polygon must be simple") as info:
        pushjax.Polygon(vertices)
    i, j = map(int, re.search(r"edges (\d+) and (\d+) intersect", str(info.value)).groups())
    assert (i, j) == expected
    assert _segments_cross_exact(*(vertices[k % len(vertices)] for k in (i, i + 1, j, j + 1)))


@pytest.mark.parametrize(
    "vertices, message",
    [
        ([[0, 0], [1, 0]], r"^vertices: a polygon needs at least 3 vertices, got 2$"),
        ([], r"^vertices: must have shape \(n, 2\), got \(0,\)$"),
        ([[0, 0, 0], [1, 0, 0], [0, 1, 0]], r"^vertices: must have shape \(n, 2\), got \(3, 3\)"),
        ([0.0, 1.0, 2.0, 3.0], r"^vertices: must have shape \(n, 2\), got \(4,\)"),
        ([[0, 0], [1], [0, 1]], r"^vertices: must be a list of \[x, y\] pairs of numbers"),
        ([["a", "b"], [1, 0], [0, 1]], r"^vertices: must be a list of \[x, y\] pairs of numbers"),
        ([[0, 0], [1, np.nan], [0, 1]], r"^vertices: vertex 1 is not finite: \[1.0, nan\]$"),
        ([[0, 0], [1, 0], [np.inf, 1]], r"^vertices: vertex 2 is not finite"),
        ([[0, 0], [1, 0], [1, 1], [0, 1], [1, 0]], r"^vertices: vertices 1 and 4 coincide"),
        ([[0, 0], [0, 0], [1, 1]], r"^vertices: vertices 0 and 1 coincide"),
        (
            [[0, 0], [1, 0], [2, 0], [2, 1], [0, 1]],
            r"^vertices: vertex 1 is degenerate \(collinear with vertices 0 and 2\); remove it$",
        ),
        (
            [[0, 1], [0, 0], [1, 0], [2, 0], [2, 1]],
            r"^vertices: vertex 2 is degenerate \(collinear with vertices 1 and 3\)",
        ),
        # A zero-area sliver: its tip angle is below the collinearity tolerance, so it is
        # reported as a degenerate vertex (the separate zero-area check is not reached).
        ([[0, 0], [1e6, 0], [1e6 + 1, 1e-7]], r"^vertices: vertex 0 is degenerate"),
        ([[0, 0], [1, 1], [2, 2]], r"^vertices: vertex \d is degenerate"),
    ],
)
def test_invalid_vertices(vertices, message):
    with pytest.raises(ValueError, match=message):
        pushjax.Polygon(vertices)


def test_invalid_vertices_name_the_key():
    with pytest.raises(ValueError, match=r"^object\.vertices: vertex 1 is not finite"):
        pushjax.PushSystem([[0, 0], [1, np.nan], [0, 1]])
    with pytest.raises(ValueError, match=r"^scene\.shape: must have shape"):
        pushjax.Polygon([1, 2], where="scene.shape")


# --- Finger -------------------------------------------------------------------------


def test_finger_accepts_positive_radius():
    assert float(pushjax.Finger(0.5).radius) == 0.5
    assert float(pushjax.Finger(np.float32(2.0)).radius) == 2.0


@pytest.mark.parametrize(
    "radius, message",
    [
        (0.0, r"^finger\.radius: must be finite and > 0, got 0\.0$"),
        (-1.0, r"^finger\.radius: must be finite and > 0, got -1\.0$"),
        (np.nan, r"^finger\.radius: must be finite and > 0, got nan$"),
        (np.inf, r"^finger\.radius: must be finite and > 0, got inf$"),
        ("big", r"^finger\.radius: must be a number, got 'big'$"),
        (None, r"^finger\.radius: must be a number, got None$"),
        ([1.0, 2.0], r"^finger\.radius: must be a number"),
    ],
)
def test_invalid_finger(radius, message):
    with pytest.raises(ValueError, match=message):
        pushjax.Finger(radius)
    with pytest.raises(ValueError, match=message):
        pushjax.PushSystem([[0, 0], [1, 0], [0, 1]], finger_radius=radius)


# --- PushSystem ---------------------------------------------------------------------

# L-shape, ccw: centroid (19/14, 19/14) lies outside the lines of the reflex edges 2, 3.
L_SHAPE = [[0, 0], [4, 0], [4, 1], [1, 1], [1, 4], [0, 4]]


def test_push_system_edge_quantities():
    system = pushjax.PushSystem(L_SHAPE, edge=1, finger_radius=0.5)
    np.testing.assert_allclose(system.polygon.origin, [19 / 14, 19 / 14], rtol=1e-14)
    np.testing.assert_allclose(system.d, 4 - 19 / 14, rtol=1e-14)
    np.testing.assert_allclose([system.u_lo, system.u_hi], [-19 / 14, 1 - 19 / 14], rtol=1e-14)
    np.testing.assert_allclose(system.edge_tangent, [0, 1], atol=1e-15)
    np.testing.assert_allclose(system.edge_normal, [-1, 0], atol=1e-15)
    assert float(system.finger_radius) == 0.5
    assert int(pushjax.PushSystem(L_SHAPE, edge=np.int64(4)).edge) == 4
    assert np.isinf(float(pushjax.PushSystem(L_SHAPE, contact_mu=np.inf).contact_mu))


@pytest.mark.parametrize("edge", [2, 3])
def test_push_system_rejects_edge_with_centroid_outside(edge):
    d = float(pushjax.Polygon(L_SHAPE).edge_distance[edge])
    np.testing.assert_allclose(d, 1 - 19 / 14, rtol=1e-14)  # negative
    with pytest.raises(
        ValueError,
        match=rf"^object\.contact_edge: edge {edge} has the centroid on or outside its line "
        r"\(d = -0\.3571 cm\)",
    ):
        pushjax.PushSystem(L_SHAPE, edge=edge)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"edge": 6}, r"^object\.contact_edge: must be in 0\.\.5, got 6$"),
        ({"edge": -1}, r"^object\.contact_edge: must be in 0\.\.5, got -1$"),
        ({"edge": 1.0}, r"^object\.contact_edge: must be an integer edge index, got 1\.0$"),
        ({"edge": "0"}, r"^object\.contact_edge: must be an integer edge index, got '0'$"),
        ({"edge": None}, r"^object\.contact_edge: must be an integer edge index, got None$"),
        ({"edge": True}, r"^object\.contact_edge: must be an integer edge index, got True$"),
        ({"edge": False}, r"^object\.contact_edge: must be an integer edge index, got False$"),
        ({"support_mu": -0.1}, r"^friction\.support: must be >= 0, got -0\.1$"),
        ({"support_mu": np.nan}, r"^friction\.support: must be finite, got nan$"),
        ({"support_mu": np.inf}, r"^friction\.support: must be finite, got inf$"),
        ({"support_mu": True}, r"^friction\.support: must be a number, got True$"),
        ({"support_mu": "x"}, r"^friction\.support: must be a number, got 'x'$"),
        ({"contact_mu": -1.0}, r"^friction\.contact: must be >= 0, got -1\.0$"),
        ({"contact_mu": np.nan}, r"^friction\.contact: must be finite or inf, got nan$"),
        ({"contact_mu": -np.inf}, r"^friction\.contact: must be finite or inf, got -inf$"),
        ({"gravity": np.nan}, r"^friction\.gravity: must be finite, got nan$"),
        ({"gravity": 0.0}, r"^friction\.gravity: must be > 0, got 0\.0$"),
        ({"gravity": -981.0}, r"^friction\.gravity: must be > 0, got -981\.0$"),
        ({"mass": 0.0}, r"^object\.mass: must be > 0, got 0\.0$"),
        ({"finger_radius": 0.0}, r"^finger\.radius: must be finite and > 0"),
    ],
)
def test_push_system_invalid(kwargs, message):
    with pytest.raises(ValueError, match=message):
        pushjax.PushSystem(L_SHAPE, **kwargs)
