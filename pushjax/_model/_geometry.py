"""Geometry of the pushed polygon and the disk finger (docs: Model, "Geometry and frames").

Frames. The *body frame* of a polygon keeps the axes of the vertices as given and
moves the origin to the centroid. Every quantity a `Polygon` stores is in that
frame.

Edges. Edge `k` always joins `vertices[k]` to `vertices[(k + 1) % n]` *in the order
the user gave them*, whichever orientation that is. For each edge we store the Model
page's quantities, which do not depend on the input orientation:

- `t_b`: the unit tangent pointing counter-clockwise around the polygon (so for a
  clockwise input it points from `vertices[k+1]` to `vertices[k]`);
- `n_b = J t_b`: the unit inward normal (`J` is the +90° rotation);
- `d`: the distance from the centroid to the edge's line, so the foot of the
  perpendicular is `-d n_b` (positive when the centroid is on the inner side);
- `u_lo < u_hi`: the range of the edge coordinate `u`, where the point `-d n_b + u t_b`
  lies on the edge.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .._errors import InputError
from .._types import Array

__all__ = ["Finger", "Polygon", "world_vertices"]

#: Highest total degree `k + l` of the complex moments a `Polygon` stores for the
#: far-field expansion of support friction (`pushjax._model._friction`); `l` runs one
#: further, to `MOMENT_ORDER + 1`, for the torque.
MOMENT_ORDER = 12


def _rot90(v: np.ndarray) -> np.ndarray:
    """`J v`, the +90° rotation, for arrays of shape (..., 2)."""
    return np.stack([-v[..., 1], v[..., 0]], axis=-1)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _segments_intersect(p1, p2, q1, q2, tol: float) -> bool:
    """Closed-segment intersection test, with collinear overlap counted."""

    def orient(a, b, c):
        val = _cross(b - a, c - a)
        scale = max(np.linalg.norm(b - a) * np.linalg.norm(c - a), 1e-300)
        return 0 if abs(val) <= tol * scale else (1 if val > 0 else -1)

    def on_segment(a, b, c):  # c collinear with a-b: is it within the box?
        return (
            min(a[0], b[0]) - tol <= c[0] <= max(a[0], b[0]) + tol
            and min(a[1], b[1]) - tol <= c[1] <= max(a[1], b[1]) + tol
        )

    o1, o2 = orient(p1, p2, q1), orient(p1, p2, q2)
    o3, o4 = orient(q1, q2, p1), orient(q1, q2, p2)
    if o1 != o2 and o3 != o4 and 0 not in (o1, o2, o3, o4):
        return True
    if o1 == 0 and on_segment(p1, p2, q1):
        return True
    if o2 == 0 and on_segment(p1, p2, q2):
        return True
    if o3 == 0 and on_segment(q1, q2, p1):
        return True
    if o4 == 0 and on_segment(q1, q2, p2):
        return True
    return False


def _fan_rule(ccw: np.ndarray, order: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes `(m, 2)` and signed weights `(m,)` of the collapsed `order`-point Gauss
    rule on the fan of triangles `(0, a, b)` of the ccw vertices `ccw` (relative to the
    fan's apex): the unit square maps to each by `q = x((1-y)a + yb)`, Jacobian
    `x a×b`; signed weights make it exact for non-convex polygons too."""
    xg, wg = np.polynomial.legendre.leggauss(order)
    xg, wg = 0.5 * (xg + 1.0), 0.5 * wg
    x, y = np.meshgrid(xg, xg, indexing="ij")
    w = (np.outer(wg, wg) * x).ravel()
    x, y = x.ravel(), y.ravel()
    a, b = ccw, np.roll(ccw, -1, axis=0)
    pts = x[None, :, None] * ((1 - y)[None, :, None] * a[:, None] + y[None, :, None] * b[:, None])
    wts = (w[None, :] * _cross(a, b)[:, None]).ravel()
    return pts.reshape(-1, 2), wts


def _complex_moments(ccw: np.ndarray, radius: float, order: int) -> np.ndarray:
    r"""Normalised complex moments $m_{kl} = \frac1A\int_B (z/R)^k(\bar z/R)^l\,dA$.

    `ccw`: the counter-clockwise vertices relative to the centroid; `z = x + iy`;
    `R = radius`. Returns `(2, order + 1, order + 2)`: the real and imaginary parts for
    `k <= order`, `l <= order + 1`. Exact up to round-off: the centroid fan's
    collapsed Gauss–Legendre rule (`_fan_rule`) with `order + 3`
    points per axis is exact for these polynomials (degree `<= 2 order + 2` in `x`,
    counting the Jacobian, and `<= 2 order + 1` in `y`), and signed triangle weights
    make it exact for non-convex polygons too.
    """
    pts, wts = _fan_rule(ccw, order + 3)
    z = (pts[:, 0] + 1j * pts[:, 1]) / radius
    zk = z[:, None] ** np.arange(order + 1)
    zl = np.conj(z)[:, None] ** np.arange(order + 2)
    m = np.einsum("i,ik,il->kl", wts, zk, zl) / np.sum(wts)
    return np.stack([m.real, m.imag])


def validate_vertices(vertices, where: str = "vertices") -> np.ndarray:
    """Check a polygon's vertices and return them as a float64 `(n, 2)` array.

    Raises `ValueError` naming the first problem found: wrong shape, fewer than 3
    vertices, non-finite values, coinciding vertices, a degenerate vertex (collinear
    with both neighbours), intersecting edges, or zero area.
    """
    try:
        v = np.asarray(vertices, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise InputError(f"{where}: must be a list of [x, y] pairs of numbers ({e})") from None
    if v.ndim != 2 or v.shape[1] != 2:
        raise InputError(f"{where}: must have shape (n, 2), got {v.shape}")
    n = v.shape[0]
    if n < 3:
        raise InputError(f"{where}: a polygon needs at least 3 vertices, got {n}")
    bad = np.flatnonzero(~np.isfinite(v).all(axis=1))
    if bad.size:
        raise InputError(f"{where}: vertex {bad[0]} is not finite: {v[bad[0]].tolist()}")
    scale = float(np.max(np.abs(v - v.mean(axis=0)))) or 1.0
    tol = 1e-12
    for i in range(n):
        for j in range(i + 1, n):
            if np.linalg.norm(v[i] - v[j]) <= tol * scale:
                raise InputError(f"{where}: vertices {i} and {j} coincide at {v[i].tolist()}")
    for k in range(n):
        a, b, c = v[k - 1], v[k], v[(k + 1) % n]
        e1, e2 = b - a, c - b
        if abs(_cross(e1, e2)) <= 1e-10 * np.linalg.norm(e1) * np.linalg.norm(e2):
            raise InputError(
                f"{where}: vertex {k} is degenerate (collinear with vertices "
                f"{(k - 1) % n} and {(k + 1) % n}); remove it"
            )
    for i in range(n):
        for j in range(i + 1, n):
            if j == i + 1 or (i == 0 and j == n - 1):
                continue  # adjacent edges share a vertex; overlap is caught above
            if _segments_intersect(v[i], v[(i + 1) % n], v[j], v[(j + 1) % n], tol):
                raise InputError(
                    f"{where}: edges {i} and {j} intersect; the polygon must be simple"
                )
    area2 = float(np.sum(_cross(v, np.roll(v, -1, axis=0))))
    if abs(area2) <= 1e-12 * scale**2:
        raise InputError(f"{where}: the polygon has zero area")
    return v


class Polygon(eqx.Module):
    r"""A simple polygon of uniform density and uniform support pressure.

    `Polygon(vertices)` accepts vertices in any frame and either orientation, and
    validates them once, outside `jit` (see `validate_vertices`). All stored fields
    are in the body frame (origin at the centroid, axes as given).

    **Arguments**

    - `vertices`: `(n, 2)` vertices in cm, `n >= 3`, in either orientation; edge `k`
      joins `vertices[k]` to `vertices[(k + 1) % n]`.
    - `where`: the name used in error messages (e.g. the scenario key
      `"object.vertices"`).

    Raises `pushjax.InputError` (a `ValueError`) naming the first problem: wrong
    shape, fewer than 3 vertices, non-finite values, coinciding vertices, a degenerate
    vertex, intersecting edges, or zero area.

    **Fields**

    - `vertices`: `(n, 2)`, as given, in the body frame.
    - `ccw_vertices`: `(n, 2)`, the same vertices ordered counter-clockwise.
    - `origin`: `(2,)`, the centroid in the input frame.
    - `area`: `A`, cm².
    - `radius_of_gyration`: `ρ`, with `ρ² = I_zz / A` about the centroid, cm.
    - `circumradius`: the largest vertex distance from the centroid, cm.
    - `orientation`: `+1.` if the input was counter-clockwise, `-1.` otherwise.
    - `edge_tangent`, `edge_normal`: `(n, 2)`, `t_b` and `n_b` of edge `k` (module doc).
    - `edge_distance`: `(n,)`, `d` of each edge.
    - `edge_u_lo`, `edge_u_hi`: `(n,)`, the range of `u` on each edge.
    - `complex_moments`: `(2, MOMENT_ORDER + 1, MOMENT_ORDER + 2)`, the real and
      imaginary parts of $m_{kl} = \frac1A\int (z/R)^k(\bar z/R)^l\,dA$, $z = x + iy$
      in the body frame and $R$ the circumradius (the far-field expansion of support
      friction uses them).
    """

    vertices: Array
    ccw_vertices: Array
    origin: Array
    area: Array
    radius_of_gyration: Array
    circumradius: Array
    orientation: Array
    edge_tangent: Array
    edge_normal: Array
    edge_distance: Array
    edge_u_lo: Array
    edge_u_hi: Array
    complex_moments: Array

    def __init__(self, vertices, *, where: str = "vertices"):
        v = validate_vertices(vertices, where)
        nxt = np.roll(v, -1, axis=0)
        cr = _cross(v, nxt)
        a_signed = 0.5 * float(np.sum(cr))
        centroid = np.sum((v + nxt) * cr[:, None], axis=0) / (6.0 * a_signed)
        vb = v - centroid
        nb = np.roll(vb, -1, axis=0)
        crb = _cross(vb, nb)
        # Polar second moment about the centroid, shoelace form (sign follows a_signed).
        izz = (
            np.sum(
                crb
                * (
                    vb[:, 0] ** 2
                    + vb[:, 0] * nb[:, 0]
                    + nb[:, 0] ** 2
                    + vb[:, 1] ** 2
                    + vb[:, 1] * nb[:, 1]
                    + nb[:, 1] ** 2
                )
            )
            / 12.0
        )
        area = abs(a_signed)
        orient = 1.0 if a_signed > 0 else -1.0
        chord = nb - vb
        t_b = orient * chord / np.linalg.norm(chord, axis=1, keepdims=True)
        n_b = _rot90(t_b)
        d = -np.sum(vb * n_b, axis=1)
        ua, ub = np.sum(vb * t_b, axis=1), np.sum(nb * t_b, axis=1)
        ccw = vb if orient > 0 else vb[::-1]
        self.vertices = jnp.asarray(vb)
        self.ccw_vertices = jnp.asarray(np.ascontiguousarray(ccw))
        self.origin = jnp.asarray(centroid)
        self.area = jnp.asarray(area)
        self.radius_of_gyration = jnp.asarray(np.sqrt(izz / a_signed))
        circumradius = float(np.max(np.linalg.norm(vb, axis=1)))
        self.circumradius = jnp.asarray(circumradius)
        self.orientation = jnp.asarray(orient)
        self.edge_tangent = jnp.asarray(t_b)
        self.edge_normal = jnp.asarray(n_b)
        self.edge_distance = jnp.asarray(d)
        self.edge_u_lo = jnp.asarray(np.minimum(ua, ub))
        self.edge_u_hi = jnp.asarray(np.maximum(ua, ub))
        self.complex_moments = jnp.asarray(_complex_moments(ccw, circumradius, MOMENT_ORDER))

    @property
    def num_edges(self) -> int:
        return self.vertices.shape[-2]


class Finger(eqx.Module):
    """The disk fingertip: a disk that translates and never rotates.

    **Arguments**

    - `radius`: $r > 0$, cm, finite.
    - `where`: the name used in error messages (default `"finger.radius"`).

    Raises `pushjax.InputError` for a radius that is not a finite positive number.
    """

    radius: Array

    def __init__(self, radius, *, where: str = "finger.radius"):
        try:
            if isinstance(radius, bool):
                raise TypeError
            r = float(radius)
        except (TypeError, ValueError):
            raise InputError(f"{where}: must be a number, got {radius!r}") from None
        if not np.isfinite(r) or r <= 0:
            raise InputError(f"{where}: must be finite and > 0, got {r}")
        self.radius = jnp.asarray(r)


def world_vertices(polygon: Polygon, pose) -> Array:
    """Vertices `(n, 2)` (in the order given) of `polygon` placed at `pose = (x, y, θ)`.

    **Arguments**

    - `polygon`: the `pushjax.Polygon`.
    - `pose`: `(3,)` centroid `x`, `y` (cm) and orientation θ (rad), which rotates the
      body frame to the world (as `pushjax.world_pose` returns it).

    **Returns** `(n, 2)` world positions of the vertices, cm.
    """
    x, y, theta = pose[0], pose[1], pose[2]
    c, s = jnp.cos(theta), jnp.sin(theta)
    rot = jnp.array([[c, -s], [s, c]])
    return jnp.stack([x, y]) + polygon.vertices @ rot.T
