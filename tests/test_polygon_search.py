"""The Table 1 polygon: its search, its generator, and its plant-valid counts.

`pushjax.TABLE1_HEPTAGON` claims (its docstring) that `random_heptagon` made it from
seed 0 at candidate index 0, that it is a convex 7-gon with edge 0 at least 6 cm long,
and that on Table 1's trials its plant stays valid in 30, 30, 30, 30, 30, 29 of 30
trials per row (at least 28, the search's criterion), against 30, 8, 29, 28, 2, 6 for
`PAPER_HEPTAGON`.

Those counts are checked here against `pushjax.simulate` (through `simulate_batch`,
one push from the 30 initial states of a row): the event-driven simulator, with mode
switching and its events located by root finding, a solve independent of the per-trial
plant path (`pushjax.plant_record`, which has no root finder and ends a push at the
end of the step in which a validity condition fails). Every trial of every row, on both
polygons, must end the same way in both, and at the same time to within a step. The
search's own code (`pushjax.table1_plant_counts`, vmapped over stacked systems) is not
run: its compilation alone would take about as long as this file's tests;
`benchmarks/polygon_search.py` checks it against the per-trial path side by side.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pushjax
from pushjax import PAPER_HEPTAGON, PAPER_TABLE1, TABLE1_HEPTAGON, PlantOutcome

SEED, INDEX = 0, 0
# Plant-valid trials (of 30) per row of PAPER_TABLE1, as TABLE1_HEPTAGON's docstring
# states them: the claim under test, checked against `pushjax.simulate`.
CLAIMED_COUNTS = {
    "TABLE1_HEPTAGON": [30, 30, 30, 30, 30, 29],
    "PAPER_HEPTAGON": [30, 8, 29, 28, 2, 6],
}
POLYGONS = {"TABLE1_HEPTAGON": TABLE1_HEPTAGON, "PAPER_HEPTAGON": PAPER_HEPTAGON}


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


@jax.jit
def _records(config, trials):
    return jax.vmap(lambda trial: pushjax.plant_record(config, trial))(trials)


@pytest.fixture(scope="module")
def outcomes():
    """Per polygon and row: the plant's records of the 30 trials, and `pushjax.simulate`
    of the same push from the same initial states (the plant's state at t = 0, with
    v_T from no slip in rolling contact). Two compilations of the plant (one per contact
    type) and one of the simulation, shared by all 12 rows."""
    found = {}
    for name, vertices in POLYGONS.items():
        for i in range(len(PAPER_TABLE1)):
            config, trials = _row(vertices, i)
            record = jax.tree.map(np.asarray, _records(config, trials))
            push = jax.tree.map(lambda a: a[0], trials.push)  # one push per row
            traj = pushjax.simulate_batch(
                config.system, push, record.states[:, 0], config.duration, num_samples=2
            )
            found[name, i] = (record, jax.tree.map(np.asarray, traj))
    return found


@pytest.mark.slow
@pytest.mark.parametrize("name", list(POLYGONS))
def test_plant_ends_as_the_simulation_does(outcomes, name):
    """Each trial's plant ends as `pushjax.simulate` of the same push and initial state
    does: the same outcome, and at the end of the step in which the simulation's event
    falls (the plant has no root finder; its steps are a few ms)."""
    for i in range(len(PAPER_TABLE1)):
        record, traj = outcomes[name, i]
        plant = [PlantOutcome(int(o)).name for o in record.outcome]
        simulated = [pushjax.Outcome(int(o)).name for o in traj.outcome]
        assert plant == simulated, (name, i)
        lag = record.end_time - traj.end_time
        assert np.all(lag >= -1e-9) and np.all(lag < 0.02), (name, i, lag)


@pytest.mark.slow
@pytest.mark.parametrize("name", list(POLYGONS))
def test_plant_valid_counts_are_those_claimed(outcomes, name):
    """The docstring's counts, from the simulation's outcomes (trials that ran the whole
    push); on TABLE1_HEPTAGON they meet the search's criterion, 28 of 30 in every row."""
    counts = [
        int(np.sum(outcomes[name, i][1].outcome == pushjax.Outcome.COMPLETED))
        for i in range(len(PAPER_TABLE1))
    ]
    assert counts == CLAIMED_COUNTS[name]
    if name == "TABLE1_HEPTAGON":
        assert min(counts) >= 28
    else:
        # The paper's heptagon: row 1 (frictionless) mostly leaves the edge, row 4
        # (rolling) mostly separates, so the comparison above covers both events.
        for i, ending in [(1, pushjax.Outcome.LEFT_EDGE), (4, pushjax.Outcome.SEPARATED)]:
            assert np.sum(outcomes[name, i][1].outcome == ending) >= 20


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
