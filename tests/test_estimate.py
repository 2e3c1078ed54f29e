"""`pushjax estimate`: pose and motion from recorded pushes, scored against the truth.

The recordings are synthetic MIT Push files (`pushjax.synthetic_mitpush`: 250 Hz
streams, a force bias, clock offsets, a pose dropout, 14 Hz force oscillation, noisy
tip positions and sliding contact, μ_c = 0.15), a pushjax CSV of an independent
simulation (the maximal-coordinate reference, with effects the estimator does not
model), and the recordings of another simulator (`../shared/data/mitpush-mismatch`:
uneven pressure, friction varying over the table). Every score is checked against the
simulation's truth, computed here from `MITPushTruth`, the reference or the shared
files' motion capture, not from the estimate's own scoring.

Tracing and compiling the estimator's fit takes minutes, so every estimate here (the
known edge, each edge of the banks, the CSV) shares one fit program: the same object,
settings, sample rate and padded window length. `known_edge` compiles it; the others
assert (with a `jax.monitoring` listener) that they compile no fit program. The shared
recordings come at other sample rates, and compile one program for each.
"""

import contextlib
import dataclasses
import io
import json
import math
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pushjax
from pushjax._cli import main
from pushjax._cli._estimate import _padded as _cli_samples
from pushjax._estimators._mle import MLEEstimator
from pushjax._estimators._mle._model import _robust
from pushjax._estimators._mle._parameters import _rest_state
from pushjax._experiments._recording_checks import MISMATCH_TAU
from pushjax._experiments._recorded_push import (
    PRESSURE_STD,
    fit_recording,
    mitpush_recording,
    prepare_recording,
    score_estimate,
)
from tests.reference import maximal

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


#: JAX records this `jax.monitoring` duration event, with the program's name as
#: `fun_name`, for every program it compiles or loads from the persistent compilation
#: cache, and none for a program found in jit's in-memory cache (jax/_src/dispatch.py,
#: `BACKEND_COMPILE_EVENT`; jax/_src/interpreters/pxla.py).
_COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"
#: The estimator's fit program (`pushjax._experiments._recorded_push._fit_fn`): one
#: program serves the known-edge fit and every edge of the bank.
_FIT_PROGRAM = "_fit_fn"


@contextlib.contextmanager
def _compiled_programs():
    """The names of the programs compiled (or loaded from the disk cache) in the block."""
    names = []

    def listener(event, duration, **kwargs):
        if event == _COMPILE_EVENT:
            names.append(str(kwargs.get("fun_name")))

    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        yield names
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)


def _fit_programs(names):
    return [n for n in names if _FIT_PROGRAM in n]


def _estimate(argv):
    """`pushjax estimate ARGV` in-process: (exit code, stdout, programs compiled)."""
    printed = io.StringIO()
    with _compiled_programs() as compiled, contextlib.redirect_stdout(printed):
        code = main(["estimate", *argv])
    return code, printed.getvalue(), compiled


@pytest.fixture(scope="module")
def known_edge(mit):
    """The module's first fit: it compiles the fit program, which every later estimate
    here reuses (the same window length after padding, sample rate and settings)."""
    tmp, scenario, path, truth = mit
    out = tmp / "out"
    code, printed, compiled = _estimate(
        [str(scenario), str(path), "--fit", "u0,mu,bias", "--json", "--out", str(out)]
    )
    return code, out / path.stem, printed, compiled


#: Standard errors: the fit's Laplace standard errors use the noise model re-estimated
#: from the residuals (σ_f and the vibration κ, `noise_and_vibration`), so a Gaussian
#: error beyond 5 of them has odds 6e-7 (two-sided). The recording's 14 Hz, ±20%
#: vibration is a sine, which the model takes as white vibration along the force; it
#: is zero-mean over the 0.7 s window (~10 periods), so 5 leaves a margin for it. With
#: the vibration modelled u0's standard error is regular (0.02 cm; it was ~80 cm under
#: isotropic noise, which swamped the force's direction), and u0 is held to 5 of them.
K_SE = 5.0
#: Motion capture noise of `_synthetic` (cm, rad), which the score's truth carries.
POSE_NOISE = (0.05, 0.002)
#: The pose accuracy required of a fit, a specification rather than a derived bound:
#: the final position within 0.5 cm (the probe's radius, 0.475 cm: the finger must be
#: placed on the right spot of the edge), 1/13 of the 6.5 cm the object travels; the
#: yaw within 3°. Measured on `known_edge` against the motion capture: 0.05 cm, 0.16°
#: at the end, RMS 0.05 cm and 0.22° along the window.
POSITION_TOL, YAW_TOL_DEG = 0.5, 3.0


def _seen(tau):
    """The samples (times from the push's start, s) away from `_synthetic`'s motion
    capture dropout [0.3, 0.5) s, by 0.01 s (2.5 samples) each side."""
    return (tau < 0.3 - 0.01) | (tau > 0.5 + 0.01)


def test_known_edge_outputs_and_scores(mit, known_edge):
    tmp, scenario, path, truth = mit
    code, out, printed, compiled = known_edge
    assert code == 0
    # The listener sees the fit program: the "compiles nothing new" checks below can fail.
    assert _fit_programs(compiled), compiled
    result = json.loads((out / "estimate.json").read_text())
    for key in ("edge", "edge_probabilities", "u0", "u0_stderr", "params", "final_pose", "loss",
                "samples_used", "status", "score", "pressure_shift"):  # fmt: skip
        assert key in result
    assert result["edge"] == 0 and result["edge_probabilities"] is None
    # `ok`: the recording is pushjax's own model with what the fit models (bias, white
    # noise, the 14 Hz vibration along the force, `force_vibration`) and two things it
    # does not (the 3 ms and -2 ms clock offsets; the start at rest at 10% of the
    # finger's speed where the simulation lets the object go from 5%), which leave the
    # residuals nearly white (τ = 0.33 measured, against the threshold 4) and u0 well
    # identified (standard error 0.02 cm on a 9 cm edge).
    assert result["status"] == ["ok"], (result["status"], result["status_messages"])
    assert result["status_messages"] == []
    # The vibration: the file's ±20% sine has a relative standard deviation of
    # 0.2/√2 = 0.141 along the force; κ is its estimate from ~250 readings of the
    # resampled force (the grid step is 0.005), within a quarter of it.
    assert abs(result["force_vibration"] - 0.2 / math.sqrt(2)) < 0.25 * 0.2 / math.sqrt(2)
    rows = np.genfromtxt(out / "trajectory.csv", delimiter=",", names=True)
    assert rows.dtype.names == pushjax._cli._estimate.TRAJECTORY_CSV_COLUMNS
    t_end = result["final_time"]
    assert abs(rows["t"][-1] - t_end) < 1e-9
    assert truth.t0_unix - 0.05 < rows["t"][0] < truth.t0_unix + 0.1
    assert np.all(np.isfinite(rows["x_stderr"]))
    # The final pose (the CSV's last row) against the simulation, not the file.
    fp = result["final_pose"]
    assert (fp["x"], fp["y"], fp["theta"]) == (rows["x"][-1], rows["y"][-1], rows["theta"][-1])
    true_path = _true_centroid(truth, rows["t"])
    dp = np.hypot(rows["x"] - true_path[:, 0], rows["y"] - true_path[:, 1])
    dth = np.degrees(np.abs(rows["theta"] - true_path[:, 2]))
    assert dp[-1] < POSITION_TOL and dth[-1] < YAW_TOL_DEG, (dp[-1], dth[-1])
    assert np.max(dp) < POSITION_TOL, np.max(dp)
    # The friction and the bias, in their white-noise standard errors: the reported ones
    # less the unfitted pressure's consider term (in quadrature; the recording's
    # pressure is the scenario's, uniform) and divided by the correlation's inflation,
    # sqrt τ (the bias's from the still samples' mean, ~5000 / √50 ≈ 700 dyn).
    inflation = result["stderr_inflation"]
    assert inflation == pytest.approx(math.sqrt(max(1.0, result["residual_tau"])), rel=1e-12)
    shift = result["pressure_shift"]["params"]
    for name, true in (("mu", MU), ("bias_x", BIAS[0]), ("bias_y", BIAS[1])):
        value, reported = result["params"][name]["value"], result["params"][name]["stderr"]
        se = math.sqrt(reported**2 - shift[name] ** 2) / inflation
        assert 0 < se and abs(value - true) < K_SE * se, (name, value, se)
    # u0: the score's truth is the contact from the motion capture at the window's first
    # sample; the simulation's u there differs by the pose noise projected on the edge,
    # σ_u <= 0.05 cm + 0.002 rad × 9 cm (the finger's distance from the edge's foot),
    # so 5σ_u < 0.35 cm.
    score = result["score"]
    u_first = np.interp(rows["t"][0] - truth.t0_unix, np.asarray(truth.trajectory.t),
                        np.asarray(truth.trajectory.u))  # fmt: skip
    sigma_u = POSE_NOISE[0] + 9 * POSE_NOISE[1]
    assert abs(score["true_u0_cm"] - u_first) < 5 * sigma_u
    assert score["true_edge"] == 0 and score["edge_correct"]
    # The score compares the fit's contact at its first true sample (u0 when that is
    # the window's first) with the contact of the motion capture there.
    first = int(np.flatnonzero(seen := _seen(rows["t"] - truth.t0_unix))[0])
    assert abs(score["u0_error_cm"] - abs(rows["u"][first] - score["true_u0_cm"])) < 1e-9
    # The fit's u0 against the simulation's contact at the window's start, in K_SE of
    # its standard error less the pressure's consider term (the file's is the
    # scenario's).
    se_u0 = math.sqrt(result["u0_stderr"] ** 2 - result["pressure_shift"]["params"]["u0"] ** 2)
    assert abs(result["u0"] - u_first) < K_SE * se_u0, (result["u0"], u_first, se_u0)
    # The score block (against the noisy motion capture ε) agrees with the simulation's
    # errors d: |‖d + ε‖ - ‖d‖| <= ‖ε‖ (triangle inequality), and the RMS over samples
    # likewise within rms ε (Minkowski). Isotropic 2D noise of σ = 0.05 cm: ‖ε‖ > 5σ
    # has odds e^{-12.5}; rms ε over the ~125 samples is σ√2 (1 ± 0.1), below 2σ√2.
    # The yaw: σ = 0.002 rad = 0.115°, rms below 2σ. (Resampling on the tip clock
    # interpolates the noise, which only lowers its spread.)
    sigma_p, sigma_deg = POSE_NOISE[0], math.degrees(POSE_NOISE[1])
    assert abs(score["final_position_error_cm"] - dp[-1]) < 5 * sigma_p
    assert abs(score["final_yaw_error_deg"] - dth[-1]) < 5 * sigma_deg
    assert abs(score["pose_rmse_cm"] - np.sqrt(np.mean(dp[seen] ** 2))) < 2 * math.sqrt(2) * sigma_p
    assert abs(score["pose_rmse_deg"] - np.sqrt(np.mean(dth[seen] ** 2))) < 2 * sigma_deg
    # The margins of `seen` (0.01 s = 2.5 samples each side of the dropout) and the
    # dropout's ends on the resampled clock leave at most 2 × 3 + 1 samples apart.
    assert score["samples"] == pytest.approx(seen.sum(), abs=7)
    # The object-does-not-move baseline misses the 6.5 cm the object travels.
    assert score["baseline"]["final_position_error_cm"] > 6.0
    assert score["final_position_error_cm"] < POSITION_TOL + 5 * sigma_p
    assert score["pose_rmse_cm"] < score["baseline"]["pose_rmse_cm"]
    assert (out / "estimate.png").stat().st_size > 0
    printed = json.loads(printed)
    assert printed["recordings"][0] == result


def _trapezoid_recording(tmp, name, edge, u0, seed=0):
    """A `_synthetic` push of `TRAPEZOID`'s `edge` at `u0`, and its scenario (which names
    edge 0: `--edge auto` must not need the right one)."""
    system = _system(edge=edge, vertices=TRAPEZOID)
    est = MLEEstimator(system, _push(), measurement="force", contact="coulomb")
    x0 = np.asarray(_rest_state(est, jnp.asarray(R * math.pi / 2), jnp.asarray(u0)))
    mitpush, truth = pushjax.synthetic_mitpush(
        system, _push(), x0, 0.8, key=jax.random.PRNGKey(seed), force_bias=BIAS,
        force_noise=5000.0, oscillation=(0.2, 14.0), clock_offsets=(0.003, -0.002),
        dropouts=[(0.3, 0.2)], pose_noise=POSE_NOISE, tip_noise=0.005,
    )  # fmt: skip
    assert truth.end_time > 0.79, truth.outcome  # the push kept contact to its end
    path = tmp / f"{name}.json"
    pushjax.write_mitpush(path, mitpush)
    scenario = tmp / f"{name}.toml"
    scenario.write_text(SCENARIO.replace(str(SQUARE), str(TRAPEZOID)))
    return path, scenario, truth


#: The bank's posterior odds. An edge is only "found" if it takes at least 0.95 of the
#: posterior (odds 19:1, a log-evidence margin of ln 19 ≈ 2.9 over all others together).
#: On the cases below the other edges cannot reproduce the force history (the measured
#: log-evidence margins are in the hundreds), so 0.95 holds with a wide margin.
P_EDGE = 0.95


def test_auto_edge_finds_the_edge(tmp_path, known_edge):
    """`--edge auto` on a trapezoid whose edges differ picks the pushed edge (0).

    The bank fits each edge with the known-edge fit's program (`known_edge`: the same
    window length and settings), so the bank compiles no fit program (asserted)."""
    path, scenario, truth = _trapezoid_recording(tmp_path, "trapezoid", 0, -3.0)
    out = tmp_path / "out"
    code, _, compiled = _estimate([str(scenario), str(path), "--edge", "auto", "--fit",
                                   "u0,mu,bias", "--json", "--out", str(out)])  # fmt: skip
    assert code == 0
    assert not _fit_programs(compiled), compiled
    result = json.loads((out / path.stem / "estimate.json").read_text())
    probs = {int(e): p for e, p in result["edge_probabilities"].items()}
    system = _system(mu=0.4, vertices=TRAPEZOID)
    assert set(probs) == set(pushjax.pushable_edges(system)) == {0, 1, 2, 3}
    assert abs(sum(probs.values()) - 1.0) < 1e-9
    assert result["edge"] == 0 and probs[0] > P_EDGE, probs
    assert result["score"]["edge_correct"]
    # The final pose against the simulation, not the estimate's own score.
    fp = result["final_pose"]
    true_end = _true_centroid(truth, [result["final_time"]])[0]
    assert math.hypot(fp["x"] - true_end[0], fp["y"] - true_end[1]) < POSITION_TOL
    assert abs(math.degrees(fp["theta"] - true_end[2])) < YAW_TOL_DEG


@pytest.mark.parametrize("edge, u0", [(2, 0.5)])
def test_edge_bank_on_other_edges(tmp_path, known_edge, edge, u0):
    """The bank (as `--edge auto` runs it, `prepare_recording` and `fit_recording`,
    without the noise refit) finds the short top edge (2, 3 cm) too,
    with the known-edge fit's program (no fit program compiled)."""
    path, _, truth = _trapezoid_recording(tmp_path, f"edge{edge}", edge, u0)
    scenario_system = _system(mu=0.4, vertices=TRAPEZOID)
    recording = mitpush_recording(pushjax.read_mitpush(path), scenario_system)
    options = dict(edge="auto", fit=("u0", "mu", "bias"), loss="huber")
    problem = prepare_recording(scenario_system, recording, **options)
    # The CLI's padding (`_estimate.PAD`), so that the window matches `known_edge`'s.
    size = _cli_samples(problem.window)
    problem = prepare_recording(scenario_system, recording, num_samples=size, **options)
    with _compiled_programs() as compiled:
        estimate = fit_recording(problem, refit_noise=False)
    assert not _fit_programs(compiled), compiled
    probs = estimate.edge_probabilities
    assert set(probs) == {0, 1, 2, 3} and abs(sum(probs.values()) - 1.0) < 1e-9
    assert estimate.edge == edge and probs[edge] > P_EDGE, probs
    score = score_estimate(estimate, recording, scenario_system)
    assert score["edge_correct"] and score["true_edge"] == edge


def _with_rest(data, before, after):
    """MIT Push JSON `data` with `before` and `after` s more rest at each end: every
    stream continues its first (last) 40 rows' pattern (the bias and noise of the force,
    the still tip and object) at its own period, stamps before the first (after the
    last) row."""
    out = {}
    for key, rows in data.items():
        rows = [list(r) for r in rows]
        h = (rows[-1][0] - rows[0][0]) / (len(rows) - 1)
        n0, n1 = int(round(before / h)), int(round(after / h))
        # Counted from the join, so that the rows next to the file's own are the same
        # whatever the length of the rest.
        head = [[rows[0][0] - j * h, *rows[(j - 1) % 40][1:]] for j in range(n0, 0, -1)]
        tail = [[rows[-1][0] + (i + 1) * h, *rows[-40 + i % 40][1:]] for i in range(n1)]
        out[key] = head + rows + tail
    return out


def _fit_file(path, **options):
    """`prepare_recording` and `fit_recording` as the CLI runs them, on `known_edge`'s
    padded length (so that its fit program serves)."""
    system = _system(mu=0.4)
    recording = mitpush_recording(pushjax.read_mitpush(path), system)
    options = dict(fit=("u0", "mu", "bias"), loss="huber") | options
    problem = prepare_recording(system, recording, **options)
    size = _cli_samples(problem.window)
    problem = prepare_recording(system, recording, num_samples=size, **options)
    return problem, fit_recording(problem)


def test_long_rests_change_nothing(mit, tmp_path, known_edge):
    """8 s and 30 s of rest added at both ends of the recording (9000 rows more per
    stream in the second) give the same window, samples and estimate, to the last bit:
    the recording is cropped to the push with 0.25 s of rest (`CROP_MARGIN`) before
    anything else. Against the file as written (0.2 s of rest before the push, so the
    crop keeps 0.05 s less), only the bias's prior moves (~12 more still readings), so
    the final pose agrees to a small fraction of its tolerance; and no fit program is
    compiled for either."""
    _, _, path, _ = mit
    data = json.loads(path.read_text())
    results = []
    with _compiled_programs() as compiled:
        for extra in (8.0, 30.0):
            long = tmp_path / f"rest{extra:g}.json"
            long.write_text(json.dumps(_with_rest(data, extra, extra)))
            results.append(_fit_file(long))
        _, plain = _fit_file(path)
    assert not _fit_programs(compiled), compiled
    (p8, e8), (p30, e30) = results
    assert p8.window == p30.window and e8.samples_used == e30.samples_used
    assert np.array_equal(e8.pose, e30.pose) and e8.params == e30.params
    assert np.array_equal(e8.t, e30.t)  # the same Unix times
    assert e8.samples_used == plain.samples_used
    assert np.allclose(e8.t, plain.t, rtol=0, atol=1e-6)
    dp = np.hypot(*(e8.final_pose[:2] - plain.final_pose[:2]))
    assert dp < 0.1 * POSITION_TOL, dp


def test_unfitted_pressure_widens_every_standard_error_by_its_shift(mit, known_edge):
    """The support pressure β as a consider parameter (`fit_recording`, step 7): with
    `pressure_std` σ_β its consider term is the shift of each estimate when β moves
    by σ_β, here from the scenario's 0 to σ_β = 1/√12 (`PRESSURE_STD`). Checked
    against two plain fits (`pressure_std=0`), at β = 0 and at a scenario with β = σ_β
    (their own restart grids; the second with the first's noise model, as the consider
    fit keeps it): the shift of u₀, μ, the bias and the final pose equals
    the difference of the two, to the fits' convergence (1e-3 of a standard error); each
    standard error is the plain one and the shift in quadrature (the same residuals,
    so the same inflation); and no fit program is compiled (β is an array in the
    program). A fit of β itself (`fit` with "pressure") has no consider term."""
    _, _, path, _ = mit
    with _compiled_programs() as compiled:
        _, widened = _fit_file(path)
        _, plain = _fit_file(path, pressure_std=0.0)
        system = pushjax.PushSystem(
            pushjax.Polygon(SQUARE), edge=0, finger_radius=R, support_mu=0.4, contact_mu=MU_C,
            mass=MASS, support_pressure=PRESSURE_STD,
        )  # fmt: skip
        recording = mitpush_recording(pushjax.read_mitpush(path), system)
        options = dict(fit=("u0", "mu", "bias"), loss="huber", pressure_std=0.0)
        size = _cli_samples(prepare_recording(system, recording, **options).window)
        problem = prepare_recording(system, recording, num_samples=size, **options)
        # The noise model the consider fit keeps: the plain fit's, after its refit.
        est = eqx.tree_at(lambda e: (e.force_noise, e.force_vibration), problem.estimator,
                          (jnp.asarray(plain.force_noise), jnp.asarray(plain.force_vibration)))
        moved = fit_recording(dataclasses.replace(problem, estimator=est), refit_noise=False)
    assert not _fit_programs(compiled), compiled
    assert plain.pressure_shift is None
    shift = widened.pressure_shift
    assert shift["std"] == PRESSURE_STD and shift["delta"] == PRESSURE_STD
    assert widened.stderr_inflation == plain.stderr_inflation
    for name, (value, se) in widened.params.items():
        plain_value, plain_se = plain.params[name]
        assert value == plain_value, name
        difference = moved.params[name][0] - plain_value
        assert abs(shift["params"][name] - difference) < 1e-3 * plain_se, name
        assert se == pytest.approx(math.hypot(plain_se, shift["params"][name]), rel=1e-12)
    d_final = moved.final_pose - plain.final_pose
    assert np.allclose(shift["final_pose"], d_final, rtol=0, atol=1e-3 * plain.pose_std[-1])
    assert np.allclose(widened.pose_std[-1], np.hypot(plain.pose_std[-1], shift["final_pose"]))
    # The synthetic push turns the object (ω ≠ 0), so β moves u₀ by a visible amount.
    assert abs(shift["params"]["u0"]) > 0.1 * plain.params["u0"][1]
    recording = mitpush_recording(pushjax.read_mitpush(path), _system(mu=0.4))
    fitted = prepare_recording(_system(mu=0.4), recording, fit=("u0", "mu", "bias", "pressure"))
    assert fitted.pressure_std == 0.0


def test_dropped_force_readings_are_a_short_window(mit, tmp_path, known_edge):
    """The force stream loses 0.4 s in the middle of the push (100 of the ~200 samples
    while the finger moves, the window holds ~150): fewer than half of the push's
    samples enter the fit, and the status says `short_window`, in words."""
    _, _, path, truth = mit
    data = json.loads(path.read_text())
    start = truth.t0_unix
    data["ft_wrench"] = [r for r in data["ft_wrench"] if not start + 0.2 <= r[0] < start + 0.6]
    short = tmp_path / "short.json"
    short.write_text(json.dumps(data))
    problem, estimate = _fit_file(short)
    assert "short_window" in estimate.status, estimate.status
    message = next(m for m in estimate.status_messages if m.startswith("short window"))
    assert f"{estimate.samples_used} force readings used" in message
    assert estimate.samples_used < 0.5 * problem.moving_samples


def test_contact_friction_of_a_contact_that_never_slides_is_not_identified(tmp_path):
    """A push along the edge's normal near its middle (u₀ = -0.3 cm), in which the
    contact sticks throughout (checked on the simulation: its tangential force stays
    well inside the cone, |f_t| < μ_c f_n / 2): the readings bound μ_c from below
    (|f_t|/f_n) but hold no more about it, as Coulomb's law then predicts the same
    forces for every larger μ_c. Fitted with `--fit u0,mu,mu_c,bias` (a fit program of
    its own), the status is `not_identified` with a sentence naming μ_c, while u₀,
    which the turning determines, is not named."""
    system, push = _system(), _push(angle=0.0)
    est = MLEEstimator(system, push, measurement="force", contact="coulomb")
    x0 = np.asarray(_rest_state(est, jnp.asarray(R * math.pi / 2), jnp.asarray(-0.3)))
    mitpush, truth = pushjax.synthetic_mitpush(
        system, push, x0, 0.8, key=jax.random.PRNGKey(3), force_bias=BIAS,
        force_noise=5000.0, oscillation=(0.2, 14.0), clock_offsets=(0.003, -0.002),
        pose_noise=POSE_NOISE, tip_noise=0.005,
    )  # fmt: skip
    traj = truth.trajectory
    valid = np.asarray(traj.valid) & (np.asarray(traj.f_n) > 0)
    assert truth.end_time > 0.79 and valid.sum() > 100
    ratio = np.abs(np.asarray(traj.f_t)[valid]) / np.asarray(traj.f_n)[valid]
    assert ratio.max() < 0.5 * MU_C, ratio.max()  # sticks, far inside the cone
    path = tmp_path / "sticking.json"
    pushjax.write_mitpush(path, mitpush)
    _, estimate = _fit_file(path, fit=("u0", "mu", "mu_c", "bias"))
    assert "not_identified" in estimate.status, (estimate.status, estimate.status_messages)
    unidentified = [m for m in estimate.status_messages if m.startswith("not identified")]
    assert unidentified and "mu_c" in unidentified[0], estimate.status_messages
    assert "u0" not in unidentified[0], estimate.status_messages


# An independent simulation, recorded as a pushjax CSV through a calibrated sensor: the
# maximal-coordinate reference (tests/reference/maximal.py, its own geometry, support
# friction quadrature, contact forces and integrator), with effects the estimator does
# not model: 30% of the weight on the four corners (support pressure β = 0.3, while the
# estimator assumes uniform pressure), a ±40% 14 Hz vibration of the force, force
# samples taken up to 1 ms off their time stamps, and a force bias the calibration does
# not know. The finger, object, push and time base are `known_edge`'s, so the estimate
# reuses its fit program.
BETA = 0.3
CALIBRATION = dict(offset=(300.0, -200.0), rotation=0.02, gain=(1.05, 0.97))


@pytest.fixture(scope="module")
def independent(mit, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("independent")
    _, _, path, truth = mit
    # `known_edge`'s time base: the MIT file's streams resampled on the tip clock.
    t = mitpush_recording(pushjax.read_mitpush(path), _system(mu=0.4)).t
    tau = t - (truth.t0_unix - 1.47e9)  # push time: the push starts after 0.2 s of rest
    rng = np.random.default_rng(7)
    v = 10.0 * np.array([math.sin(0.3), math.cos(0.3)])
    v0 = 0.05 * v
    accelerations = [(0.1, *((v - v0) / 0.1)), (0.6, 0.0, 0.0), (0.1, *(-v / 0.1))]
    start = (0.0, -4.5 - R)
    # The reference's finger path (piecewise-constant acceleration), held before and after.
    pieces = maximal._segments(start, v0, accelerations, 0.8)
    finger = np.empty((t.size, 2))
    for k, tk in enumerate(np.clip(tau, 0.0, 0.8)):
        t0, _, p0, q0, a = next(p for p in reversed(pieces) if p[0] <= tk)
        finger[k] = p0 + q0 * (tk - t0) + 0.5 * a * (tk - t0) ** 2
    pushing = tau >= 0.0
    jitter = rng.uniform(-1e-3, 1e-3, t.size)
    t_force = np.clip(tau + jitter, 0.0, 0.8)
    # Sliding from rest relative to the finger (the slip starts positive, as pushjax's
    # simulation of this push says, and the fixed-mode reference needs it nonzero).
    ref = maximal.simulate_maximal(
        SQUARE, 0, R, MU, MU_C, v0, accelerations, start, contact=U0,
        normal_angle=math.pi / 2, slip=1e-6, t_eval=np.unique(np.concatenate([t_force[pushing],
        tau[pushing]])), duration=0.8, rtol=1e-9, atol=1e-9, support_pressure=BETA,
    )  # fmt: skip
    assert ref.event == "stick" and ref.end_time > 0.75  # slid past the window's end (0.71 s)
    body = maximal.body_geometry(SQUARE, 0)
    at = {float(x): i for i, x in enumerate(ref.t)}
    force = np.zeros((t.size, 2))  # dyn, on the finger: -m (f_n n̂ + f_t T̂)
    for k in np.flatnonzero(pushing):
        i = at[float(t_force[k])]
        if np.isfinite(ref.f_n[i]):
            n = maximal._rotation(ref.theta[i]) @ body.n_b
            force[k] = -MASS * (ref.f_n[i] * n + ref.f_t[i] * np.array([-n[1], n[0]]))
    vibration = 1.0 + 0.4 * np.sin(2 * math.pi * 14.0 * tau + 1.0)
    bias = np.array(CALIBRATION["offset"]) + np.array([2000.0, -1500.0])
    # raw = diag(k) R(δ)ᵀ f + b + noise, f the vibrating force (row vectors: f R(δ)).
    body = (force * vibration[:, None]) @ maximal._rotation(CALIBRATION["rotation"])
    raw = np.array(CALIBRATION["gain"]) * body + bias + 5000.0 * rng.standard_normal(force.shape)
    csv = tmp / "independent.csv"
    pushjax.write_recording(csv, pushjax.Recording(t, finger, raw))
    calibration = tmp / "calibration.json"
    calibration.write_text(json.dumps({"offset": CALIBRATION["offset"], "rotation_deg":
        math.degrees(CALIBRATION["rotation"]), "gain": CALIBRATION["gain"]}))  # fmt: skip
    scenario = tmp / "rect1.toml"
    scenario.write_text(SCENARIO)
    true_pose = {float(x): (ref.x[i], ref.y[i], ref.theta[i], ref.u[i]) for x, i in at.items()}
    return scenario, csv, calibration, t, tau, true_pose, bias


def test_pushjax_csv_recording(independent, known_edge, mit):
    """A pushjax CSV of the independent simulation above, read through a calibrated
    sensor (`--sensor calibration.json`, as `pushjax calibrate` writes it): the fit
    compiles no fit program, and u0, the pose along the window, μ and the bias agree
    with the reference's truth."""
    scenario, csv, calibration, t, tau, true_pose, bias = independent
    out = csv.parent / "out"
    code, _, compiled = _estimate([str(scenario), str(csv), "--fit", "u0,mu,bias", "--sensor",
                                   str(calibration), "--out", str(out)])  # fmt: skip
    assert code == 0
    assert not _fit_programs(compiled), compiled
    result = json.loads((out / "independent" / "estimate.json").read_text())
    assert "score" not in result
    # `model_mismatch`, rightly: the reference carries a support pressure on the
    # vertices (β = 0.3) that the fit leaves out (its default `fit`), a trend of the
    # force's direction through the push that the noise model cannot explain (τ = 4.9
    # measured, threshold 4). The bounds below hold with the inflated standard errors.
    assert result["status"] == ["model_mismatch"], result["status_messages"]
    assert result["residual_tau"] > MISMATCH_TAU
    rows = np.genfromtxt(out / "independent" / "trajectory.csv", delimiter=",", names=True)
    # The rows' samples of the CSV (`rows["t"]` is its clock, t).
    k = np.searchsorted(t, rows["t"] - 1e-9)
    assert np.allclose(t[k], rows["t"], rtol=0, atol=1e-9)
    truth = np.array([true_pose[float(x)] for x in tau[k]])
    # The estimator cannot follow the unmodelled effects, so its error may grow by their
    # size: the pose difference between the reference (β = 0.3) and pushjax's own
    # simulation of the same push and start (β = 0, `mit`'s truth), i.e. what the best
    # fit of the model with the true parameters would still miss. The bounds are that
    # plus the known-edge accuracy (`POSITION_TOL`, `YAW_TOL_DEG`).
    _, _, _, model = mit
    model_path = _true_centroid(model, model.t0_unix + tau[k])
    effect = np.hypot(*(truth[:, :2] - model_path[:, :2]).T)
    dp = np.hypot(rows["x"] - truth[:, 0], rows["y"] - truth[:, 1])
    assert np.all(dp < effect + POSITION_TOL), (dp.max(), effect.max())
    yaw_effect = math.degrees(abs(truth[-1, 2] - model_path[-1, 2]))
    assert math.degrees(abs(rows["theta"][-1] - truth[-1, 2])) < yaw_effect + YAW_TOL_DEG
    # u0, in its standard error here (0.13 cm: with exact finger positions the Laplace
    # covariance is regular, unlike `known_edge`'s), plus the effect on u at the start.
    u_model = np.interp(tau[k[0]], np.asarray(model.trajectory.t), np.asarray(model.trajectory.u))
    u_effect = abs(truth[0, 3] - u_model)
    assert abs(result["u0"] - truth[0, 3]) < u_effect + K_SE * result["u0_stderr"], result["u0"]
    # The support pressure does not change the friction force of a translating object
    # (μ m g whatever the pressure), only its moment, and the bias comes from the still
    # samples the reference leaves untouched: both in `K_SE` standard errors.
    for name, true in (("mu", MU), ("bias_x", bias[0]), ("bias_y", bias[1])):
        value, se = result["params"][name]["value"], result["params"][name]["stderr"]
        assert abs(value - true) < K_SE * se, (name, value, se)


# The shared mismatched recordings (`../shared/data/mitpush-mismatch`, with its README):
# 24 pushes of rect1 written in the MIT format by a simulator that is not pushjax: a
# quasi-static model with uneven support pressure (the centre of pressure 1-5 mm off
# the centroid), friction varying by about ±8 % over the table, sliding contact, a
# ±40-90 % force vibration of wandering frequency, force bias, tip jitter, dropouts,
# out-of-order stamps and clock offsets. pushjax models none of it beyond the bias and
# a white vibration along the force.
SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "mitpush-mismatch"
#: rect1 in the files' object frame (side i from vertex i to i + 1, cm).
SHARED_VERTICES = [[4.5, 4.5], [-4.5, 4.5], [-4.5, -4.5], [4.5, -4.5]]
#: The scenario's support friction: a guess (the files' table: about 0.30, varying).
SHARED_MU = 0.3
#: A final error beyond this is a gross miss, which must never be reported `ok` (issue
#: 26's target on mismatched data; the objects move 0.7-4.7 cm, median 3.5).
GROSS_CM = 2.0


def test_shared_mismatched_recordings(mit, known_edge):
    """A third of the shared mismatched recordings (every third file: two on each side),
    read as written (stamps out of order are put in order), estimated on their known
    side with the scenario's guesses (μ fitted from 0.3, μ_c = 0.15, the bias) and
    scored against their own motion capture: every estimate finite and every flag with
    its sentence; no final error above `GROSS_CM` reported `ok` (of all 24, one file
    ends that far off, `i=0 s=0.520`, flagged `left_contact`; it is among these); the
    median final error within `POSITION_TOL`, the accuracy asked of the fits above
    (measured on all 24: 0.25 cm, where the object-does-not-move baseline misses by
    2.2 cm). The window is padded to `known_edge`'s length, and one fit program serves
    every file of the same sample rate and substeps (its static settings; asserted).

    Not asserted, because it does not hold yet (issue 26): an `ok` fit's u₀ within a
    few of its standard errors. The unfitted support pressure's consider term (step 7
    of `fit_recording`) covers the two `ok` fits that start 1.4 cm off (`i=0 s=0.303`)
    and 11° off (`i=0 s=0.429`): their u₀ errors, 1.4 and 1.5 cm, are within their
    standard errors (1.7 cm). It does not cover the simulator's centre of pressure off
    the centroid, which a symmetric pressure cannot mimic: here `i=1 s=0.138` is `ok`
    with u₀ 0.51 cm off, 5.8 standard errors (0.088 cm).
    `benchmarks/estimate_mismatch.py` reports these counts over all 24."""
    if not (SHARED / "truth.json").is_file():
        pytest.skip(f"no shared data at {SHARED}")
    files = json.loads((SHARED / "truth.json").read_text())["files"][::3]
    # `known_edge`'s window length after the CLI's padding.
    _, _, path, _ = mit
    known = _system(mu=0.4)
    options = dict(fit=("u0", "mu", "bias"), loss="huber")
    window = prepare_recording(known, mitpush_recording(pushjax.read_mitpush(path), known),
                               **options).window  # fmt: skip
    size = _cli_samples(window)
    finals, baselines, settings = [], [], set()
    with _compiled_programs() as compiled:
        for entry in files:
            name, side = entry["file"], int(entry["side"])
            system = pushjax.PushSystem(
                pushjax.Polygon(SHARED_VERTICES), edge=side, finger_radius=R,
                support_mu=SHARED_MU, contact_mu=MU_C, mass=MASS,
            )  # fmt: skip
            recording = mitpush_recording(pushjax.read_mitpush(SHARED / name), system)
            problem = prepare_recording(system, recording, edge=side, num_samples=size, **options)
            settings.add((problem.estimator.sample_rate, problem.estimator.grid_substeps))
            estimate = fit_recording(problem)
            assert np.all(np.isfinite(estimate.pose)), name
            assert np.all(np.isfinite(estimate.pose_std)), name
            assert all(math.isfinite(v) for v, _ in estimate.params.values()), name
            status = list(estimate.status)
            if status != ["ok"]:
                assert "ok" not in status and len(estimate.status_messages) >= len(status)
                assert all(m.strip() for m in estimate.status_messages), name
            score = score_estimate(estimate, recording, system)
            finals.append(score["final_position_error_cm"])
            baselines.append(score["baseline"]["final_position_error_cm"])
            if finals[-1] > GROSS_CM:
                assert status != ["ok"], (name, finals[-1])
    assert len(_fit_programs(compiled)) <= len(settings), (compiled, settings)
    assert len(finals) == 8
    assert np.median(finals) < POSITION_TOL, (finals, baselines)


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
        # 57 periods back: gross disorder (a few periods would be put in order).
        data["tip_pose"][60][0] = data["tip_pose"][3][0]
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
        (["--pressure-std", "1.5"], "--pressure-std"),
        (["--pressure-std", "-0.1"], "--pressure-std"),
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
