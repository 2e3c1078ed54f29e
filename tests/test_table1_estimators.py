"""Table 1 with any estimator under sensor noise: the accuracy columns and their bound.

- `crlb_u` of a trial against the Cramér–Rao bound built from central finite
  differences of the event-driven simulator (`pushjax.simulate`), no autodiff.
- `accuracy_summary` against the same sums written out in NumPy.
- The estimators by name, the unknown edge and the object options of the CLI, with
  bad combinations exiting 2 with one line.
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


def test_trial_crlb_matches_finite_differences_of_the_simulator():
    duration = 0.2
    config = pushjax.table1_config("rolling", sensor=SENSOR, duration=duration)
    row = pushjax.PAPER_TABLE1[4]  # rolling, a_F = 10
    trials = pushjax.table1_trials(config, row, 1, jax.random.PRNGKey(4))
    result = pushjax.run_trials(
        config.replace(
            estimator=pushjax.MLEEstimator(
                config.system, pushjax.Push([0.0, 0.0]), contact="rolling"
            )
        ),
        trials,
    )
    assert bool(result.plant_valid[0])
    push = jax.tree.map(lambda a: a[0], trials.push)
    u0 = float(trials.state0[0, 1])
    s0 = float(trials.state0[0, 0])
    num = SENSOR.num_samples(duration)
    h = 1e-5
    cols, ends = [], []
    for du, ds in [(h, 0.0), (0.0, h)]:
        s_p, u_p = _simulated_s(config.system, push, u0 + du, s0 + ds, duration, num)
        s_m, u_m = _simulated_s(config.system, push, u0 - du, s0 - ds, duration, num)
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


def test_table1_rows_report_accuracy_for_every_estimator():
    records, raw = pushjax.table1(
        1,
        0,
        estimators=("mle", "ekf", "gho"),
        inverses=("damped",),
        contacts=("rolling",),
        rows=pushjax.PAPER_TABLE1[2:3],
        sensor=SENSOR,
        duration=0.2,
    )
    assert [r["estimator"] for r in records] == ["ekf", "gho", "mle"]
    for rec in records:
        assert rec["plant_valid"] == 1
        assert rec["crlb_u"] > 0 and math.isfinite(rec["crlb_u"])
        assert rec["rmse_u"] is not None and math.isfinite(rec["rmse_u"])
    cover = {r["estimator"]: r["coverage"] for r in records}
    assert cover["gho"] is None
    assert cover["mle"] in (0.0, 1.0) and cover["ekf"] in (0.0, 1.0)
    # The same trial and readings for all: the bound is the same number.
    bounds = {round(r["crlb_u"], 12) for r in records}
    assert len(bounds) == 1
