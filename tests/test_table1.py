"""Observer trials end to end: zero gain, convergence rate, outcomes, sharding, the CLI.

Compilation dominates, so the tests share compiled programs. `run_trials` compiles one
program per config (its static fields: contact, inverse, horizon, tolerances) and
number of trials per block (on CPU, the batch itself when under 64 trials):

- rolling, plain inverse, 8 trials: compiled by the first test, the CLI's
  `table1 --contact rolling --trials 2` (4 rolling rows of 2), and reused by the
  `rolling` fixture (8 trials) and by `table1(8)`'s rolling row in the concurrency test;
- frictionless, plain, 8 trials: the `frictionless` fixture and the concurrency test's
  frictionless row;
- the vmapped blocks (`vectorize=True`), which are their own program;
- `PAPER_HEPTAGON`, frictionless, damped inverse, 4 trials: one batch (`paper_damped`)
  for the escaping estimate and the initial contact off the edge.
"""

import json
import math
import textwrap
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pushjax
from pushjax._cli import main
from tests.fresh_process import run_json

# Trial 0: zero gain from a 0.4 cm error. Trials 1-7: small errors from random points.
SMALL_ERRORS = [0.04, -0.04, 0.05, -0.05, 0.03, -0.03, 0.045]


def _batch(contact, seed):
    config = pushjax.table1_config(contact)
    rng = np.random.default_rng(seed)
    u0 = np.concatenate([[0.3], rng.uniform(-1.0, 1.0, size=7)])
    u_hat0 = u0 + np.array([0.4, *SMALL_ERRORS])
    lam = np.array([0.0] + [10.0] * 7)
    push = pushjax.Push([0.0, 5.0], [[0.5, 0.0, 0.0]])
    pushes = jax.tree.map(lambda a: jnp.broadcast_to(a, (8, *a.shape)), push)
    keys = np.zeros((8, 2), np.uint32)
    trials = pushjax.make_trials(config, pushes, u0, u_hat0, lam, keys)
    return config, push, trials, pushjax.run_trials(config, trials)


@pytest.fixture(scope="module")
def rolling():
    return _batch("rolling", 0)


@pytest.fixture(scope="module")
def frictionless():
    return _batch("frictionless", 1)


def _timed_cli(argv, capsys):
    """`main(argv)` with `--json`: its document and the wall time the test measured."""
    start = time.perf_counter()
    rc = main([*argv, "--json"])
    outer = time.perf_counter() - start
    assert rc == 0
    return json.loads(capsys.readouterr().out), outer


def test_cli_table1_json_files_and_timing(tmp_path, capsys):
    """`pushjax table1 --json`: rows, files, and a compile time that is the first call's.

    The first test of the file, so its first call traces and compiles (or loads from
    the persistent cache) the rolling program; the second, identical call finds it in
    memory. `pushjax._cli._timing` claims that `compile_s` is the time spent tracing,
    lowering and compiling and `run_s` the rest of `wall_s`, the time of the `table1`
    call inside `main`. Checked against what the test measures itself: `wall_s` within
    the time around `main`; the second call's rows equal the first's (the same trials);
    its `compile_s` next to nothing; and the first call's extra time is compiling.
    """
    argv = ["table1", "--contact", "rolling", "--trials", "2"]
    first, outer1 = _timed_cli([*argv, "--out", str(tmp_path)], capsys)
    second, outer2 = _timed_cli(argv, capsys)
    assert len(first["rows"]) == 4
    keys = {"contact", "a_F", "lambda", "estimator", "tests", "successes", "mean_time"}
    keys |= {"left_edge", "separated", "cone_broken", "singular", "near_singular", "diverged"}
    for row in first["rows"]:
        assert keys <= set(row)
        assert row["contact"] == "rolling" and row["estimator"] == "gho" and row["tests"] == 2
    assert {"choices", "settings"} <= set(first)
    for name in ("table1.csv", "table1.json", "table1.png"):
        assert (tmp_path / name).stat().st_size > 0
    assert json.loads((tmp_path / "table1.json").read_text())["rows"] == first["rows"]
    assert second["rows"] == first["rows"]
    # `wall_s` is a part of the time around `main`, which also parses and prints.
    assert 0 < first["wall_s"] <= outer1 and 0 < second["wall_s"] <= outer2
    # Measured on 2 busy cores (load 7): first call compile_s 52.4 s of wall_s 53.5 s
    # (run_s 1.07 s); the next two calls compile_s 0.0, run_s 0.56 and 0.64 s. With the
    # persistent cache warm the first compile_s is the tracing and loading, seconds.
    # The second call compiles nothing (a retrace would be a regression of its own):
    # below a tenth of the first call's.
    assert first["compile_s"] > 0
    assert second["compile_s"] <= 0.1 * first["compile_s"]
    # The first call did the second's work plus compiling, so its extra wall time is
    # compiling, which `compile_s` must hold: at least half of it (the rest of the
    # measured 1.07 - 0.6 s is first-call work outside JAX's compile events, and load
    # noise). A listener that missed the compile events fails this.
    assert first["compile_s"] >= 0.5 * (first["wall_s"] - second["wall_s"])
    # And `compile_s` leaves the running in `run_s`: the same trials ran in the first
    # call, so its `run_s` is at least a quarter of the second's (measured: 1.9 times
    # it; a quarter allows for the load changing between the calls). Intervals counted
    # twice, or running counted as compiling, would leave `run_s` near 0.
    assert first["run_s"] >= 0.25 * second["run_s"]


def _open_loop(config, push, trials, result, i):
    x0 = np.asarray(trials.estimate0[i])
    if config.order == 3:  # rolling: v_T from no slip, as initial_state does
        x0 = np.asarray(pushjax.initial_state(config.system, push, x0[1], math.pi / 2))
    traj = pushjax.simulate(config.system, push, jnp.asarray(x0), 1.5, num_samples=1501)
    valid = np.asarray(traj.valid) & np.asarray(result.valid[i])
    return traj, valid


@pytest.mark.parametrize("variant", ["rolling", "frictionless"])
def test_zero_gain_reproduces_the_open_loop_simulation(variant, request):
    config, push, trials, result = request.getfixturevalue(variant)
    traj, valid = _open_loop(config, push, trials, result, 0)
    assert valid.sum() > 100
    for mine, ref in [
        (result.u_hat[0], traj.u),
        (result.omega_hat[0], traj.omega),
        (result.v_T_hat[0], traj.v_T),
        (result.s_hat[0], traj.s),
    ]:
        np.testing.assert_allclose(np.asarray(mine)[valid], np.asarray(ref)[valid], atol=1e-6)
    assert int(result.flags[0]) & int(pushjax.GHOStatus.FAILED) == 0
    # The plant part of the same solve reproduces `simulate` from the true state. The
    # trial solves at rtol = atol = 1e-8 (simulate at 1e-10) over O(10) cm and 1.5 s:
    # errors of order 1e-7, so 1e-6 is the solver tolerance with a margin of 10.
    x0 = np.asarray(trials.state0[0])
    if config.order == 3:
        x0 = np.asarray(pushjax.initial_state(config.system, push, x0[1], math.pi / 2))
    plant = pushjax.simulate(config.system, push, jnp.asarray(x0), 1.5, num_samples=1501)
    valid = np.asarray(plant.valid) & np.asarray(result.valid[0])
    assert valid.sum() > 100
    for mine, ref in [
        (result.u[0], plant.u),
        (result.omega[0], plant.omega),
        (result.v_T[0], plant.v_T),
        (result.s[0], plant.s),
    ]:
        np.testing.assert_allclose(np.asarray(mine)[valid], np.asarray(ref)[valid], atol=1e-6)


def _decay_rates(result, window=(0.02, 0.4)):
    """Per-trial decay rate of the error envelope max|û - u| over [t, t + 20 ms]."""
    t = np.asarray(result.t[0])
    rates = []
    for i in range(1, 8):
        err = np.abs(np.asarray(result.u_hat[i]) - np.asarray(result.u[i]))
        valid = np.asarray(result.valid[i])

        def envelope(t0):
            sel = (t >= t0) & (t <= t0 + 0.02) & valid
            return err[sel].max() if sel.any() else np.nan

        e0, e1 = envelope(window[0]), envelope(window[1])
        if np.isfinite(e0) and np.isfinite(e1) and e1 > 0:
            rates.append(math.log(e0 / e1) / (window[1] - window[0]))
    return np.array(rates)


@pytest.mark.parametrize("variant", ["rolling", "frictionless"])
def test_small_errors_decay_at_least_at_the_theory_rate(variant, request):
    # GHO (1992), Theorem 4 of the paper: |x̂ - x| <= k(λ) exp(-λ t / 3) |x̂(0) - x(0)|.
    # Over the trials (different u₀ and error signs), the mean rate minus six standard
    # errors must beat λ/3: a statistical bound, not one lucky draw.
    _, _, _, result = request.getfixturevalue(variant)
    rates = _decay_rates(result)
    assert rates.size >= 5
    lam = 10.0
    bound = rates.mean() - 6.0 * rates.std(ddof=1) / math.sqrt(rates.size)
    assert bound > lam / 3, rates


def test_outcomes_are_exclusive_and_counted(rolling):
    _, _, _, result = rolling
    summary = pushjax.row_summary(result)
    outcome_keys = ["successes", "diverged", "left_edge", "separated", "singular", "failed"]
    assert sum(summary[k] for k in outcome_keys) == summary["tests"] == 8
    conv = np.asarray(result.converged)
    assert np.all(np.isfinite(np.asarray(result.convergence_time)[conv]))
    assert np.all(np.isinf(np.asarray(result.convergence_time)[~conv]))
    for name in ("u_hat", "omega_hat", "v_T_hat", "u", "omega"):
        assert np.all(np.isfinite(np.asarray(getattr(result, name))))


_SHARDED = textwrap.dedent(
    """
    import json, sys
    import jax, jax.numpy as jnp, numpy as np
    import pushjax
    sys.path.insert(0, {tests!r})
    from test_table1 import _batch
    assert len(jax.devices()) == 4, jax.devices()
    config, push, trials, result = _batch("rolling", 0)
    print(json.dumps({{k: np.asarray(getattr(result, k)).tolist() for k in
        ("outcome", "convergence_time", "u_hat", "final_error", "num_steps")}}))
    """
)


def test_sharded_run_matches_one_device(rolling):
    _, _, _, result = rolling
    sharded = run_json(_SHARDED, devices=4)
    np.testing.assert_array_equal(sharded["outcome"], np.asarray(result.outcome))
    np.testing.assert_array_equal(sharded["num_steps"], np.asarray(result.num_steps))
    np.testing.assert_allclose(sharded["u_hat"], np.asarray(result.u_hat), rtol=0, atol=1e-10)
    ct = np.asarray(result.convergence_time)
    np.testing.assert_allclose(np.asarray(sharded["convergence_time"], float), ct, atol=1e-10)


def test_vmapped_blocks_match_trials_run_one_after_another(rolling):
    """`run_trials(vectorize=True)` (vmapped blocks, the accelerators' default) against
    the CPU default (`lax.map`, one trial after another): the same trials, the same
    outcomes and steps, times and estimates to round-off."""
    config, _, trials, result = rolling
    vmapped = pushjax.run_trials(config, trials, block=4, vectorize=True)
    np.testing.assert_array_equal(vmapped.outcome, np.asarray(result.outcome))
    np.testing.assert_array_equal(vmapped.num_steps, np.asarray(result.num_steps))
    np.testing.assert_allclose(vmapped.u_hat, np.asarray(result.u_hat), rtol=0, atol=1e-10)
    ct, vt = np.asarray(result.convergence_time), np.asarray(vmapped.convergence_time)
    np.testing.assert_allclose(vt, ct, rtol=0, atol=1e-10)


def test_concurrent_batches_give_the_rows_of_one_at_a_time(rolling, frictionless):
    """`table1(concurrent=2)` runs its batches from two threads: bit-identical rows.

    8 trials per row, one frictionless and one rolling row: the two batches have the
    fixtures' configs and shapes, so they run the programs compiled already."""
    rows = [pushjax.PAPER_TABLE1[0], pushjax.PAPER_TABLE1[2]]
    one, raw_one = pushjax.table1(8, rows=rows, concurrent=1)
    two, raw_two = pushjax.table1(8, rows=rows, concurrent=2)
    assert one == two
    assert [r["contact"] for r in one] == ["frictionless", "rolling"]
    for key, res in raw_one.items():
        for name in ("u_hat", "outcome", "convergence_time", "num_steps"):
            np.testing.assert_array_equal(getattr(raw_two[key], name), getattr(res, name))


@pytest.mark.parametrize(
    "argv, message",
    [
        (["table1", "--trials", "0"], "--trials"),
        (["table1", "--noise", "-1"], "--noise"),
        (["table1", "--rtol", "0"], "--rtol"),
        (["table1", "--estimator", "kalman"], "invalid choice"),
        (["figure1", "--u0", "9"], "--u0"),
    ],
)
def test_cli_bad_options_exit_2_with_one_line(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err and err.startswith("pushjax")


def test_cli_figure1_writes_the_figures(tmp_path, capsys):
    """`pushjax figure1` (short horizon): both figures and a summary consistent with the
    requested initial error, in the folder asked for."""
    out = tmp_path / "fig"
    assert main(["figure1", "--duration", "0.2", "--error", "2.0", "--out", str(out)]) == 0
    for name in ("figure1.png", "figure4.png", "figure1.json"):
        assert (out / name).stat().st_size > 0
    summary = json.loads((out / "figure1.json").read_text())
    assert summary["contact"] == "rolling" and summary["duration"] == 0.2
    assert abs(summary["u_hat0"] - summary["u0"] - 2.0) < 1e-12
    assert summary["outcome"] in {o.label for o in pushjax.TrialOutcome}
    assert math.isfinite(summary["final_error"])


@pytest.fixture(scope="module")
def paper_damped():
    """Damped frictionless GHO on `PAPER_HEPTAGON` (ρ = 2.45 cm, its fold at u = ±ρ inside
    edge 0), one batch of 4 trials `(u₀, û₀)`: an estimate across the fold (a Table 1
    trial), its neighbour 0.4 cm off, a true contact half a cm past the edge's end, and
    a valid trial."""
    paper = pushjax.PushSystem(pushjax.PAPER_HEPTAGON, edge=0, finger_radius=1.0, support_mu=0.3)
    config = pushjax.table1_config("frictionless", paper, inverse="damped")
    push = pushjax.Push([0.0, 5.0], [[0.5, 0.0, 0.0]])
    pushes = jax.tree.map(lambda a: jnp.broadcast_to(a, (4, *a.shape)), push)
    off = float(config.system.u_hi) + 0.5
    u0 = np.array([1.9955111, 0.3, off, 0.5])
    u_hat0 = np.array([-1.92821557, 0.7, 0.4, 0.45])
    trials = pushjax.make_trials(
        config, pushes, u0, u_hat0, np.full(4, 10.0), np.zeros((4, 2), np.uint32)
    )
    return config, jax.tree.map(np.asarray, pushjax.run_trials(config, trials))


def test_an_escaping_estimate_is_stopped_and_diverged(paper_damped):
    """From û₀ on the far side of the fold (u₀ = 2.0, û₀ = -1.93) û runs off the edge in
    ~70 ms. The observer is stopped once û is `ESCAPE_EDGES` edge lengths beyond the
    edge: `diverged` with the `escaped` flag, all numbers finite, while its neighbour
    in the same batch (0.4 cm off) converges."""
    config, result = paper_damped
    assert result.outcome[0] == pushjax.TrialOutcome.DIVERGED
    assert result.flags[0] & pushjax.GHOStatus.ESCAPED
    assert not result.flags[0] & pushjax.GHOStatus.FAILED
    system = config.system
    length = float(system.u_hi - system.u_lo)
    valid = result.valid[0]
    # Stopped soon after crossing the bound, long before the horizon.
    assert np.max(np.abs(result.u_hat[0][valid])) < (1 + pushjax.ESCAPE_EDGES) * length + 1.0
    assert result.end_time[0] < 0.2
    assert result.outcome[1] == pushjax.TrialOutcome.CONVERGED
    assert not result.flags[1] & pushjax.GHOStatus.ESCAPED
    for leaf in jax.tree.leaves(result):
        if np.issubdtype(leaf.dtype, np.floating):
            assert not np.any(np.isnan(leaf))


def test_an_initial_contact_off_the_edge_is_its_own_outcome(paper_damped):
    """A true initial contact off the edge is `INVALID_INITIAL` (it was once reported as
    `SEPARATED`, which it is not), beside a valid trial in the same batch."""
    _, result = paper_damped
    assert result.outcome[2] == pushjax.TrialOutcome.INVALID_INITIAL
    assert result.outcome[3] != pushjax.TrialOutcome.INVALID_INITIAL
    assert np.all(np.isfinite(result.u_hat)) and np.all(np.isfinite(result.u))
    off_edge = jax.tree.map(lambda a: a[2:], result)
    summary = pushjax.row_summary(off_edge)
    assert summary["invalid_initial"] == 1 and summary["separated"] == 0
