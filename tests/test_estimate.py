"""`pushjax estimate`: pose and motion from recorded pushes, scored against the truth.

The recordings are synthetic MIT Push files (`pushjax.synthetic_mitpush`: 250 Hz
streams, a force bias, clock offsets, a pose dropout, 14 Hz force oscillation, noisy
tip positions and sliding contact, μ_c = 0.15) and a pushjax CSV. Every score is
checked against the simulation's truth, computed here from `MITPushTruth`, not from
the estimate's own scoring.
"""

import contextlib
import io
import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pushjax
from pushjax._cli import main
from pushjax._estimators._mle import MLEEstimator
from pushjax._estimators._mle._model import _robust
from pushjax._estimators._mle._parameters import _rest_state

R = 0.475  # the MIT probe's radius, cm
SQUARE = [[-4.5, -4.5], [4.5, -4.5], [4.5, 4.5], [-4.5, 4.5]]  # rect1: 9 cm, 837.4 g
MASS = 837.4
MU, MU_C = 0.25, 0.15
BIAS = (40000.0, -60000.0)  # dyn: 0.4 N, -0.6 N
U0 = -1.2


#: A trapezoid whose edges differ (on a square every edge looks the same, and the edge
#: bank rightly gives each 1/4); pushed 3 cm off the middle of its 12 cm base, which
#: its other edges cannot reproduce. (On a 9 cm quadrilateral pushed 1.2 cm off the
#: middle, 0.7 s of force readings barely told its base from the opposite edge.)
TRAPEZOID = [[-6.0, -3.0], [6.0, -3.0], [1.5, 3.0], [-1.5, 3.0]]


def _system(mu=MU, edge=0, vertices=SQUARE):
    return pushjax.PushSystem(
        pushjax.Polygon(vertices), edge=edge, finger_radius=R, support_mu=mu, contact_mu=MU_C,
        mass=MASS,
    )  # fmt: skip


def _push(angle=0.3, speed=10.0):
    """A ramp from 5% to full speed in 0.1 s, 0.6 s at constant speed, a 0.1 s stop."""
    v = speed * np.array([math.sin(angle), math.cos(angle)])
    v0 = 0.05 * v
    rows = [[0.1, *((v - v0) / 0.1)], [0.6, 0.0, 0.0], [0.1, *(-v / 0.1)]]
    return pushjax.Push(v0, rows, position=(0.0, -4.5 - R))


def _synthetic(seed=0, vertices=SQUARE, u0=U0, **overrides):
    system, push = _system(vertices=vertices), _push()
    est = MLEEstimator(system, push, measurement="force", contact="coulomb")
    x0 = np.asarray(_rest_state(est, jnp.asarray(R * math.pi / 2), jnp.asarray(u0)))
    options = (
        dict(
            key=jax.random.PRNGKey(seed),
            force_bias=BIAS,
            force_noise=5000.0,
            oscillation=(0.2, 14.0),
            clock_offsets=(0.003, -0.002),
            dropouts=[(0.3, 0.2)],
            pose_noise=(0.05, 0.002),
            tip_noise=0.005,
        )
        | overrides
    )
    return pushjax.synthetic_mitpush(system, push, x0, 0.8, **options)


SCENARIO = """\
[object]
vertices = [[-4.5, -4.5], [4.5, -4.5], [4.5, 4.5], [-4.5, 4.5]]
contact_edge = 0
mass = 837.4
[finger]
radius = 0.475
[friction]
support = 0.4
contact = 0.15
"""


@pytest.fixture(scope="module")
def mit(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("mit")
    name = "motion_surface=plywood_shape=rect1_a=0_v=100_i=1.000_s=0.367_t=0.300.json"
    mitpush, truth = _synthetic()
    path = tmp / name
    pushjax.write_mitpush(path, mitpush)
    scenario = tmp / "rect1.toml"
    scenario.write_text(SCENARIO)
    return tmp, scenario, path, truth


def _true_centroid(truth, t_unix):
    """The true centroid pose at Unix times (the simulation, not the written file)."""
    traj = truth.trajectory
    tau = np.asarray(t_unix) - truth.t0_unix
    t, ok = np.asarray(traj.t), np.asarray(traj.valid)
    return np.stack(
        [np.interp(tau, t[ok], np.asarray(c)[ok]) for c in (traj.x, traj.y, traj.theta)], 1
    )


@pytest.fixture(scope="module")
def known_edge(mit):
    tmp, scenario, path, truth = mit
    out = tmp / "out"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        code = main(["estimate", str(scenario), str(path), "--fit", "u0,mu,bias", "--json",
                 "--out", str(out)])  # fmt: skip
    return code, out / path.stem, printed.getvalue()


def test_known_edge_outputs_and_scores(mit, known_edge):
    tmp, scenario, path, truth = mit
    code, out, printed = known_edge
    assert code == 0
    result = json.loads((out / "estimate.json").read_text())
    for key in ("edge", "edge_probabilities", "u0", "u0_stderr", "params", "final_pose", "loss",
                "samples_used", "status", "score"):  # fmt: skip
        assert key in result
    assert result["edge"] == 0 and result["edge_probabilities"] is None
    assert result["status"] == ["ok"]
    # The final pose against the simulation, at the window's last time.
    t_end = result["final_time"]
    true_end = _true_centroid(truth, [t_end])[0]
    fp = result["final_pose"]
    position_error = math.hypot(fp["x"] - true_end[0], fp["y"] - true_end[1])
    yaw_error = abs(math.degrees(fp["theta"] - true_end[2]))
    assert position_error < 0.5, position_error
    assert yaw_error < 3.0, yaw_error
    # The friction and the bias from the force scale and the still samples.
    mu, mu_se = result["params"]["mu"]["value"], result["params"]["mu"]["stderr"]
    assert abs(mu - MU) < 0.03 and 0 < mu_se < 0.03
    for k, name in enumerate(("bias_x", "bias_y")):
        assert abs(result["params"][name]["value"] - BIAS[k]) < 3000.0
    # The score block agrees with the truth, and beats the object-does-not-move baseline.
    score = result["score"]
    assert score["true_edge"] == 0 and score["edge_correct"]
    assert abs(score["true_u0_cm"] - U0) < 0.1  # u drifts a little before the first pose
    assert abs(score["u0_error_cm"] - abs(result["u0"] - score["true_u0_cm"])) < 1e-12
    assert score["final_position_error_cm"] < 0.5
    assert score["final_position_error_cm"] < 0.2 * score["baseline"]["final_position_error_cm"]
    assert score["pose_rmse_cm"] < score["baseline"]["pose_rmse_cm"]
    # The CSV: the recording's time base (Unix s, tip clock), one row per used sample.
    rows = np.genfromtxt(out / "trajectory.csv", delimiter=",", names=True)
    assert rows.dtype.names == pushjax._cli._estimate.TRAJECTORY_CSV_COLUMNS
    assert abs(rows["t"][-1] - t_end) < 1e-9
    assert truth.t0_unix - 0.05 < rows["t"][0] < truth.t0_unix + 0.1
    true_path = _true_centroid(truth, rows["t"])
    assert np.max(np.hypot(rows["x"] - true_path[:, 0], rows["y"] - true_path[:, 1])) < 0.6
    assert np.all(np.isfinite(rows["x_stderr"]))
    # The RMS pose errors over time, from the CSV and the simulation, away from the
    # dropout (the score uses the noisy motion capture: 0.05 cm, 0.002 rad).
    tau = rows["t"] - truth.t0_unix
    seen = (tau < 0.3 - 0.01) | (tau > 0.5 + 0.01)
    dp = np.hypot(rows["x"] - true_path[:, 0], rows["y"] - true_path[:, 1])[seen]
    dth = np.degrees(np.abs(rows["theta"] - true_path[:, 2]))[seen]
    assert abs(score["pose_rmse_cm"] - np.sqrt(np.mean(dp**2))) < 0.05
    assert abs(score["pose_rmse_deg"] - np.sqrt(np.mean(dth**2))) < 0.3
    assert score["samples"] == pytest.approx(seen.sum(), abs=6)
    assert (out / "estimate.png").stat().st_size > 0
    printed = json.loads(printed)
    assert printed["recordings"][0] == result


def test_auto_edge_finds_the_edge(tmp_path):
    """`--edge auto` on a trapezoid whose edges differ picks the pushed edge (0).

    The bank fits each edge with the known-edge fit's program (`known_edge`, the same
    window length and settings): in this module it compiles nothing new."""
    mitpush, truth = _synthetic(vertices=TRAPEZOID, u0=-3.0)
    path = tmp_path / "trapezoid.json"
    pushjax.write_mitpush(path, mitpush)
    scenario = tmp_path / "trapezoid.toml"
    scenario.write_text(SCENARIO.replace(str(SQUARE), str(TRAPEZOID)))
    out = tmp_path / "out"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        code = main(["estimate", str(scenario), str(path), "--edge", "auto",
                     "--fit", "u0,mu,bias", "--json", "--out", str(out)])  # fmt: skip
    assert code == 0
    result = json.loads((out / path.stem / "estimate.json").read_text())
    probs = {int(e): p for e, p in result["edge_probabilities"].items()}
    system = _system(mu=0.4, vertices=TRAPEZOID)
    assert set(probs) == set(pushjax.pushable_edges(system)) == {0, 1, 2, 3}
    assert abs(sum(probs.values()) - 1.0) < 1e-9
    assert result["edge"] == 0 and probs[0] == max(probs.values()) and probs[0] > 0.5, probs
    # The final pose against the simulation, not the estimate's own score.
    fp = result["final_pose"]
    true_end = _true_centroid(truth, [result["final_time"]])[0]
    assert math.hypot(fp["x"] - true_end[0], fp["y"] - true_end[1]) < 0.5
    assert result["score"]["edge_correct"]


def test_pushjax_csv_recording(tmp_path):
    """A pushjax CSV of a frictionless push, read through a calibrated sensor
    (`--sensor calibration.json`, as `pushjax calibrate` writes it): u0 within 3
    standard errors of the truth."""
    system = pushjax.PushSystem(pushjax.Polygon(SQUARE), edge=0, finger_radius=1.0,
                                support_mu=0.3, contact_mu=0.0, mass=100.0)  # fmt: skip
    push = pushjax.Push([0.0, 5.0], [[0.5, 2.0, 0.0]], position=(0.0, -5.5))
    x0 = pushjax.initial_state(system, push, contact=1.0, normal_angle=math.pi / 2)
    sensor = pushjax.ForceSensor(offset=(300.0, -200.0), rotation=0.02, gain=(1.05, 0.97))
    calibration = tmp_path / "calibration.json"
    calibration.write_text(
        json.dumps({"offset": [300.0, -200.0], "rotation_deg": math.degrees(0.02),
                    "gain": [1.05, 0.97]})
    )  # fmt: skip
    rec = pushjax.synthetic_recording(system, push, x0, 0.6, sensor, 300.0,
                                      jax.random.PRNGKey(1), rate=250.0)  # fmt: skip
    csv = tmp_path / "push.csv"
    pushjax.write_recording(csv, rec)
    scenario = tmp_path / "s.toml"
    scenario.write_text(SCENARIO.replace("mass = 837.4", "mass = 100.0").replace(
        "radius = 0.475", "radius = 1.0").replace("support = 0.4", "support = 0.3").replace(
        "contact = 0.15", "contact = 0.0"))  # fmt: skip
    out = tmp_path / "out"
    argv = ["estimate", str(scenario), str(csv), "--fit", "u0", "--sensor", str(calibration)]
    assert main([*argv, "--out", str(out)]) == 0
    result = json.loads((out / "push" / "estimate.json").read_text())
    assert "score" not in result
    assert abs(result["u0"] - 1.0) < 3 * result["u0_stderr"] + 1e-3


def _one_error_line(capsys):
    err = [line for line in capsys.readouterr().err.strip().splitlines()
           if not line.startswith("[estimate]")]  # fmt: skip
    assert len(err) == 1, err
    assert err[0].startswith("pushjax: error:") and "Traceback" not in err[0]
    return err[0]


@pytest.mark.parametrize(
    "case, expected",
    [
        ("missing_key", "ft_wrench"),
        ("wrong_width", "tip_pose"),
        ("backwards", "tip_pose"),
        ("nan", "object_pose"),
    ],
)
def test_bad_recordings_exit_2(mit, tmp_path, capsys, case, expected):
    _, scenario, path, _ = mit
    data = json.loads(path.read_text())
    if case == "missing_key":
        del data["ft_wrench"]
    elif case == "wrong_width":
        data["tip_pose"][5] = data["tip_pose"][5][:3]
    elif case == "backwards":
        data["tip_pose"][7][0] = data["tip_pose"][3][0]
    elif case == "nan":
        data["object_pose"][2][1] = float("nan")
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    assert main(["estimate", str(scenario), str(bad)]) == 2
    line = _one_error_line(capsys)
    assert "bad.json" in line and expected in line


def test_a_tip_that_never_touches_exits_2(mit, tmp_path, capsys):
    _, scenario, _, _ = mit
    mitpush, _ = _synthetic(oscillation=(0.0, 14.0))
    # The probe moves, but the readings are the bias and noise alone: no contact.
    wrench = np.array(mitpush.wrench)
    rng = np.random.default_rng(0)
    wrench[:, 1:3] = np.array(BIAS) * 1e-5 + 0.05 * rng.standard_normal((wrench.shape[0], 2))
    untouched = pushjax.MITPush(mitpush.tip, wrench, mitpush.object_pose, source="x")
    bad = tmp_path / "untouched.json"
    pushjax.write_mitpush(bad, untouched)
    assert main(["estimate", str(scenario), str(bad)]) == 2
    assert "never touches the object" in _one_error_line(capsys)


def test_bad_options_exit_2(mit, capsys):
    _, scenario, path, _ = mit
    for argv, expected in (
        (["--fit", "u0,banana"], "--fit"),
        (["--edge", "7"], "estimate.edge"),
        (["--edge", "x"], "--edge"),
        (["--sensor", str(scenario)], "--sensor"),
    ):
        assert main(["estimate", str(scenario), str(path), *argv]) == 2
        assert expected in _one_error_line(capsys)


@pytest.mark.parametrize("loss, rho", [
    ("huber", lambda r, k: np.where(np.abs(r) <= k, 0.5 * r**2, k * np.abs(r) - 0.5 * k**2)),
    ("cauchy", lambda r, k: 0.5 * k**2 * np.log1p((r / k) ** 2)),
])  # fmt: skip
def test_robust_residuals_give_the_loss(loss, rho):
    """½ r̃² is the loss ρ(r) (written out here), and dr̃/dr is finite, also at r = 0."""
    est = MLEEstimator(_system(), _push(), measurement="force", contact="coulomb", loss=loss)
    k = est.loss_scale
    r = np.concatenate([np.linspace(-10, 10, 41), [0.0, 1e-6, -1e-6, k, -k]])
    rt = np.asarray(_robust(est, jnp.asarray(r)))
    np.testing.assert_allclose(0.5 * rt**2, rho(r, k), rtol=1e-12, atol=1e-15)
    slope = np.asarray(jax.vmap(jax.grad(lambda x: _robust(est, x)))(jnp.asarray(r)))
    assert np.all(np.isfinite(slope))
    np.testing.assert_allclose(slope[r == 0.0], 1.0)
    h = 1e-6
    away = np.abs(np.abs(r) - k) > 1e-3
    fd = (
        np.asarray(_robust(est, jnp.asarray(r + h))) - np.asarray(_robust(est, jnp.asarray(r - h)))
    ) / (2 * h)
    np.testing.assert_allclose(slope[away], fd[away], rtol=1e-6, atol=1e-8)


def test_true_contact_inverts_world_pose():
    """`true_contact` recovers the edge and u that `pushjax.world_pose` placed."""
    from pushjax._experiments._recorded_push import true_contact

    for edge in range(4):
        system = _system(edge=edge)
        for u, s in ((1.3, 0.2), (-2.0, 1.1)):
            finger = np.array([0.7, -0.4])
            pose = np.asarray(pushjax.world_pose(system, jnp.array([s, u, 0.0, 0.0]), finger))
            e, along, gap = true_contact(system, finger, pose)
            assert e == edge and abs(along - u) < 1e-12 and abs(gap) < 1e-12


def test_push_after_is_the_same_motion():
    from pushjax._experiments._recorded_push import push_after

    push = _push()
    later = push_after(push, 0.137)
    for tau in (0.0, 0.05, 0.3, 0.62, 0.7):
        a = pushjax.finger_motion(push, 0.137 + tau)
        b = pushjax.finger_motion(later, tau)
        for x, y in zip(a, b, strict=True):
            np.testing.assert_allclose(np.asarray(y), np.asarray(x), atol=1e-12)
