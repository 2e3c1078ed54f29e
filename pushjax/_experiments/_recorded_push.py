r"""Pose and motion from a recorded push: the maximum-likelihood fit of a recording.

A recording gives the finger path and the force readings of one push of a known
object (`PushRecording`; pushjax's CSV or an MIT Push file, converted by the CLI).
`estimate_recording` answers where the object is and how it moves:

0. **The crop.** The recording is cut to the finger's motion with `CROP_MARGIN`
   (0.25 s) of rest before and after (`crop_mitpush`, `crop_recording`): rests of
   any length change neither the window nor the result, and a long file costs no
   more than its push.
1. **The push.** The finger path is a `pushjax.Push`: exactly
   (`pushjax.push_from_positions`) when the positions are exact, otherwise by the
   least-squares smoothing fit `pushjax.fit_push` (noisy tip positions).
2. **The window.** A real push starts from rest, ramps up, pushes at constant speed
   and stops. The model starts at the first sample where the fitted finger speed
   reaches `start_fraction` (10%) of its peak, with the object moving with the
   finger (`initial="rest"` relative to it: ω = 0, no slip), and ends at the last
   sample at `end_fraction` (90%) of the peak, where the finger begins to stop (past
   it the object slides on alone, which the contact model does not describe). The
   samples in between are `samples_used`.
3. **The guesses.** Force readings while the finger is still (before the ramp,
   speed below 1% of the peak) read the bias alone: their mean is the bias guess and
   their standard deviation the noise guess, and with `"bias"` fitted they enter the
   likelihood as a measurement of the bias (`MLEEstimator.offset_prior`: mean and
   standard error), which separates a bias along the push from the support friction.
   Without 10 of them the bias guess is the sensor's offset and the noise 5000 dyn.
   The contact angle on the finger starts at the circular median of the direction of
   $-\hat f$ over the window's first 20 readings above `force_threshold`
   (`pushjax.contact_angle`: the force on the finger points from the contact to its
   centre, up to the friction angle), and $s_0$ is searched within the friction
   angle of the scenario's μ_c and `S0_MARGIN` (30°) of it (`s0_bounds`): a
   contact outside the cone would contradict the force, and without the bound a fit
   can end on the far side of the finger.
4. **The fit.** `pushjax.MLEEstimator` on the raw force readings
   (`measurement="force"`), Coulomb contact when the scenario's μ_c is finite and
   nonzero (sliding and sticking with their switches; on the fixed grid of
   `pushjax.simulate_grid`, `forward="grid"`), a robust loss (default Huber),
   the unknowns $s_0$, $u_0$ and `fit` (e.g. μ, μ_c, the pressure share, the bias),
   on the known edge (`mle_fit`) or every pushable edge (the bank of `mle_edge_bank`,
   with their posterior probabilities, made of one `mle_fit` per edge in turn: the
   known-edge fit's compiled program serves every edge). The readings' noise model
   has vibration (`MLEEstimator(force_vibration=κ)`, first guess `VIBRATION_GUESS`):
   white noise σ_f across the predicted force, √(σ_f² + κ²|f|²) along it, for a
   force that swings in size while its direction, which tells where the contact is,
   holds. σ_f and κ are then re-estimated from the residuals (`noise_and_vibration`)
   and the fit repeated once with them, so that the standard errors use the noise of
   the data (`vibration=None`: isotropic noise, σ_f = 1.4826 × the median absolute
   deviation of all residuals).
5. **The answer.** The world pose (centroid and rotation of the scenario's vertices),
   the contact state and the centroid velocity along the window, with standard
   errors (delta method on the Laplace covariance).
6. **The checks** (`_recording_checks`): the standard errors are widened by the
   residuals' correlation in time and by what the fit does not know (step 7), and the
   status flags what the fit cannot vouch
   for (`not_identified`, `model_mismatch`, `short_window`, `left_contact`,
   `ambiguous`), each with a sentence; `ok` only when none fired.
7. **What the fit does not know.** Unless the support pressure β is fitted, the
   scenario's β is a guess with standard deviation `pressure_std` (default
   `PRESSURE_STD`: anywhere in [0, 1]). The fit is repeated with β moved by
   $\delta = \pm$`pressure_std` (towards the middle of its range), started from the
   first fit's state, and the shift of every estimate, $\Delta\hat x =
   \hat x(\beta + \delta) - \hat x(\beta)$, is added to its standard error in
   quadrature: $\sigma^2 = (\sqrt{\max(1,\tau)}\,\sigma_{\text{Laplace}})^2 + \Delta\hat x^2$
   (the consider covariance of Schmidt's filter, by a secant instead of a derivative,
   for β's whole range rather than a small step; `PushEstimate.pressure_shift`). The
   same compiled fit runs it: β is an array in the program. A fit at the moved β that
   fails leaves the standard errors as they were and makes the fit `not_identified`.

**Scoring** (`score_estimate`). Where the recording has the object's true pose, the
errors are taken at the samples of the window where it is valid: the final position
and yaw error (at the last such sample), the RMS pose error over time and the error of
$u_0$ (the true contact from the true pose at the first such sample, the distance
along the contact edge from its foot to the finger, against the estimate's contact at
that sample: $\hat u_0$ when the truth starts with the window). The baseline "the
object does not move" keeps the first true pose of the window and guesses $u_0$ at
the middle of the edge.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._errors import InputError
from .._estimators._mle import (
    MLEData,
    MLEEstimator,
    MLEStatus,
    edge_bank,
    fitted_sensor,
    mle_fit,
    predicted_readings,
    pushable_edges,
)
from .._estimators._base import positive_number
from .._estimators._mle._parameters import _system, _unpack
from .._model._dynamics import contact_frame
from .._model._push import Push, finger_motion
from .._model._system import PushSystem
from .._sensing._finger_path import pad_push, push_from_positions
from .._sensing._force_sensor import ForceSensor, sensor_force
from .._sensing._mitpush import MITPush, align_mitpush, stream_period
from .._sensing._push_fit import fit_push
from .._sensing._recording import Recording, RecordingError
from ._recording_checks import (
    MISMATCH_TAU,
    SHORT_FRACTION,
    ambiguous_minima,
    contact_left,
    long_run_variance_ratio,
    on_edge_end,
    refined_alternatives,
    unidentified_parameters,
)

__all__ = [
    "ESTIMATE_PARAMETERS",
    "PushEstimate",
    "PushRecording",
    "RecordingProblem",
    "crop_mitpush",
    "crop_recording",
    "csv_push_recording",
    "estimate_recording",
    "fit_recording",
    "mitpush_recording",
    "motion_span",
    "noise_and_vibration",
    "prepare_recording",
    "score_estimate",
    "true_contact",
]

#: The names of `estimate_recording(fit=...)` and the estimator's unknowns they stand
#: for (`u0` and `s0` are always estimated; naming them changes nothing).
ESTIMATE_PARAMETERS = {
    "u0": (),
    "s0": (),
    "mu": ("support_mu",),
    "mu_c": ("contact_mu",),
    "pressure": ("support_pressure",),
    "bias": ("force_offset",),
    "rotation": ("force_rotation",),
    "gain": ("force_gain",),
}
#: Report names of the estimator's fitted parameters.
_REPORT_NAMES = {
    "support_mu": "mu",
    "contact_mu": "mu_c",
    "support_pressure": "pressure",
    "force_offset_0": "bias_x",
    "force_offset_1": "bias_y",
    "force_rotation": "rotation",
    "force_gain_0": "gain_x",
    "force_gain_1": "gain_y",
}
#: The first guess of the readings' vibration κ (`MLEEstimator.force_vibration`: the
#: relative standard deviation of the force along itself); the noise refit estimates it
#: from the residuals (`noise_and_vibration`).
VIBRATION_GUESS = 0.25
#: The values of κ that `noise_and_vibration` compares.
VIBRATION_GRID = np.linspace(0.0, 2.0, 401)
#: The default standard deviation of the support pressure β when it is not fitted
#: (`estimate_recording(pressure_std=...)`): β anywhere in its range [0, 1] with equal
#: odds, σ = 1/√12. A real object rests unevenly and nobody knows how, so its pressure
#: is a consider parameter (Schmidt): not fitted, but its uncertainty enters every
#: standard error (`fit_recording`, step 7 of the module docs).
PRESSURE_STD = 1.0 / math.sqrt(12.0)
#: Fewest samples in the model's window.
MIN_WINDOW = 20
#: The noise guess (dyn) when the recording has no still samples before the push.
DEFAULT_FORCE_NOISE = 5000.0
#: The interval s₀ is searched in (`MLEEstimator(s0_bounds=...)`): the contact angle of
#: the first readings' force ± (the friction angle atan μ_c of the scenario + this
#: margin, rad). The margin covers the direction's error in the first readings (bias,
#: noise) and the contact's roll while they are taken; a fit on an end of the interval
#: is `not_identified`. Without it a fit can flip to the far side of the finger.
S0_MARGIN = math.pi / 6
#: The `not_identified` sentence of a fit with s₀ on an end of its interval.
S0_AT_BOUND = (
    "s0 sits on an end of its interval (the force's direction in the first readings, "
    "± the friction angle and a margin)"
)
#: Rest kept before and after the finger's motion when a recording is cropped (s):
#: enough still readings for the bias (60 at 250 Hz), and no more, so that a long
#: rest changes nothing (`crop_mitpush`).
CROP_MARGIN = 0.25
#: MIT Push files are resampled at their tip rate rounded to a multiple of this (Hz).
RATE_QUANTUM = 10.0
#: The span (s) over which the finger's displacement tells motion from rest.
MOTION_WINDOW = 0.1
#: Extra span (s) of the wrench and pose streams in a crop: their clocks are off the
#: tip clock by a few ms.
CLOCK_SLACK = 0.05


@dataclass(frozen=True)
class PushRecording:
    """A recorded push as `estimate_recording` reads it (NumPy float64; cm, s, dyn, rad).

    - `t`: `(N,)` uniform sample times from 0, s; `t0`: the recording clock's time at
      `t = 0` (Unix s for MIT Push files, 0 for pushjax CSV).
    - `finger`: `(N, 2)` finger-centre positions, cm.
    - `raw`: `(N, 2)` raw force readings, dyn; `raw_valid`: `(N,)` which are readings.
    - `sensor`: the known part of the force sensor (`raw = diag(k) R(δ)ᵀ f + b`); the
      default is the identity (the readings are the world-frame force on the finger,
      as in MIT Push files).
    - `truth`, `truth_valid`: `(N, 3)` the object's true centroid pose (cm, cm, rad)
      and where it is known (motion capture has dropouts), or None.
    - `source`: a name for messages.
    """

    t: np.ndarray
    finger: np.ndarray
    raw: np.ndarray
    raw_valid: np.ndarray
    t0: float = 0.0
    sensor: ForceSensor = field(default_factory=ForceSensor)
    truth: np.ndarray | None = None
    truth_valid: np.ndarray | None = None
    source: str = "<recording>"


@dataclass(frozen=True)
class PushEstimate:
    r"""The answer of `estimate_recording` for one recording (NumPy; cm, s, rad, dyn).

    - `edge`, `edge_probabilities` (`{edge: p}`, or None for a known edge).
    - `params`: `{name: (value, stderr)}` of every unknown (`s0`, `u0` in cm, `mu`,
      `mu_c`, `pressure`, `bias_x`, `bias_y` in dyn, ...).
    - `t`: `(K,)` the window's times on the recording's clock (`t0` added); `states`
      `(K, 4)` `(s, u, ω, v_T)`; `pose`, `pose_std` `(K, 3)` centroid x, y and θ;
      `u_std` `(K,)`; `velocity` `(K, 2)` the centroid's world velocity, cm/s.
    - `force`, `predicted_force`: `(K, 2)` measured and fitted world force on the
      finger (bias removed), dyn; `force_valid` `(K,)`.
    - `loss`: the minimised cost (the robust χ² of the whitened residuals);
      `samples_used`; `force_noise` (dyn) and `force_vibration` (κ, None without
      the vibration model): the noise model's values after the refit (`fit_recording`);
      `window`: the first and last sample index used.
    - `status`: labels, `("ok",)` or the flags of `pushjax._experiments._recording_checks`
      (`not_identified`, `model_mismatch`, `short_window`, `left_contact`,
      `ambiguous`) and of `MLEStatus` (`at_bound`, `ill_conditioned`, `failed`);
      `status_messages`: one sentence for each flag, saying what fired and why.
    - `stderr_inflation`: the factor $\sqrt{\max(1, \tau)}$ by which every standard
      error above was multiplied (τ, the residuals' long-run variance ratio, is
      `residual_tau`); `alternatives`: `[(u₀, Δχ²), ...]` other contacts the data
      cannot rule out (`ambiguous`).
    - `pressure_shift`: the consider term of the unfitted support pressure (module
      docs, step 7), added in quadrature to the standard errors above, or None when β
      is fitted or `pressure_std` is 0: `{"std": σ_β, "delta": δ, "params": {name:
      Δ}, "final_pose": (Δx, Δy, Δθ)}`.
    - `source`: the recording's name; `system`: the object with the fitted parameters
      (μ, μ_c, β) and the chosen edge; `push`: the finger motion of the window (t = 0
      at its start).
    """

    source: str
    edge: int
    edge_probabilities: dict | None
    params: dict
    t: np.ndarray
    states: np.ndarray
    pose: np.ndarray
    pose_std: np.ndarray
    u_std: np.ndarray
    velocity: np.ndarray
    force: np.ndarray
    predicted_force: np.ndarray
    force_valid: np.ndarray
    loss: float
    samples_used: int
    force_noise: float
    status: tuple
    window: tuple
    system: PushSystem = field(repr=False)
    push: Push = field(repr=False)
    status_messages: tuple = ()
    stderr_inflation: float = 1.0
    residual_tau: float = 1.0
    alternatives: tuple = ()
    force_vibration: float | None = None
    pressure_shift: dict | None = None

    @property
    def u0(self) -> tuple[float, float]:
        return self.params["u0"]

    @property
    def final_pose(self) -> np.ndarray:
        return self.pose[-1]


def csv_push_recording(
    recording: Recording, sensor: ForceSensor | None = None, *, crop: bool = True
) -> PushRecording:
    """A pushjax CSV recording (`pushjax.read_recording`) as a `PushRecording`.

    `sensor` is the force sensor's known calibration (e.g. from `pushjax calibrate`;
    default the identity); `crop` cuts it to the push with `CROP_MARGIN` s of rest
    (`crop_recording`; default True). The CSV has no true pose, so there is no score.
    """
    out = PushRecording(
        t=recording.t,
        finger=recording.finger,
        raw=recording.raw,
        raw_valid=np.ones(recording.num_samples, bool),
        sensor=ForceSensor() if sensor is None else sensor,
        source=recording.source,
    )
    return crop_recording(out) if crop else out


def motion_span(t, positions) -> tuple[float, float] | None:
    r"""The times `(first, last)` of the finger's motion in a path, or None if it never
    moves; the crop of `crop_mitpush` and `crop_recording`.

    The finger moves at sample k when its displacement over the next `MOTION_WINDOW`
    s, $\lVert p_{k+w} - p_k\rVert$, exceeds a quarter of the largest such
    displacement: a threshold set by the push itself, so that position jitter at rest
    and the length of the rests do not move it. `first` and `last` are the centres of
    the first and the last such window: within a few hundredths of a second of the
    motion's start and end at the speeds of a push. `t` `(N,)` increasing (s),
    `positions` `(N, 2)`.
    """
    t = np.asarray(t, float)
    p = np.asarray(positions, float)
    if t.shape[0] < 3:
        return None
    period = float(np.median(np.diff(t)))
    w = max(1, int(round(MOTION_WINDOW / period)))
    if t.shape[0] <= w:
        return None
    d = np.linalg.norm(p[w:] - p[:-w], axis=1)
    top = float(d.max())
    if not top > 0:
        return None
    moving = np.flatnonzero(d > 0.25 * top)
    return float(t[moving[0] + w // 2]), float(t[moving[-1] + w // 2])


def crop_mitpush(push: MITPush, margin: float = CROP_MARGIN) -> MITPush:
    """`push` cut to the finger's motion (`motion_span` of its tip stream) with `margin`
    s of rest before and after, each stream by its own stamps (the wrench and pose
    streams `CLOCK_SLACK` s wider, for their clock offsets).

    The rest beyond the margin tells the estimate nothing that the margin does not
    (the bias is constant), so cropping makes the result independent of how long the
    recording rests, and the memory and time of the fit independent of its length.
    Unchanged when the finger never moves or the recording is shorter.
    """
    span = motion_span(push.tip[:, 0], push.tip[:, 1:3])
    if span is None:
        return push
    lo, hi = span[0] - margin, span[1] + margin

    def cut(rows, slack):
        keep = (rows[:, 0] >= lo - slack) & (rows[:, 0] <= hi + slack)
        return rows if keep.all() else rows[keep]

    tip = cut(push.tip, 0.0)
    if tip.shape[0] == push.tip.shape[0]:
        return push
    return dataclasses.replace(
        push,
        tip=tip,
        wrench=cut(push.wrench, CLOCK_SLACK),
        object_pose=cut(push.object_pose, CLOCK_SLACK),
    )


def crop_recording(recording: PushRecording, margin: float = CROP_MARGIN) -> PushRecording:
    """`recording` cut to the finger's motion with `margin` s of rest before and after
    (`crop_mitpush` for a `PushRecording`); its `t` restarts at 0 and `t0` moves with it."""
    span = motion_span(recording.t, recording.finger)
    if span is None:
        return recording
    keep = np.flatnonzero((recording.t >= span[0] - margin) & (recording.t <= span[1] + margin))
    if keep.size == recording.t.shape[0]:
        return recording
    i0, i1 = int(keep[0]), int(keep[-1]) + 1
    t_start = float(recording.t[i0])

    def part(a):
        return None if a is None else np.asarray(a)[i0:i1]

    return dataclasses.replace(
        recording,
        t=np.asarray(recording.t)[i0:i1] - t_start,
        finger=part(recording.finger),
        raw=part(recording.raw),
        raw_valid=part(recording.raw_valid),
        t0=recording.t0 + t_start,
        truth=part(recording.truth),
        truth_valid=part(recording.truth_valid),
    )


def grid_rate(tip_times) -> float:
    """The rate (Hz) of the grid an MIT Push file is resampled on: its tip stream's
    rate (1 / `stream_period`, as `pushjax.align_mitpush` takes it) rounded to a
    multiple of `RATE_QUANTUM`.

    The dataset's tip streams run at slightly different rates (237.6, 240.2, 242.9 Hz
    ...); the fit's sample rate is part of its compiled program, so without the
    rounding every file compiled its own fit. Resampling at a rate within 1 % of the
    stream's changes the readings by interpolation only."""
    tip_times = np.asarray(tip_times, float)
    if tip_times.size < 2 or not np.all(np.isfinite(tip_times)):
        return RATE_QUANTUM
    period = stream_period(tip_times)
    return max(RATE_QUANTUM, RATE_QUANTUM * round(1.0 / (period * RATE_QUANTUM)))


def mitpush_recording(
    push: MITPush, system: PushSystem, *, crop: bool = True, **align
) -> PushRecording:
    r"""An MIT Push file (`pushjax.read_mitpush`) as a `PushRecording` of `system`'s object.

    **Arguments:** `push` (the `pushjax.MITPush`), `system` (the object: its polygon's
    centroid in its own frame), `crop` (cut the streams to the push with
    `CROP_MARGIN` s of rest, `crop_mitpush`; default True), and `align`, keyword
    arguments of `pushjax.align_mitpush` (clock offsets, rate, largest gap).

    The streams are resampled on the tip clock (`pushjax.align_mitpush`), at the tip
    stream's rate rounded to `RATE_QUANTUM` (`grid_rate`) unless `align` gives one. The
    readings are the world-frame force on the probe with its bias (identity sensor).
    The true pose of the object's frame becomes that of its centroid,
    $p_c = p_o + R(\psi)\,o$ with $o$ = `system.polygon.origin` (the centroid
    in the frame the scenario's vertices are given in) and the yaw ψ.
    """
    push = crop_mitpush(push) if crop else push
    if "rate" not in align:
        align["rate"] = grid_rate(push.tip[:, 0])
    a = align_mitpush(push, **align)
    yaw = a.object_pose[:, 2]
    ox, oy = (float(v) for v in np.asarray(system.polygon.origin))
    centre = a.object_pose[:, :2] + np.stack(
        [np.cos(yaw) * ox - np.sin(yaw) * oy, np.sin(yaw) * ox + np.cos(yaw) * oy], axis=1
    )
    return PushRecording(
        t=a.t,
        finger=a.tip,
        raw=a.force,
        raw_valid=np.asarray(a.force_valid, bool),
        t0=float(a.t0),
        sensor=ForceSensor(),
        truth=np.concatenate([centre, yaw[:, None]], axis=1),
        truth_valid=np.asarray(a.object_valid, bool),
        source=a.source,
    )


def _estimator_fit(fit) -> tuple[str, ...]:
    names = []
    for name in fit:
        if name not in ESTIMATE_PARAMETERS:
            raise InputError(
                f"estimate.fit: {name!r} is not one of {', '.join(ESTIMATE_PARAMETERS)}"
            )
        names += ESTIMATE_PARAMETERS[name]
    return tuple(dict.fromkeys(names))


def recording_push(recording: PushRecording) -> Push:
    """The finger's `Push` over the recording: exact if it can be, else smoothed."""
    try:
        push, _ = push_from_positions(recording.t, recording.finger, source=recording.source)
        return push
    except RecordingError:
        return fit_push(recording.t, recording.finger, source=recording.source).push


def push_after(push: Push, t_start: float) -> Push:
    """`push` restarted at `t_start`: the same finger motion, with t = 0 at `t_start`."""
    p, v, _ = (np.asarray(x) for x in finger_motion(push, t_start))
    durations = np.asarray(push.durations)
    ends = np.cumsum(durations)
    starts = ends - durations
    rows = []
    for start, end, acc in zip(starts, ends, np.asarray(push.accelerations), strict=True):
        if end > t_start:
            rows.append([end - max(start, t_start), *acc])
    return Push(v, np.asarray(rows).reshape(-1, 3), position=p)


#: Arrays of the per-recording helpers below are padded to a multiple of this many rows
#: (the push to at least `SEGMENTS` segments): recordings of other lengths then share
#: their compiled programs instead of compiling every primitive for every length.
ROWS = 256
SEGMENTS = 8


def _padded(x: np.ndarray) -> np.ndarray:
    """`x` with its last row repeated up to a multiple of `ROWS` rows."""
    x = np.asarray(x)
    extra = -x.shape[0] % ROWS
    return np.concatenate([x, np.repeat(x[-1:], extra, axis=0)]) if extra else x


def _padded_push(push: Push) -> Push:
    """`push` padded (`pad_push`) to at least `SEGMENTS` segments."""
    return pad_push(push, max(SEGMENTS, int(push.durations.shape[0])))


@eqx.filter_jit
def _speed_at(push: Push, t):
    return jnp.linalg.norm(jax.vmap(lambda s: finger_motion(push, s)[1])(t), axis=1)


def _speeds(push: Push, t: np.ndarray) -> np.ndarray:
    """The finger's speed (cm/s) at the times `t`."""
    return np.asarray(_speed_at(_padded_push(push), jnp.asarray(_padded(t))))[: len(t)]


@eqx.filter_jit
def _forces(sensor: ForceSensor, raw):
    """The world-frame forces `(K, 2)` of raw readings `(K, 2)` (`sensor_force`)."""
    return jax.vmap(lambda r: sensor_force(sensor, r))(raw)


def _world_forces(sensor: ForceSensor, raw: np.ndarray) -> np.ndarray:
    return np.asarray(_forces(sensor, jnp.asarray(_padded(raw))))[: len(raw)]


@eqx.filter_jit
def _velocities(push: Push, system: PushSystem, states, times):
    """The centroid's world velocity `(K, 2)` (cm/s) along states `(K, 4)` at `times`,
    and the contact normals `(K, 2)` (from the finger's centre to the contact)."""

    def one(x, tau):
        _, v_F, _ = finger_motion(push, tau)
        _, n, tangent = contact_frame(system, x[0])
        v_n = jnp.dot(v_F, n) - x[1] * x[2]
        return x[3] * tangent + v_n * n, n

    return jax.vmap(one)(states, times)


def _circular_median(angles: np.ndarray) -> float:
    """The angle minimising the summed angular distance to `angles` (on a fine grid)."""
    grid = np.linspace(-np.pi, np.pi, 3601)
    dist = np.abs(np.angle(np.exp(1j * (grid[:, None] - angles[None, :]))))
    return float(grid[np.argmin(dist.sum(axis=1))])


def true_contact(system: PushSystem, finger, pose) -> tuple[int, float, float]:
    """The contact a true pose implies: `(edge, u, gap)` for a finger at `finger` (cm).

    **Arguments:** `system` (the object and finger radius; its own `edge` is not
    used), `finger` `(2,)` the finger centre (cm) and `pose` `(3,)` the object's true
    centroid pose (cm, cm, rad).

    For each pushable edge, the finger sits against it when the distance of the
    finger centre from the edge's line is $r$; `gap` is that distance less $r$ (cm),
    and the edge with the smallest |gap| among those the finger is beside is returned,
    with `u` the contact's position along it (cm, `PushSystem.u_lo`..`u_hi`).
    """
    x, y, theta = (float(v) for v in pose)
    c, s = math.cos(theta), math.sin(theta)
    rot = np.array([[c, -s], [s, c]])
    # The finger centre in the body frame (centroid at the origin).
    q = rot.T @ (np.asarray(finger, float) - np.array([x, y]))
    poly = system.polygon
    best = None
    for e in pushable_edges(system):
        n_b = np.asarray(poly.edge_normal[e])
        t_b = np.asarray(poly.edge_tangent[e])
        d = float(poly.edge_distance[e])
        # n_b is the inward normal: the edge's points are -d n_b + u t_b, and a finger
        # against it has its centre at -(d + r) n_b + u t_b (`pushjax.world_pose`).
        gap = -float(q @ n_b) - d - float(system.finger_radius)
        along = float(q @ t_b)
        lo, hi = float(poly.edge_u_lo[e]), float(poly.edge_u_hi[e])
        beside = lo - 1e-9 <= along <= hi + 1e-9
        score = abs(gap) if beside else abs(gap) + min(abs(along - lo), abs(along - hi))
        if best is None or score < best[0]:
            best = (score, e, along, gap)
    _, e, along, gap = best
    return int(e), along, gap


def estimate_recording(
    system: PushSystem,
    recording: PushRecording,
    *,
    edge=None,
    fit=("mu", "bias"),
    loss: str = "huber",
    contact: str | None = None,
    start_fraction: float = 0.1,
    end_fraction: float = 0.9,
    force_threshold: float | None = None,
    num_samples: int | None = None,
    starts: int = 12,
    refit_noise: bool = True,
    forward: str = "grid",
    vibration: float | None = VIBRATION_GUESS,
    pressure_std: float = PRESSURE_STD,
) -> PushEstimate:
    """The maximum-likelihood pose and motion of one recorded push (module docs).

    **Arguments**

    - `system`: the object, finger and friction guesses (`pushjax.PushSystem`; its
      `edge` is the contact edge unless `edge` says otherwise).
    - `recording`: the `PushRecording`.
    - `edge`: None (the system's), an edge index, or `"auto"` (every pushable edge,
      weighed by the Laplace evidence).
    - `fit`: names from `ESTIMATE_PARAMETERS` besides `u0` (default `("mu", "bias")`:
      the support friction and the bias, which a user rarely knows; the scenario's
      values are only the guesses the fit starts from).
    - `loss`: `"huber"` (default), `"cauchy"` or `"gaussian"`.
    - `contact`: the contact model (`pushjax.MLEEstimator`; default from μ_c).
    - `start_fraction`, `end_fraction`: the window (module docs).
    - `force_threshold`: readings (less the bias guess) weaker than this (dyn) give no
      contact angle guess (default 5 times the noise guess).
    - `num_samples`: pad the window to this many samples (masked), so that recordings
      of different lengths share one compiled fit; default the window's own length.
    - `starts`: the restart grid of u₀ (`MLEEstimator.starts`).
    - `refit_noise`: re-estimate the force noise from the residuals and fit again.
    - `vibration`: the first guess of the readings' vibration κ (module docs, step 4;
      default `VIBRATION_GUESS`), or None for isotropic force noise.
    - `forward`: the forward model of Coulomb contact (`MLEEstimator.forward`): `"grid"`
      (default: `pushjax.simulate_grid`, whose program compiles about 5 times faster,
      with forces within ~1 % of the readings' noise of `pushjax.simulate`'s) or
      `"events"`. Frictionless and rolling contact always use their one solve.
    - `pressure_std`: the standard deviation of the scenario's support pressure β
      when `"pressure"` is not in `fit` (module docs, step 7; default `PRESSURE_STD`,
      β anywhere in [0, 1]); 0 when β is known.

    Raises `pushjax.RecordingError` (one line) when the finger never pushes or never
    touches the object, and `pushjax.InputError` on bad options.
    """
    problem = prepare_recording(
        system,
        recording,
        edge=edge,
        fit=fit,
        loss=loss,
        contact=contact,
        start_fraction=start_fraction,
        end_fraction=end_fraction,
        force_threshold=force_threshold,
        num_samples=num_samples,
        starts=starts,
        forward=forward,
        vibration=vibration,
        pressure_std=pressure_std,
    )
    return fit_recording(problem, refit_noise=refit_noise)


@dataclass(frozen=True)
class RecordingProblem:
    """A recording made ready for the fit (`prepare_recording`): the estimator on the
    window's push, its data (padded), the window `(i_s, i_e)`, whether to run the edge
    bank, the recording and its full push, `moving_samples`, the samples during
    which the finger moves (`motion_span`; `short_window` counts against it), and
    `pressure_std`, the support pressure's standard deviation where it is not fitted
    (0: known; module docs, step 7)."""

    estimator: MLEEstimator
    data: MLEData
    window: tuple
    bank: bool
    recording: PushRecording
    push: Push
    moving_samples: int = 0
    pressure_std: float = 0.0


def prepare_recording(
    system: PushSystem,
    recording: PushRecording,
    *,
    edge=None,
    fit=("mu", "bias"),
    loss: str = "huber",
    contact: str | None = None,
    start_fraction: float = 0.1,
    end_fraction: float = 0.9,
    force_threshold: float | None = None,
    num_samples: int | None = None,
    starts: int = 12,
    forward: str = "grid",
    vibration: float | None = VIBRATION_GUESS,
    pressure_std: float = PRESSURE_STD,
) -> RecordingProblem:
    """Steps 1–3 of the module docs: the push, the window, the guesses and the data.

    **Arguments:** `system`, `recording`, `edge`, `fit`, `loss`, `contact`,
    `start_fraction`, `end_fraction`, `force_threshold`, `num_samples`, `starts`,
    `forward`, `vibration` and `pressure_std`, as for `estimate_recording`. **Returns** a
    `RecordingProblem`. Raises
    `pushjax.RecordingError` (one line) when the finger never pushes or never touches
    the object.
    """
    names = _estimator_fit(fit)
    if edge not in (None, "auto"):
        if isinstance(edge, bool) or not isinstance(edge, int | np.integer):
            raise InputError(f"estimate.edge: must be an edge index or 'auto', got {edge!r}")
        if edge not in pushable_edges(system):
            raise InputError(
                f"estimate.edge: {edge} is not a pushable edge of the object; choose from "
                f"{pushable_edges(system)}"
            )
    pressure_std = positive_number(pressure_std, "estimate.pressure_std", allow_zero=True)
    if pressure_std > 1.0:
        raise InputError(
            "estimate.pressure_std: must be at most 1 (the support pressure's standard "
            f"deviation, on its range [0, 1]), got {pressure_std!r}"
        )
    if not 0.0 < start_fraction < end_fraction <= 1.0:
        raise InputError(
            "estimate: need 0 < start_fraction < end_fraction <= 1, got "
            f"{start_fraction}, {end_fraction}"
        )
    src = recording.source
    t = np.asarray(recording.t, float)
    h = float((t[-1] - t[0]) / (t.shape[0] - 1))
    push = recording_push(recording)
    speed = _speeds(push, t)
    peak = float(speed.max())
    if not peak > 0:
        raise RecordingError(f"{src}: the finger never moves")
    moving = np.flatnonzero(speed >= start_fraction * peak)
    i_s = int(moving[0])
    cruising = np.flatnonzero(speed >= end_fraction * peak)
    i_e = int(cruising[-1])
    if i_e - i_s + 1 < MIN_WINDOW:
        raise RecordingError(
            f"{src}: the finger pushes for only {i_e - i_s + 1} samples "
            f"({(i_e - i_s) * h:.3g} s); the estimate needs >= {MIN_WINDOW}"
        )
    # Guesses from the still samples before the push.
    still = np.flatnonzero((speed < 0.01 * peak) & recording.raw_valid)
    still = still[still < i_s]
    prior = None
    if still.size >= 10:
        bias0 = recording.raw[still].mean(axis=0)
        spread = recording.raw[still].std(axis=0, ddof=1)
        noise0 = float(spread.mean())
        noise0 = noise0 if noise0 > 0 else DEFAULT_FORCE_NOISE
        if "force_offset" in names and (spread > 0).all():
            prior = (bias0, spread / np.sqrt(still.size))
    else:
        bias0 = np.asarray(recording.sensor.offset, float)
        noise0 = DEFAULT_FORCE_NOISE
    sensor0 = ForceSensor(
        offset=bias0, rotation=float(recording.sensor.rotation), gain=recording.sensor.gain
    )
    window = np.arange(i_s, i_e + 1)
    valid = np.asarray(recording.raw_valid[window], bool)
    f_world = _world_forces(sensor0, recording.raw[window])
    magnitude = np.linalg.norm(f_world, axis=1)
    threshold = 5.0 * noise0 if force_threshold is None else float(force_threshold)
    strong = np.flatnonzero(valid & (magnitude > threshold))
    if strong.size < MIN_WINDOW // 2:
        raise RecordingError(
            f"{src}: the finger never touches the object: only {strong.size} force readings "
            f"above {threshold:.3g} dyn while it pushes (t = {t[i_s]:.3g} to {t[i_e]:.3g} s)"
        )
    first = strong[:20]
    phi0 = _circular_median(np.arctan2(-f_world[first, 1], -f_world[first, 0]))
    s0_guess = float(system.finger_radius) * phi0
    # The force lies in the friction cone about the contact normal: s₀ is searched
    # within the friction angle (and `S0_MARGIN`) of the first readings' direction.
    half_width = float(system.finger_radius) * (
        float(np.arctan(float(system.contact_mu))) + S0_MARGIN
    )
    s0_bounds = (s0_guess - half_width, s0_guess + half_width)
    # The data on the window, padded (masked) to `num_samples`.
    K = window.size
    size = K if num_samples is None else int(num_samples)
    if size < K:
        raise InputError(f"estimate.num_samples: {size} is fewer than the window's {K}")
    times = h * np.arange(size)
    raw = np.zeros((size, 2))
    raw[:K] = recording.raw[window]
    raw_valid = np.zeros(size, bool)
    raw_valid[:K] = valid
    data = MLEData(
        jnp.asarray(times),
        jnp.full(size, s0_guess),
        jnp.asarray(np.arange(size) < K),
        jnp.asarray(raw),
        jnp.asarray(raw_valid),
    )
    model_push = push_after(push, float(t[i_s]))
    model_push = _padded_push(model_push)
    settings = dict(
        measurement="force",
        contact=contact,
        fit=names,
        force_sensor=sensor0,
        force_noise=noise0,
        force_vibration=vibration,
        # Rounded to 1e-9 Hz: the rate is static in the compiled fit, and grids of one
        # rate (`grid_rate`) give 1/h that differ in the last bits from file to file.
        sample_rate=float(np.round(1.0 / h, 9)),
        loss=loss,
        starts=starts,
        offset_prior=prior,
        s0_bounds=s0_bounds,
    )
    fit_system = (
        system if edge in (None, "auto") else eqx.tree_at(lambda s: s.edge, system, jnp.asarray(edge))
    )
    est = MLEEstimator(fit_system, model_push, **settings)
    if est.contact == "coulomb" and forward == "grid":
        est = MLEEstimator(fit_system, model_push, forward="grid", **settings)
    # The push's samples, from the finger's path itself (the smoothed push's speed
    # need not fall to zero in the rests of a cropped recording).
    span = motion_span(t, recording.finger)
    moving_samples = 0 if span is None else int(np.sum((t >= span[0]) & (t <= span[1])))
    consider = 0.0 if "support_pressure" in names else pressure_std
    return RecordingProblem(
        est, data, (i_s, i_e), edge == "auto", recording, push, moving_samples, consider
    )


def fit_recording(problem: RecordingProblem, *, refit_noise: bool = True) -> PushEstimate:
    """Steps 4–5 of the module docs: the fit, and its repeat with the residuals' noise.

    **Arguments:** `problem` (a `RecordingProblem` from `prepare_recording`) and
    `refit_noise` (re-estimate the force noise, and the vibration where the
    estimator models it, from the residuals and fit again, default True). **Returns**
    a `PushEstimate`.
    """
    est, data, bank = problem.estimator, problem.data, problem.bank
    i_s, i_e = problem.window
    K = i_e - i_s + 1
    valid = np.asarray(data.raw_valid)[:K]
    noise0 = float(est.force_noise)

    def run(e, x0=NO_START):
        if bank:
            result = _bank_fn(e, data)
            k = int(np.argmax(np.asarray(result.probabilities)))
            return result, jax.tree.map(lambda a: a[k], result.fits)
        return None, _fit_fn(e, data, jnp.asarray(x0))

    bank_result, best = run(est)
    first_u0 = None
    noise = noise0
    if refit_noise:
        first_u0 = float(np.asarray(best.theta)[1])
        residual, force = _raw_residuals(est, data, best.theta, K, valid, bank_result)
        if est.force_vibration is None:
            noise, kappa = _mad(residual.reshape(-1)), None
        else:
            noise, kappa = noise_and_vibration(residual, force)
        if np.isfinite(noise) and noise > 0:
            est = eqx.tree_at(lambda x: x.force_noise, est, jnp.asarray(noise))
            if kappa is not None:
                est = eqx.tree_at(lambda x: x.force_vibration, est, jnp.asarray(kappa))
            # Started from the first fit's contact as well as from the grid's minima
            # (the grid at the guesses of μ and the bias: a grid at the first fit's
            # values favours its basin, and missed lower ones). The bank starts each
            # edge from the grid alone.
            bank_result, best = run(est, NO_START if bank else np.asarray(best.states[0]))
        else:
            noise = noise0
    estimate, normals = _estimate(
        est, data, bank_result, best, problem.recording, problem.push, i_s, i_e, noise
    )
    shift = None
    if problem.pressure_std > 0:
        shift = _pressure_shift(est, data, bank_result, best, problem.pressure_std, K)
    return _checked(estimate, normals, est, data, best, problem, first_u0, shift)


def _pressure_shift(est, data, bank_result, best, std: float, K: int) -> dict:
    """The consider term of the support pressure (module docs, step 7): the fit
    repeated with β moved by δ = ±`std` (towards the middle of [0, 1]; the step shrunk
    to the room left in the range, and the shift scaled back up to `std`), from the
    first fit's state. **Returns** `{"std", "delta", "params": {name: Δ}, "pose": (K,
    3) Δ, "u": (K,) Δ, "finite": bool}` (the estimator's parameter names)."""
    est = _with_edge(est, bank_result)
    beta = float(est.system.support_pressure)
    up, down = 1.0 - beta, beta
    # The larger room is at least 1/2, so the step is never 0 (std > 0).
    delta = min(std, up) if up >= down else -min(std, down)
    scale = std / abs(delta)
    moved = eqx.tree_at(
        lambda x: x.system.support_pressure, est, jnp.asarray(beta + delta)
    )
    other = _fit_fn(moved, data, jnp.asarray(np.asarray(best.states[0])))
    d_theta = (np.asarray(other.theta) - np.asarray(best.theta)) * scale
    d_pose = np.asarray(other.pose)[:K] - np.asarray(best.pose)[:K]
    d_pose[:, 2] = _wrap(d_pose[:, 2])
    d_pose = d_pose * scale
    d_u = (np.asarray(other.states)[:K, 1] - np.asarray(best.states)[:K, 1]) * scale
    finite = bool(
        not int(other.status) & MLEStatus.FAILED
        and np.all(np.isfinite(d_theta))
        and np.all(np.isfinite(d_pose))
    )
    return {
        "std": std,
        "delta": delta,
        "params": dict(zip(est.parameter_names(), (float(d) for d in d_theta), strict=True)),
        "pose": d_pose,
        "u": d_u,
        "finite": finite,
    }


#: `_fit_fn`'s `x0` for a fit without a start of its own (at rest mid-edge): one array
#: type (float64, not weakly typed) for every call, so that they share one program.
NO_START = np.full(4, np.nan)


@eqx.filter_jit
def _fit_fn(est, data, x0):
    """`mle_fit` from the state `x0` (NaN: at rest mid-edge) and the restart grid."""
    return mle_fit(est, data, x0)


def _bank_fn(est, data):
    """`mle_edge_bank` of every pushable edge, made of `_fit_fn`'s fits one edge after
    another: one compiled program serves the bank, each of its edges and the known-edge
    fit (a vmapped bank is a second program as large, and on CPU its lanes wait for the
    slowest edge). The edge is an array leaf, so every edge reuses the program."""
    edges = pushable_edges(est.system)
    x0 = jnp.asarray(NO_START)
    fits = [
        _fit_fn(eqx.tree_at(lambda x: x.system.edge, est, jnp.asarray(e)), data, x0) for e in edges
    ]
    return edge_bank(edges, jax.tree.map(lambda *a: jnp.stack(a), *fits))


@eqx.filter_jit
def _predict(est, data, theta):
    return predicted_readings(est, data, theta)


def _with_edge(est: MLEEstimator, bank_result) -> MLEEstimator:
    """`est` on the bank's most probable edge (`EdgeBank.best`), if a bank ran. The
    edge is set as `_bank_fn` and `prepare_recording` set it (`jnp.asarray` of an
    int), so a fit on it reuses their compiled program."""
    if bank_result is None:
        return est
    edge = int(np.asarray(bank_result.best))
    return eqx.tree_at(lambda x: x.system.edge, est, jnp.asarray(edge))


def _raw_residuals(est, data, theta, K, valid, bank_result):
    """The raw readings' errors `(M, 2)` at θ (model less reading, valid samples of the
    window) and the predicted force `(M, 2)` in the readings' frame (the fitted offset
    removed)."""
    est = _with_edge(est, bank_result)
    predicted = np.asarray(_predict(est, data, theta)["raw"])[:K]
    offset = np.asarray(_fitted_sensor(est, theta).offset)
    error = (predicted - np.asarray(data.raw)[:K])[valid]
    return error, (predicted - offset)[valid]


def _along_across(error: np.ndarray, force: np.ndarray) -> np.ndarray:
    """The parts `(M, 2)` of errors `(M, 2)` along and across the forces `force`
    `(M, 2)` (counter-clockwise; a zero force leaves the error as it is)."""
    g2 = np.sum(force * force, axis=1)
    norm = np.sqrt(np.where(g2 > 0, g2, 1.0))
    d = np.where((g2 > 0)[:, None], force / norm[:, None], [1.0, 0.0])
    along = np.sum(error * d, axis=1)
    across = error[:, 1] * d[:, 0] - error[:, 0] * d[:, 1]
    return np.stack([along, across], axis=1)


def _mad(x: np.ndarray) -> float:
    """1.4826 × the median absolute deviation: σ of Gaussian samples, robustly."""
    return 1.4826 * float(np.median(np.abs(x - np.median(x))))


def noise_and_vibration(error: np.ndarray, force: np.ndarray) -> tuple[float, float]:
    r"""The force noise σ_f (dyn) and the vibration κ of the readings' errors.

    **Arguments:** `error` `(M, 2)` the readings' errors and `force` `(M, 2)` the
    predicted force (both in the readings' frame, dyn). **Returns** `(σ_f, κ)`.

    The model of `MLEEstimator(force_vibration=κ)`: across the predicted force the
    error is the noise alone, so σ_f is 1.4826 × the median absolute deviation of the
    part across (robust to the model's own misses); along it the variance is
    $\sigma_f^2 + \kappa^2\lVert g\rVert^2$, and κ maximises the Gaussian
    likelihood of the parts along over `VIBRATION_GRID` (a grid of 0 to 2 in steps of
    0.005: a reading scaled by (1 ± 2) is not a force sensor's).
    """
    g2 = np.sum(force * force, axis=1)
    along, across = _along_across(error, force).T
    use = g2 > 0
    if use.sum() < 2:  # no force to tell along from across
        return _mad(error.reshape(-1)), 0.0
    sigma = _mad(across[use])
    if not (np.isfinite(sigma) and sigma > 0):
        return sigma, 0.0
    var = sigma**2 + VIBRATION_GRID[:, None] ** 2 * g2[use][None, :]
    nll = np.sum(along[use][None, :] ** 2 / var + np.log(var), axis=1)
    return sigma, float(VIBRATION_GRID[int(np.argmin(nll))])


def _estimate(est, data, bank_result, best, recording, push, i_s, i_e, noise):
    """The `PushEstimate` of a fit (its status still empty) and the contact normals
    `(K, 2)` along the window (from the finger's centre to the contact), which
    `_checked` needs."""
    est = _with_edge(est, bank_result)
    K = i_e - i_s + 1
    system = est.system
    names = est.parameter_names()
    theta = np.asarray(best.theta)
    theta_std = np.asarray(best.theta_std)
    params = {}
    for name, value, std in zip(names, theta, theta_std, strict=True):
        params[_REPORT_NAMES.get(name, name)] = (float(value), float(std))
    states = np.asarray(best.states)[:K]
    pose = np.asarray(best.pose)[:K]
    pose_std = np.asarray(best.pose_std)[:K]
    u_std = np.asarray(best.states_std)[:K, 1]
    fitted = _system_at(est, theta)
    # On the padded window (the shapes of every recording of its bucket), then cut.
    kinematics = _velocities(est.push, fitted, best.states, data.times)
    vel, normals = (np.asarray(a)[:K] for a in kinematics)
    predicted = _predict(est, data, best.theta)["raw"]
    sensor = _fitted_sensor(est, theta)
    force = np.asarray(_forces(sensor, data.raw))[:K]
    predicted_force = np.asarray(_forces(sensor, predicted))[:K]
    edge = int(system.edge)
    probabilities = None
    if bank_result is not None:
        probabilities = {
            int(e): float(p)
            for e, p in zip(
                np.asarray(bank_result.edges), np.asarray(bank_result.probabilities), strict=True
            )
        }
    estimate = PushEstimate(
        source=recording.source,
        edge=edge,
        edge_probabilities=probabilities,
        params=params,
        t=recording.t0 + np.asarray(recording.t)[i_s : i_e + 1],
        states=states,
        pose=pose,
        pose_std=pose_std,
        u_std=u_std,
        velocity=vel,
        force=force,
        predicted_force=predicted_force,
        force_valid=np.asarray(data.raw_valid)[:K],
        loss=float(best.cost),
        samples_used=int(np.sum(np.asarray(data.raw_valid)[:K])),
        force_noise=float(noise),
        force_vibration=None if est.force_vibration is None else float(est.force_vibration),
        status=(),  # `_checked` gives the status
        window=(int(i_s), int(i_e)),
        system=fitted,
        push=est.push,
    )
    return estimate, normals


def _checked(
    estimate: PushEstimate, normals, est, data, best, problem, first_u0=None, shift=None
) -> PushEstimate:
    r"""`estimate` with the checks of `_recording_checks` applied: its standard errors
    inflated by $\sqrt{\max(1, τ)}$ and, with `shift` (`_pressure_shift`), widened by
    the support pressure's consider term in quadrature; its status flags and their
    sentences. `normals` `(K, 2)`: the contact normals along the window (`_estimate`);
    `first_u0`: u₀ of the first fit, before the noise refit (None without one)."""
    i_s, i_e = problem.window
    K = i_e - i_s + 1
    valid = np.asarray(data.raw_valid)[:K]
    period = float(np.asarray(data.times)[1] - np.asarray(data.times)[0])
    residual = _along_across(estimate.predicted_force - estimate.force, estimate.predicted_force)
    tau = long_run_variance_ratio(residual, valid, period)
    inflation = math.sqrt(max(1.0, tau))
    params = {k: (v, se * inflation) for k, (v, se) in estimate.params.items()}
    pose_std, u_std = estimate.pose_std * inflation, estimate.u_std * inflation
    pressure_shift = None
    if shift is not None and shift["finite"]:
        by_report = {_REPORT_NAMES.get(k, k): d for k, d in shift["params"].items()}
        params = {k: (v, math.hypot(se, by_report.get(k, 0.0))) for k, (v, se) in params.items()}
        pose_std = np.hypot(pose_std, shift["pose"])
        u_std = np.hypot(u_std, shift["u"])
        pressure_shift = {
            "std": float(shift["std"]),
            "delta": float(shift["delta"]),
            "params": by_report,
            "final_pose": tuple(float(d) for d in shift["pose"][-1]),
        }
    labels, messages = [], []
    flags = int(best.status)
    system = estimate.system
    length = float(system.u_hi - system.u_lo)
    force_scale = float(np.sqrt(np.mean(np.sum(estimate.force[valid] ** 2, axis=1))))
    problems = unidentified_parameters(
        params, length, float(system.finger_radius), force_scale
    )
    u0_at_end = on_edge_end(params["u0"][0], float(system.u_lo), float(system.u_hi))
    s0_at_end = est.s0_bounds is not None and on_edge_end(
        params["s0"][0], float(est.s0_bounds[0]), float(est.s0_bounds[1])
    )
    if u0_at_end or (flags & MLEStatus.AT_BOUND and not s0_at_end):
        problems.insert(0, "u0 sits on an end of the edge")
    if s0_at_end:
        problems.insert(0, S0_AT_BOUND)
    if flags & MLEStatus.ILL_CONDITIONED:
        problems.insert(0, "the information matrix is singular")
    if shift is not None and not shift["finite"]:
        problems.append(
            f"the fit with the support pressure moved by {shift['delta']:+.3g} failed, so "
            "the pressure's effect on the estimates is unknown"
        )
    if problems:
        labels.append("not_identified")
        messages.append("not identified: " + "; ".join(dict.fromkeys(problems)))
    if tau > MISMATCH_TAU:
        labels.append("model_mismatch")
        messages.append(
            f"model mismatch: the force residuals are correlated in time (long-run "
            f"variance ratio {tau:.3g} > {MISMATCH_TAU:g}): the model misses a trend of "
            f"the force; standard errors multiplied by {inflation:.3g}"
        )
    used, moving = estimate.samples_used, problem.moving_samples
    if moving and used < SHORT_FRACTION * moving:
        labels.append("short_window")
        messages.append(
            f"short window: {used} force readings used of the {moving} samples while the "
            f"finger moves (fewer than {SHORT_FRACTION:g} of them)"
        )
    # The model's normal force: the force on the finger along -n (n points from the
    # finger's centre to the contact).
    push_force = -np.sum(estimate.predicted_force * normals, axis=1)
    left = contact_left(
        estimate.states[:, 1], float(system.u_lo), float(system.u_hi), push_force
    )
    if left is not None:
        labels.append("left_contact")
        messages.append("left the contact model: " + left)
    starts = int(est.starts)
    grid_cost = np.asarray(best.start_cost)
    rows = grid_cost[: grid_cost.size // starts * starts].reshape(-1, starts)
    lo = float(est.system.u_lo)
    cell = length / starts
    u_grid = lo + cell * (np.arange(starts) + 0.5)
    u_best, cost = params["u0"][0], float(best.cost)
    alternatives = refined_alternatives(
        np.asarray(best.refined_theta)[:, 1], np.asarray(best.refined_cost), u_best, cost, cell, tau
    )
    for u, delta in ambiguous_minima(rows, u_grid, u_best, cost, cell, tau):
        if all(abs(u - v) > 2 * cell for v, _ in alternatives):
            alternatives.append((u, delta))
    moved = first_u0 is not None and abs(first_u0 - u_best) > 2 * cell
    if alternatives or moved:
        labels.append("ambiguous")
        parts = []
        if alternatives:
            parts.append(
                "the data fit another contact about as well: "
                + ", ".join(f"u0 = {u:.3g} cm (cost {d:+.3g})" for u, d in alternatives)
            )
        if moved:
            parts.append(
                f"the fit's basin changed with its noise model (u0 = {first_u0:.3g} cm "
                f"before the noise refit, {u_best:.3g} cm after)"
            )
        messages.append("ambiguous: " + "; ".join(parts))
    for flag, text in (
        (MLEStatus.AT_BOUND, "at bound: u0 on an end of the edge, or s0 on an end of its "
         "interval (the projection is active)"),
        (MLEStatus.ILL_CONDITIONED, "ill conditioned: JᵀJ is singular"),
        (MLEStatus.FAILED, "failed: no finite fit"),
    ):
        if flags & flag:
            labels.append(flag.name.lower())
            messages.append(text)
    return dataclasses.replace(
        estimate,
        params=params,
        pose_std=pose_std,
        u_std=u_std,
        status=tuple(labels) or ("ok",),
        status_messages=tuple(messages),
        stderr_inflation=inflation,
        residual_tau=tau,
        alternatives=tuple(alternatives),
        pressure_shift=pressure_shift,
    )


def _system_at(est: MLEEstimator, theta) -> PushSystem:
    return _system(est, _unpack(est, jnp.asarray(theta)))


def _fitted_sensor(est: MLEEstimator, theta) -> ForceSensor:
    return fitted_sensor(est, _unpack(est, jnp.asarray(theta)))


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def score_estimate(estimate: PushEstimate, recording: PushRecording, system: PushSystem):
    """Errors of `estimate` against the recording's true pose (module docs), or None.

    **Arguments:** `estimate` (the `PushEstimate`), `recording` (its `PushRecording`,
    with `truth`) and `system` (the object, to find the true contact edge and u₀).

    Returns a dict: `final_position_error_cm`, `final_yaw_error_deg`, `pose_rmse_cm`,
    `pose_rmse_deg`, `u0_error_cm` (None when the estimate chose a wrong edge),
    `edge_correct`, `true_edge`, `true_u0_cm`, `samples`, and `baseline` with the same
    errors for "the object does not move".
    """
    if recording.truth is None:
        return None
    i_s, i_e = estimate.window
    idx = np.arange(i_s, i_e + 1)
    ok = np.asarray(recording.truth_valid, bool)[idx]
    if not ok.any():
        return None
    truth = np.asarray(recording.truth)[idx]
    first = int(np.flatnonzero(ok)[0])
    last = int(np.flatnonzero(ok)[-1])
    edge, along, _ = true_contact(system, recording.finger[idx[first]], truth[first])
    u_true = along
    sys_e = eqx.tree_at(lambda s: s.edge, system, jnp.asarray(edge))
    mid = 0.5 * float(sys_e.u_lo + sys_e.u_hi)

    def errors(pose, u0):
        u0_error = None if u0 is None else float(abs(u0 - u_true))
        dp = np.linalg.norm(pose[:, :2] - truth[:, :2], axis=1)
        dth = np.degrees(np.abs(_wrap(pose[:, 2] - truth[:, 2])))
        return {
            "final_position_error_cm": float(dp[last]),
            "final_yaw_error_deg": float(dth[last]),
            "pose_rmse_cm": float(np.sqrt(np.mean(dp[ok] ** 2))),
            "pose_rmse_deg": float(np.sqrt(np.mean(dth[ok] ** 2))),
            "u0_error_cm": u0_error,
        }

    still = np.broadcast_to(truth[first], truth.shape)
    # The estimate's contact at that sample (u₀ itself when the truth starts with the
    # window; the contact slides along the edge in between otherwise).
    u0_hat = float(estimate.states[first, 1])
    # On a wrong edge, u0 has no error to speak of.
    out = errors(estimate.pose, u0_hat if estimate.edge == edge else None)
    out.update(
        edge_correct=bool(estimate.edge == edge),
        true_edge=int(edge),
        true_u0_cm=float(u_true),
        samples=int(ok.sum()),
        baseline=errors(still, mid),
    )
    return out
