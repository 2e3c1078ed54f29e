"""Shared test configuration and helpers.

`import pushjax` switches JAX to float64 (`jax_enable_x64`), which every test needs.

`jax_numpy_rank_promotion="raise"` is *not* set: the package relies on implicit rank
promotion (e.g. `ccw_vertices - c`, shapes `(n, 2)` and `(2,)`, in
`pushjax._model._friction._g_and_h`), so under the strict setting `support_friction` raises.

Hypothesis profiles (tests set `max_examples` and `deadline` themselves):

- `ci`, selected when the `CI` environment variable is set (`.ci/run` runs with
  `CI=true`): derandomized, so every run tries the same examples and a failure in CI
  reproduces on any machine with the same command; no example database (a fresh
  clone has none to replay).
- `dev`, otherwise: random examples, with the local example database
  (`.hypothesis/`) replaying any failure found before.

`HYPOTHESIS_PROFILE=ci` (or `dev`) overrides the choice. Both print the
`@reproduce_failure` blob of a failing example.

The console script's XLA flag (`_pushjax_cli.configure_xla`: XLA's classic CPU
fusion emitters, which compile pushjax's programs about 1.6x faster) is set here too,
before JAX starts, so the tests compile what the commands compile.

The commands called in-process (`pushjax._cli.main`) turn JAX's persistent compile
cache on, as the console script does; `PUSHJAX_CACHE_DIR` points it at a temporary
directory of each test process (removed at its exit), so that the tests neither write
to the user's cache nor load programs from an earlier run, as on a fresh machine.

After each test module, `_release_compiled_programs` empties JAX's in-memory caches
(`jax.clear_caches`): a worker that runs many modules otherwise keeps every program it
ever compiled, and CI once aborted inside XLA's compiler after 70 minutes of that. A
module's own programs stay cached while it runs.
"""

import gc
import os
import tempfile

import _pushjax_cli

# The in-process commands' compile cache: this process's own, never the user's.
_CACHE = tempfile.TemporaryDirectory(prefix="pushjax-test-cache-")
os.environ["PUSHJAX_CACHE_DIR"] = _CACHE.name

# The console script's XLA setting (`_pushjax_cli.configure_xla`), before JAX starts:
# the tests run the programs users' commands compile, and compile them faster.
_pushjax_cli.configure_xla()

import jax  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import assume, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

import pushjax  # noqa: E402

assert jax.config.jax_enable_x64


@pytest.fixture(scope="module", autouse=True)
def _release_compiled_programs():
    yield
    jax.clear_caches()
    gc.collect()


# Both from Hypothesis' "default": its own "ci" profile, loaded when it detects CI,
# would otherwise be the parent of "dev" there.
_DEFAULT = settings.get_profile("default")
settings.register_profile("ci", parent=_DEFAULT, derandomize=True, database=None, print_blob=True)
settings.register_profile("dev", parent=_DEFAULT, print_blob=True)
settings.load_profile(
    os.environ.get("HYPOTHESIS_PROFILE") or ("ci" if os.environ.get("CI") else "dev")
)


def polygon_reference(vertices):
    """Area, centroid and `rho**2` of a simple polygon, independently of pushjax.

    Fan of signed triangles from vertex 0, each integrated with the edge-midpoint rule
    (exact for polynomials of degree 2), so no shoelace formula is involved.
    """
    v = np.asarray(vertices, dtype=float)
    area, first, second = 0.0, np.zeros(2), 0.0
    for k in range(1, len(v) - 1):
        p0, p1, p2 = v[0], v[k], v[k + 1]
        e1, e2 = p1 - p0, p2 - p0
        a = 0.5 * (e1[0] * e2[1] - e1[1] * e2[0])
        mids = np.array([(p0 + p1) / 2, (p1 + p2) / 2, (p2 + p0) / 2])
        area += a
        first += a * mids.mean(axis=0)
        second += a * np.mean(np.sum(mids**2, axis=1))
    centroid = first / area
    rho2 = second / area - centroid @ centroid
    return abs(area), centroid, rho2


@st.composite
def star_polygons(draw, min_vertices=3, max_vertices=9):
    """Random simple polygons, star-shaped about a random centre, either orientation.

    Sorted angles with every gap below pi - 0.1 and radii in [0.5, 2] give a simple
    polygon (each edge sees the centre under an angle < pi); degenerate draws that
    `pushjax.Polygon` rejects are discarded.
    """
    n = draw(st.integers(min_vertices, max_vertices))
    gaps = np.array(draw(st.lists(st.floats(0.05, 1.0), min_size=n, max_size=n)))
    gaps = 2 * np.pi * gaps / gaps.sum()
    assume(gaps.max() < np.pi - 0.1)
    angles = draw(st.floats(0, 2 * np.pi)) + np.cumsum(gaps)
    radii = np.array(draw(st.lists(st.floats(0.5, 2.0), min_size=n, max_size=n)))
    centre = np.array(draw(st.tuples(st.floats(-3, 3), st.floats(-3, 3))))
    v = centre + radii[:, None] * np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    if draw(st.booleans()):
        v = v[::-1]
    try:
        polygon = pushjax.Polygon(v)
    except ValueError:
        assume(False)
    return v, centre, polygon
