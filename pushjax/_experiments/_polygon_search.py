r"""A seeded search over random 7-gons for a Table 1 polygon whose pushes stay valid.

The paper ran Table 1 on "randomly generated polygons" but gives none. Its counts (26
and 23 of 30 successes at $a_F = 10$) imply that nearly every push stayed inside the
model to the 1.5 s horizon; with `pushjax.PAPER_HEPTAGON` most of the $a_F = 10$
pushes do not (the rolling contact separates, the frictionless contact leaves the
edge). `search_table1_polygon` draws random convex 7-gons (`random_heptagon`) in a
fixed order from one seed and returns the first whose plant stays valid
(`PlantOutcome.COMPLETED`) in at least `min_valid` of each Table 1 row's trials
(`table1_plant_counts`). The result is `pushjax.TABLE1_HEPTAGON` (docs: Model, "The
Table 1 polygon, by a seeded search").
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._errors import InputError
from .._model._geometry import Polygon
from .._model._system import PushSystem
from .._types import Array
from ._plant import plant_record
from ._table1 import PAPER_TABLE1, table1_config, table1_trials
from ._trials import PlantOutcome, TrialConfig

__all__ = [
    "PolygonSearchResult",
    "random_heptagon",
    "search_table1_polygon",
    "table1_plant_counts",
]

#: Range of edge 0's length (cm): at least 6 cm, so that the paper's 4.5 cm initial
#: errors fit on the edge shrunk by `TABLE1_MARGIN` (0.75 cm) at each end.
EDGE0_LENGTH = (6.0, 8.0)
#: Range of the angle (rad) edge 0 subtends at the generating centre. PAPER_HEPTAGON's
#: edge 0 subtends about 1.76 rad at its centroid; smaller angles give larger polygons
#: for the same edge. [1.4, 2.0] (PAPER_HEPTAGON's size) gave no valid polygon in its
#: first 16 candidates (docs: Model, "The Table 1 polygon, by a seeded search").
EDGE0_ANGLE = (1.0, 2.0)
#: Range of the weights of the other six angular gaps (normalised to fill the circle).
GAP_WEIGHT = (0.5, 1.5)
#: Range of the vertex radii, relative to the largest possible.
RADIUS = (0.7, 1.0)
#: Smallest exterior (turning) angle at any vertex, rad: no vertex is nearly flat.
MIN_TURN = math.radians(5.0)


def random_heptagon(key) -> tuple[Array, Array]:
    r"""A random 7-gon from the PRNG `key`, and whether it is accepted (convex).

    Vertex $k$ is drawn at angle $\varphi_k$ and radius $r_k$ about a centre:
    $\varphi_0 = 0$, $\varphi_1 = \gamma_0 \sim U$(`EDGE0_ANGLE`), and the other six
    gaps are weights $w_k \sim U$(`GAP_WEIGHT`) scaled to fill $2\pi - \gamma_0$
    (every gap $< \pi$, so the polygon is simple and counter-clockwise);
    $r_k \sim U$(`RADIUS`). The polygon is then moved and scaled so that edge 0 runs
    from $(0, 0)$ to $(L, 0)$ with $L \sim U$(`EDGE0_LENGTH`) cm, the object above it,
    as in `pushjax.PAPER_HEPTAGON`. It is accepted if it is convex with every turning
    angle at least `MIN_TURN` (then `pushjax.Polygon` and `pushjax.PushSystem(...,
    edge=0)` accept it: the centroid lies strictly inside edge 0's line).

    Pure and jittable. `key` is split into four: $\gamma_0$, the weights, the radii,
    $L$.

    **Returns** `(vertices, accepted)`: `(7, 2)` vertices in cm, counter-clockwise,
    and a boolean scalar.
    """
    k_angle, k_gaps, k_radii, k_length = jax.random.split(key, 4)
    gap0 = jax.random.uniform(k_angle, minval=EDGE0_ANGLE[0], maxval=EDGE0_ANGLE[1])
    weights = jax.random.uniform(k_gaps, (6,), minval=GAP_WEIGHT[0], maxval=GAP_WEIGHT[1])
    gaps = (2 * jnp.pi - gap0) * weights / jnp.sum(weights)
    # φ_0 = 0, φ_1 = γ_0, then the gaps; the last gap closes the circle back to φ_0.
    angles = jnp.concatenate([jnp.zeros(2), jnp.cumsum(gaps[:-1])]) + gap0 * (jnp.arange(7) > 0)
    radii = jax.random.uniform(k_radii, (7,), minval=RADIUS[0], maxval=RADIUS[1])
    points = radii[:, None] * jnp.stack([jnp.cos(angles), jnp.sin(angles)], axis=-1)
    edge = points[1] - points[0]
    chord = jnp.linalg.norm(edge)
    c, s = edge / chord
    rel = points - points[0]
    # Rotate edge 0 onto +x (by -atan2(s, c)); the interior lies on its left, y > 0.
    moved = jnp.stack([rel[:, 0] * c + rel[:, 1] * s, rel[:, 1] * c - rel[:, 0] * s], -1)
    length = jax.random.uniform(k_length, minval=EDGE0_LENGTH[0], maxval=EDGE0_LENGTH[1])
    vertices = moved * (length / chord)
    vertices = vertices.at[0].set(0.0).at[1].set(jnp.stack([length, 0.0]))
    e_in = vertices - jnp.roll(vertices, 1, axis=0)
    e_out = jnp.roll(vertices, -1, axis=0) - vertices
    cross = e_in[:, 0] * e_out[:, 1] - e_in[:, 1] * e_out[:, 0]
    turn = jnp.arctan2(cross, jnp.sum(e_in * e_out, axis=-1))
    return vertices, jnp.all(turn >= MIN_TURN)


_heptagons_of = jax.jit(jax.vmap(random_heptagon))


def _row_config(vertices, contact: str, options) -> TrialConfig:
    """`table1_config(contact, **options)` with `vertices` as the polygon."""
    config = table1_config(contact, **options)
    s = config.system
    system = PushSystem(
        Polygon(vertices, where="candidate"),
        edge=int(s.edge),
        finger_radius=float(s.finger_radius),
        support_mu=float(s.support_mu),
        contact_mu=float(s.contact_mu),
        gravity=float(s.gravity),
        mass=float(s.mass),
        support_pressure=float(s.support_pressure),
    )
    return config.replace(system=system)


@jax.jit
def _completed(configs: TrialConfig, trials) -> Array:
    """`(B,)`: whether the plant of trial b, with `configs` b, stayed valid."""
    # One vmap over (config, trial) pairs, each candidate's config repeated per trial.
    outcome = jax.vmap(lambda config, trial: plant_record(config, trial).outcome)
    return outcome(configs, trials) == PlantOutcome.COMPLETED


def table1_plant_counts(
    polygons, *, seed: int = 0, num_trials: int = 30, chunk: int = 8, **options
) -> np.ndarray:
    r"""How many of each Table 1 row's trials the plant completes, for each polygon.

    Each polygon replaces `PAPER_HEPTAGON` in `pushjax.table1_config` (edge 0, 1 cm
    disk, support friction 0.3, μ_c = 0 or inf); row `i` of `PAPER_TABLE1` gets
    `table1_trials(config, row, num_trials, fold_in(PRNGKey(seed), i))`, the trials
    `pushjax.table1` draws. A trial counts if its plant (`pushjax.plant_record`) ends
    `PlantOutcome.COMPLETED`: the contact stayed on the edge with $f_n \ge 0$ to the
    1.5 s horizon.

    The plant solves are vmapped over polygons and trials together, `chunk` polygons
    at a time (a shorter last chunk is padded; fewer than `chunk` polygons make one
    chunk of their number): one compilation per contact type and chunk size.

    **Arguments**

    - `polygons`: a sequence of `(n, 2)` vertex arrays (cm), all with the same `n`.
    - `seed`, `num_trials`: as in `pushjax.table1`.
    - `chunk`: polygons solved together.
    - `options`: `TrialConfig`'s keyword arguments (e.g. `rtol`, `atol`), as for
      `pushjax.table1_config`.

    **Returns** `(len(polygons), 6)` integer counts, one column per row of
    `PAPER_TABLE1`.
    """
    polygons = [np.asarray(p, dtype=np.float64) for p in polygons]
    if not polygons:
        raise InputError("polygons: give at least one polygon")
    if len({p.shape for p in polygons}) != 1:
        raise InputError("polygons: all must have the same number of vertices")
    chunk = max(1, min(int(chunk), len(polygons)))
    base = jax.random.PRNGKey(seed)
    counts = np.zeros((len(polygons), len(PAPER_TABLE1)), dtype=np.int64)
    for contact in ("frictionless", "rolling"):
        rows = [i for i, r in enumerate(PAPER_TABLE1) if r.contact == contact]
        for start in range(0, len(polygons), chunk):
            group = polygons[start : start + chunk]
            group += [group[-1]] * (chunk - len(group))  # pad: one shape, one compile
            configs = [_row_config(p, contact, options) for p in group]
            stacked = jax.tree.map(lambda *a: jnp.stack(a), *configs)
            trials = [
                jax.vmap(
                    lambda c, i=i: table1_trials(
                        c, PAPER_TABLE1[i], num_trials, jax.random.fold_in(base, i)
                    )
                )(stacked)
                for i in rows
            ]
            per = len(rows) * num_trials
            trials = jax.tree.map(
                lambda *a: jnp.concatenate(a, axis=1).reshape(chunk * per, *a[0].shape[2:]),
                *trials,
            )
            configs = jax.tree.map(lambda a: jnp.repeat(a, per, axis=0), stacked)
            done = np.asarray(_completed(configs, trials))
            done = done.reshape(chunk, len(rows), num_trials).sum(axis=-1)
            end = min(start + chunk, len(polygons))
            counts[start:end, rows] = done[: end - start]
    return counts


class PolygonSearchResult(NamedTuple):
    """What `search_table1_polygon` found.

    - `vertices`: `(7, 2)` the chosen polygon (cm), or `None` if none qualified.
    - `index`: its candidate index (`fold_in(PRNGKey(seed), index)`), or `None`.
    - `counts`: `(6,)` its plant-valid trials per row of `PAPER_TABLE1`, or `None`.
    - `num_generated`: candidates drawn up to and including the chosen one (all of
      them if none qualified).
    - `evaluated`: the indices of the accepted (convex) candidates whose trials ran:
      those before the chosen one, and the rest of its chunk.
    - `evaluated_counts`: `(len(evaluated), 6)` their counts.
    """

    vertices: np.ndarray | None
    index: int | None
    counts: np.ndarray | None
    num_generated: int
    evaluated: np.ndarray
    evaluated_counts: np.ndarray


def search_table1_polygon(
    seed: int = 0,
    num_candidates: int = 400,
    *,
    min_valid: int = 28,
    num_trials: int = 30,
    trial_seed: int = 0,
    chunk: int = 8,
    progress=None,
) -> PolygonSearchResult:
    """The first random 7-gon whose Table 1 pushes stay valid, in generation order.

    Candidate `k` is `random_heptagon(fold_in(PRNGKey(seed), k))`, for `k = 0, 1, ...,
    num_candidates - 1`; rejected (non-convex) ones are skipped. The accepted ones are
    evaluated in order, `chunk` at a time (`table1_plant_counts` with `trial_seed` and
    `num_trials`: the trials of `pushjax.table1(num_trials, trial_seed)`), and the
    first whose plant completes at least `min_valid` trials in every row of
    `PAPER_TABLE1` is returned. The rule is "first feasible", not "best margin": the
    result depends only on the seed and the criteria, and the search stops early.

    `progress(evaluated, found)` is called after each chunk.

    **Returns** a `PolygonSearchResult` (its `vertices` are `None` if no candidate
    qualified).
    """
    if not 0 <= min_valid <= num_trials:
        raise InputError(f"min_valid: must be in 0..{num_trials}, got {min_valid}")
    keys = jax.vmap(lambda k: jax.random.fold_in(jax.random.PRNGKey(seed), k))(
        jnp.arange(num_candidates)
    )
    vertices, accepted = map(np.asarray, _heptagons_of(keys))
    order = np.flatnonzero(accepted)
    evaluated, evaluated_counts = [], []
    for start in range(0, order.size, chunk):
        group = order[start : start + chunk]
        padded = [vertices[k] for k in group] + [vertices[group[-1]]] * (chunk - group.size)
        counts = table1_plant_counts(padded, seed=trial_seed, num_trials=num_trials, chunk=chunk)[
            : group.size
        ]  # a full chunk every time: one compilation per contact type
        evaluated += [int(k) for k in group]
        evaluated_counts += list(counts)
        feasible = np.flatnonzero(np.all(counts >= min_valid, axis=1))
        if progress is not None:
            progress(len(evaluated), bool(feasible.size))
        if feasible.size:
            k = int(group[feasible[0]])
            return PolygonSearchResult(
                vertices=vertices[k],
                index=k,
                counts=counts[feasible[0]],
                num_generated=k + 1,
                evaluated=np.asarray(evaluated),
                evaluated_counts=np.asarray(evaluated_counts),
            )
    return PolygonSearchResult(
        vertices=None,
        index=None,
        counts=None,
        num_generated=int(num_candidates),
        evaluated=np.asarray(evaluated, dtype=int),
        evaluated_counts=np.asarray(evaluated_counts, dtype=np.int64).reshape(-1, 6),
    )
