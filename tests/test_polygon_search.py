"""The Table 1 polygon: its search, its generator, and its plant-valid counts.

`pushjax.TABLE1_HEPTAGON` claims (its docstring) that `random_heptagon` made it from
seed 0 at candidate index 0, that it is a convex 7-gon with edge 0 at least 6 cm long,
and that on Table 1's trials its plant stays valid in the counts below. The counts are
recomputed here through the public per-trial path (`pushjax.plant_record`, vmapped
over the trials of one system), not through the search's code, which vmaps over
stacked systems (`pushjax.table1_plant_counts`; its counts are those stated, and
`benchmarks/polygon_search.py` checks it against this path side by side: its
compilation alone would take about as long as this file's tests).

The same per-trial path ends each push at the first of its validity conditions to
fail; on the paper's heptagon most pushes leave the edge or separate, and those
outcomes and times are checked against `pushjax.simulate` (root-found events).
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pushjax
from pushjax import PAPER_HEPTAGON, PAPER_TABLE1, TABLE1_HEPTAGON, PlantOutcome

SEED, INDEX = 0, 0
# Plant-valid trials (of 30) per row of PAPER_TABLE1, as the docstring states them.
TABLE1_COUNTS = [30, 30, 30, 30, 30, 29]
PAPER_COUNTS = [30, 8, 29, 28, 2, 6]


def _turns(v):
    """The exterior angle at each vertex (rad), positive for a left turn."""
    e = np.roll(v, -1, axis=0) - v
    e_next = np.roll(e, -1, axis=0)
    cross = e[:, 0] * e_next[:, 1] - e[:, 1] * e_next[:, 0]
    return np.arctan2(cross, np.sum(e * e_next, axis=1))


def _convex_ccw(v):
    """Every turn is to the left, and the turns add up to one revolution."""
    turns = _turns(v)
    return bool(np.all(turns > 0)) and math.isclose(turns.sum(), 2 * math.pi)


def test_table1_heptagon_is_a_convex_heptagon_with_a_long_edge_0():
    v = np.asarray(TABLE1_HEPTAGON, dtype=float)
    assert v.shape == (7, 2)
    assert _convex_ccw(v)
    assert np.linalg.norm(v[1] - v[0]) >= 6.0
    system = pushjax.PushSystem(TABLE1_HEPTAGON, edge=0)
    assert float(system.u_hi - system.u_lo) >= 6.0
    assert float(system.d) > 0
    assert float(system.polygon.orientation) == 1.0


def test_generator_reproduces_the_constant():
    key = jax.random.fold_in(jax.random.PRNGKey(SEED), INDEX)
    vertices, accepted = jax.jit(pushjax.random_heptagon)(key)
    assert bool(accepted)
    np.testing.assert_allclose(np.asarray(vertices), TABLE1_HEPTAGON, rtol=0, atol=1e-12)


def test_accepted_candidates_are_valid_convex_heptagons():
    keys = jax.random.split(jax.random.PRNGKey(1), 64)
    vertices, accepted = map(np.asarray, jax.jit(jax.vmap(pushjax.random_heptagon))(keys))
    assert 0 < accepted.sum() < accepted.size  # the rule rejects some, and accepts some
    for v, ok in zip(vertices, accepted, strict=True):
        # The rule: convex, and no vertex turns by less than 5 degrees.
        assert ok == (_convex_ccw(v) and _turns(v).min() >= math.radians(5.0))
        if ok:
            np.testing.assert_array_equal(v[0], [0.0, 0.0])
            assert v[1, 1] == 0.0 and 6.0 <= v[1, 0] <= 8.0
    for v in vertices[accepted][:8]:  # (constructing a PushSystem is the slow part)
        assert float(pushjax.PushSystem(v, edge=0).d) > 0  # it validates, too


def test_search_rejects_a_bad_criterion():
    with pytest.raises(pushjax.InputError, match="min_valid"):
        pushjax.search_table1_polygon(min_valid=31)


def _row(vertices, i):
    """Row `i` of Table 1 on the polygon: its config and its 30 trials."""
    row = PAPER_TABLE1[i]
    mu_c = 0.0 if row.contact == "frictionless" else math.inf
    system = pushjax.PushSystem(
        vertices, edge=0, finger_radius=1.0, support_mu=0.3, contact_mu=mu_c
    )
    config = pushjax.TrialConfig(system, contact=row.contact)
    trials = pushjax.table1_trials(config, row, 30, jax.random.fold_in(jax.random.PRNGKey(0), i))
    return config, trials


def _plant_counts(vertices):
    """Plant-valid trials per row, one system at a time, through `plant_record`."""
    counts = []
    for i in range(len(PAPER_TABLE1)):
        outcome = _records(*_row(vertices, i)).outcome
        counts.append(int(np.sum(np.asarray(outcome) == PlantOutcome.COMPLETED)))
    return counts


@jax.jit
def _records(config, trials):
    return jax.vmap(lambda trial: pushjax.plant_record(config, trial))(trials)


@pytest.mark.slow
def test_plant_counts_meet_the_criteria_and_match_the_search():
    """Two compilations (one per contact type), shared by both polygons."""
    table1 = _plant_counts(TABLE1_HEPTAGON)
    assert min(table1) >= 28
    assert table1 == TABLE1_COUNTS
    assert _plant_counts(PAPER_HEPTAGON) == PAPER_COUNTS


def test_stacked_trials_equal_one_system_trials():
    """The search draws each row's trials for stacked systems; they are Table 1's."""
    row = PAPER_TABLE1[4]
    key = jax.random.fold_in(jax.random.PRNGKey(0), 4)
    configs = [
        pushjax.TrialConfig(pushjax.PushSystem(v, contact_mu=math.inf), contact="rolling")
        for v in (TABLE1_HEPTAGON, PAPER_HEPTAGON)
    ]
    stacked = jax.tree.map(lambda *a: jnp.stack(a), *configs)
    both = jax.vmap(lambda c: pushjax.table1_trials(c, row, 30, key))(stacked)
    for k, config in enumerate(configs):
        one = pushjax.table1_trials(config, row, 30, key)
        for a, b in zip(jax.tree.leaves(one), jax.tree.leaves(both), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b)[k])


@pytest.mark.parametrize("i", [1, 4])
def test_plant_ends_as_the_simulation_does(i):
    """On the paper's heptagon, row 1 (frictionless) mostly leaves the edge and row 4
    (rolling) mostly separates. Each trial's plant ends as `pushjax.simulate` of the
    same push and initial state does (an independent solve: mode switching, the events
    located by bisection): the same outcome, and at the end of the step in which the
    simulation's event falls (the plant has no root finder; its steps are a few ms)."""
    config, trials = _row(PAPER_HEPTAGON, i)
    record = jax.tree.map(np.asarray, _records(config, trials))
    outcomes, ends = [], []
    for k in range(30):
        push = jax.tree.map(lambda a, k=k: a[k], trials.push)
        x0 = jnp.asarray(record.states[k, 0])
        traj = pushjax.simulate(config.system, push, x0, config.duration, num_samples=2)
        outcomes.append(pushjax.Outcome(int(traj.outcome)).name)
        ends.append(float(traj.end_time))
    names = [PlantOutcome(int(o)).name for o in record.outcome]
    assert names == outcomes
    ending = {1: "LEFT_EDGE", 4: "SEPARATED"}[i]
    assert names.count(ending) >= 20
    lag = record.end_time - np.array(ends)
    assert np.all(lag >= -1e-9) and np.all(lag < 0.02), lag
