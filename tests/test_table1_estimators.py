"""Table 1 with any estimator under sensor noise: the accuracy columns and their bound.

- `crlb_u` of a trial against the Cramér–Rao bound built from central finite
  differences of the event-driven simulator (`pushjax.simulate`), no autodiff.
- `accuracy_summary` against the same sums written out in NumPy.
- The rows `table1` writes for the MLE, the EKF and GHO: their accuracy columns
  against the per-trial results written out.
- The estimators by name, the unknown edge and the object options of the CLI, with
  bad combinations exiting 2 with one line.

One `table1` run (`noisy_row`: one rolling row, one trial, 0.2 s, the three
estimators) serves the bound and the rows, so the MLE's trial compiles once.
"""

import math

import jax
import numpy as np
import pytest

import pushjax
from pushjax._cli._main import main
from pushjax._experiments._scoring import accuracy_summary

SENSOR = pushjax.AngleSensor(rate=2000.0, noise=0.5)


def _simulated_s(system, push, u0, s0, duration, num):
    x0 = pushjax.initial_state(system, push, contact=u0, normal_angle=s0 / system.finger_radius)
    traj = pushjax.simulate(system, push, x0, duration, num_samples=num, rtol=1e-12, atol=1e-12)
    assert bool(np.all(traj.valid))
    return np.asarray(traj.s), np.asarray(traj.u)


DURATION = 0.2
ROW = pushjax.PAPER_TABLE1[4]  # rolling, a_F = 10, λ = 10
Z95 = 1.959963984540054  # the two-sided 95% normal quantile


@pytest.fixture(scope="module")
def noisy_row():
    """`table1` of `ROW`, one trial, under `SENSOR` for `DURATION`, for the MLE, the EKF
    and GHO (damped), and the trial itself (`rows=[ROW]`: its key is `fold_in(0, 0)`)."""
    records, raw = pushjax.table1(
        1,
        0,
        estimators=("mle", "ekf", "gho"),
        inverses=("damped",),
        contacts=("rolling",),
        rows=[ROW],
        sensor=SENSOR,
        duration=DURATION,
    )
    config = pushjax.table1_config("rolling", sensor=SENSOR, duration=DURATION)
    trials = pushjax.table1_trials(config, ROW, 1, jax.random.fold_in(jax.random.PRNGKey(0), 0))
    return config, trials, records, raw


def test_trial_crlb_matches_finite_differences_of_the_simulator(noisy_row):
    config, trials, _, raw = noisy_row
    result = raw[(0, "mle", "plain")]
    assert bool(result.plant_valid[0])
    push = jax.tree.map(lambda a: a[0], trials.push)
    u0 = float(trials.state0[0, 1])
    s0 = float(trials.state0[0, 0])
    # The trial table1 ran is the one rebuilt here: its plant starts at (s0, u0).
    assert float(result.s[0, 0]) == pytest.approx(s0, abs=1e-12)
    assert float(result.u[0, 0]) == pytest.approx(u0, abs=1e-12)
    num = SENSOR.num_samples(DURATION)
    h = 1e-5
    cols, ends = [], []
    for du, ds in [(h, 0.0), (0.0, h)]:
        s_p, u_p = _simulated_s(config.system, push, u0 + du, s0 + ds, DURATION, num)
        s_m, u_m = _simulated_s(config.system, push, u0 - du, s0 - ds, DURATION, num)
        cols.append((s_p - s_m) / (2 * h))
        ends.append((u_p[-1] - u_m[-1]) / (2 * h))
    J = np.stack(cols, axis=1)  # ∂s(t_i)/∂(u0, s0), cm/cm
    sigma = math.radians(0.5) * float(config.system.finger_radius)
    fisher = J.T @ J / sigma**2
    g = np.array(ends)
    bound = math.sqrt(g @ np.linalg.solve(fisher, g))
    np.testing.assert_allclose(float(result.crlb_u[0]), bound, rtol=2e-3)
    # The MLE's own interval and error are of the bound's size.
    last = int(np.sum(result.valid[0])) - 1
    assert 0.5 * bound < float(result.u_hat_std[0, last]) < 2.0 * bound


def test_accuracy_summary_is_the_written_out_sums():
    rng = np.random.default_rng(0)
    n, k = 7, 5
    valid = np.ones((n, k), bool)
    valid[2, 3:] = False
    result = pushjax.TrialResult(
        *[np.zeros((n, k)) for _ in range(10)],
        outcome=np.zeros(n, int),
        converged=np.ones(n, bool),
        convergence_time=np.zeros(n),
        final_error=np.abs(rng.normal(size=n)),
        rms_error=np.zeros(n),
        end_time=np.ones(n),
        cone_broken=np.zeros(n, bool),
        status=np.zeros(n, int),
        flags=np.zeros(n, int),
        num_steps=np.zeros(n, int),
        u_hat_std=np.abs(rng.normal(size=(n, k))),
        crlb_u=np.abs(rng.normal(size=n)),
        plant_valid=np.array([1, 1, 0, 1, 1, 0, 1], bool),
        edge=np.zeros(n, int),
    )._replace(valid=valid)
    got = accuracy_summary(result)
    keep = result.plant_valid
    last = valid.sum(axis=1) - 1
    std = result.u_hat_std[np.arange(n), last]
    assert got["plant_valid"] == 5
    assert got["rmse_u"] == pytest.approx(math.sqrt(np.mean(result.final_error[keep] ** 2)))
    assert got["crlb_u"] == pytest.approx(math.sqrt(np.mean(result.crlb_u[keep] ** 2)))
    covered = result.final_error[keep] <= 1.959963984540054 * std[keep]
    assert got["coverage"] == pytest.approx(covered.mean())
    no_std = result._replace(u_hat_std=np.full((n, k), np.inf))
    assert accuracy_summary(no_std)["coverage"] is None


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--estimator", "gho", "--edge", "auto"], "edge: 'auto'"),
        (["--scenario", "missing.toml"], "missing.toml"),
    ],
)
def test_cli_bad_estimator_options_exit_2_with_one_line(argv, message, capsys):
    code = main(["table1", "--trials", "1", "--contact", "rolling", *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len([line for line in err if not line.startswith("[table1]")]) == 1
    assert message in err[-1]


def test_table1_rows_report_accuracy_for_every_estimator(noisy_row):
    """Each estimator's row holds its trial's accuracy, written out from the trial's
    trajectories: `rmse_u` is |û - u| at the last valid sample (one trial: the RMS of
    one error), `crlb_u` the trial's bound, the same for all three (the same trial and
    readings), and `coverage` whether û ± 1.96 σ̂ holds u there (None for GHO, which
    gives no σ̂).

    With one trial `coverage` is 0 or 1: this checks what the column is, not that the
    intervals cover 95% of the time. A two-sided binomial test of that needs P(all
    covered) = 0.95ⁿ below its false-alarm rate, n ≈ 150 trials for 1e-3, far more than
    this file can afford."""
    _, _, records, raw = noisy_row
    assert [r["estimator"] for r in records] == ["ekf", "gho", "mle"]
    bounds = set()
    for rec in records:
        res = raw[(0, rec["estimator"], "damped" if rec["estimator"] == "gho" else "plain")]
        assert rec["plant_valid"] == 1 and bool(res.plant_valid[0])
        last = int(np.sum(res.valid[0])) - 1
        assert last > 0
        error = abs(float(res.u_hat[0, last]) - float(res.u[0, last]))
        assert math.isfinite(error) and error > 0
        assert rec["rmse_u"] == pytest.approx(error, rel=1e-12)
        assert rec["crlb_u"] == pytest.approx(float(res.crlb_u[0]), rel=1e-12)
        assert rec["crlb_u"] > 0 and math.isfinite(rec["crlb_u"])
        bounds.add(round(rec["crlb_u"], 12))
        std = float(res.u_hat_std[0, last])
        if rec["estimator"] == "gho":
            assert math.isinf(std) and rec["coverage"] is None
        else:
            assert 0 < std < math.inf
            assert rec["coverage"] == float(error <= Z95 * std)
    # The same trial and readings for all: the bound is the same number.
    assert len(bounds) == 1
