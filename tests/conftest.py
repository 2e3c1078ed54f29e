"""Shared test configuration and helpers.

`import pushjax` switches JAX to float64 (`jax_enable_x64`), which every test needs.

`jax_numpy_rank_promotion="raise"` is *not* set: the package relies on implicit rank
promotion (e.g. `ccw_vertices - c`, shapes `(n, 2)` and `(2,)`, in
`pushjax._model._friction._g_and_h`), so under the strict setting `support_friction` raises.

Hypothesis profiles (tests set `max_examples` and `deadline` themselves):

- `ci`, selected when the `CI` environment variable is set (`.ci/run` runs with
  `CI=true`): derandomized, so every run tries the same examples, and a failure in
  CI reproduces with the same command wherever the same Hypothesis release and the
  same code are installed (`constraints.txt` pins the release; another release may
  draw other examples); no example database (a fresh clone has none to replay).
- `dev`, otherwise: random examples, with the local example database
  (`.hypothesis/`) replaying any failure found before.

`HYPOTHESIS_PROFILE=ci` (or `dev`) overrides the choice. Both print the
`@reproduce_failure` blob of a failing example.

The console script's XLA flag (`_pushjax_cli.configure_xla`: XLA's classic CPU
fusion emitters, which compile pushjax's programs about 1.6x faster) is set here too,
before JAX starts, so the tests compile what the commands compile.

Equinox's runtime checks: the suite runs with `EQX_ON_ERROR=nan`, as the `pushjax`
console script does (`_pushjax_cli.main`), unless the environment sets it. With
Equinox's default (`raise`) each check inside a compiled solve is a host callback, and
JAX writes no program with a host callback to its persistent cache; with `nan` a check
that fired would fill the output with NaN, which every test that asserts finite
results would catch. The library itself never sets it. The notebooks
(`test_notebooks.py`) run in kernels with Equinox's default, as a user's do, so the
default is exercised too.

The persistent compilation cache: one directory for the whole run, shared by the
xdist workers and by every module (`jax.clear_caches` below empties only the
in-memory caches, so a program another module or worker compiled is loaded, not
compiled again), and kept for the next run on the same checkout:
`.pytest_cache/pushjax-jax` under the repository root (a fresh clone starts empty),
or `$PUSHJAX_TEST_CACHE_DIR`; `PUSHJAX_TEST_CACHE_DIR=off` compiles everything, as
on a fresh machine. Programs that compile in under `_MIN_COMPILE_S` are not written.
The commands called in-process (`pushjax._cli.main`) turn JAX's persistent cache on
in `PUSHJAX_CACHE_DIR`, which points at the same directory, so they never write to the
user's own cache. Above `_MAX_CACHE_BYTES` the oldest entries are removed at the
start of a run.
"""

import gc
import os
from pathlib import Path

import _pushjax_cli

# Before Equinox is imported (by pushjax, or by anything else).
os.environ.setdefault("EQX_ON_ERROR", "nan")

_ROOT = Path(__file__).resolve().parent.parent
_MIN_COMPILE_S = 0.2
_MAX_CACHE_BYTES = 3 * 2**30


def _test_cache() -> Path | None:
    """The run's compile-cache directory (module docstring), None when switched off."""
    chosen = os.environ.get("PUSHJAX_TEST_CACHE_DIR", "").strip()
    if chosen.lower() in ("off", "0", "none"):
        return None
    return Path(chosen).expanduser() if chosen else _ROOT / ".pytest_cache" / "pushjax-jax"


_CACHE_DIR = _test_cache()
if _CACHE_DIR is None:
    # The in-process commands' cache: off as well (a temporary one would still be
    # shared by their programs, unlike a fresh machine's first run).
    os.environ["PUSHJAX_NO_CACHE"] = "1"
else:
    _CACHE_DIR.mkdir(parents=True, exist_ok=True)
    os.environ["PUSHJAX_CACHE_DIR"] = str(_CACHE_DIR)
    os.environ["JAX_COMPILATION_CACHE_DIR"] = str(_CACHE_DIR)
    os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = str(_MIN_COMPILE_S)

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


def _prune_cache(directory: Path, limit: int) -> None:
    """Remove the least recently written entries until the directory holds `limit`
    bytes at most (JAX's own size limit would need the `filelock` package)."""
    entries = sorted(directory.glob("*-cache"), key=lambda f: f.stat().st_mtime)
    total = sum(f.stat().st_size for f in entries)
    for f in entries:
        if total <= limit:
            break
        total -= f.stat().st_size
        f.unlink(missing_ok=True)


def pytest_configure(config):
    # Once per run, in the controlling process (xdist workers have `workerinput`).
    if _CACHE_DIR is not None and not hasattr(config, "workerinput"):
        _prune_cache(_CACHE_DIR, _MAX_CACHE_BYTES)


#: Seconds each of the slowest files took (summed test time, a cold `pytest -n 2` on 2
#: cores with `QUICK_COMPILE_FILES`, per-test times from a `jax.monitoring` plugin): the
#: files are collected in this order, longest first, and xdist (`--dist=loadfile
#: --no-loadscope-reorder`) hands them out in that order, so that no worker is left
#: running a long file alone at the end. Files not listed (under 10 s) follow in name
#: order. Approximate: only the order matters.
FILE_SECONDS = {
    "test_estimate.py": 160,  # 143, and ~15 s more for the support pressure's refits
    "test_mle.py": 157,
    "test_newton.py": 111,
    "test_mle_online.py": 107,
    "test_notebooks.py": 75,
    "test_simulate_batch.py": 58,
    "test_table1.py": 52,
    "test_support_pressure.py": 51,
    "test_table1_estimators.py": 51,
    "test_friction_jet.py": 49,
    "test_gho.py": 44,
    "test_calibration.py": 41,
    "test_observability.py": 40,
    "test_compile_cache.py": 40,
    "test_ekf.py": 39,
    "test_sensor_trial.py": 38,
    "test_grid_simulation.py": 31,
    "test_calibration_cli.py": 30,
    "test_polygon_search.py": 28,
    "test_mle_options.py": 25,
    "test_distributed.py": 23,
    "test_friction.py": 18,
    "test_simulate_regressions.py": 17,
    "test_maximal_coordinates.py": 16,
    "test_scenario_cli.py": 15,
    "test_force_sensor.py": 15,
    "test_plotting.py": 14,
    "test_hypothesis_profile.py": 11,
    "test_mode_switching.py": 10,
}


def pytest_collection_modifyitems(config, items):
    """Longest files first (`FILE_SECONDS`); a stable sort keeps each file's order."""
    items.sort(key=lambda item: -FILE_SECONDS.get(item.path.name, 0))


#: Test files whose programs XLA compiles with most optimisations off
#: (`jax_disable_most_optimizations`: LLVM level 0, no expensive passes): the same
#: programs (the same HLO, so the same code paths and the same arithmetic, up to
#: round-off from instruction selection and fused multiply-adds), compiled about 40 %
#: faster and run slower. These files check behaviour, statuses, shapes and
#: statistics, with tolerances far above round-off, and nearly all of their time is
#: compiling. Every other file runs the machine code users' programs run (XLA's
#: default level): those that check the model's numerics to round-off (support
#: friction and its jets, geometry, the observability fields, the maximal-coordinate
#: reference, mode switching, bit-for-bit identities), and those whose fits run long
#: enough that optimised code pays for its compiling (`test_estimate.py`,
#: `test_mle.py`). A new file starts at the default level. Measured at level 0 for
#: every file (a cold `pytest -n 2`): three round-off tests failed
#: (`test_support_pressure.py` twice, `test_observability.py`), none in these files.
QUICK_COMPILE_FILES = frozenset(
    {
        "test_calibration.py",
        "test_calibration_cli.py",
        "test_cli_errors.py",
        "test_ekf.py",
        "test_force_sensor.py",
        "test_gho.py",
        "test_grid_simulation.py",
        "test_mitpush.py",
        "test_mle_online.py",
        "test_mle_options.py",
        "test_newton.py",
        "test_observability_cli.py",
        "test_plotting.py",
        "test_polygon_search.py",
        "test_recording.py",
        "test_recording_checks.py",
        "test_recording_io.py",
        "test_scenario_cli.py",
        "test_sensor_trial.py",
        "test_simulate_batch.py",
        "test_table1.py",
        "test_table1_estimators.py",
    }
)


@pytest.fixture(scope="module", autouse=True)
def _module_compilation(request):
    """Each module's XLA optimisation (`QUICK_COMPILE_FILES`); after it, the in-memory
    caches are emptied, so no module runs a program compiled at another level (the
    persistent cache keys the level: its entries never mix)."""
    jax.config.update("jax_disable_most_optimizations", request.path.name in QUICK_COMPILE_FILES)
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
