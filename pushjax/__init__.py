"""pushjax: observing the pose and motion of a pushed polygon from contact.

Importing pushjax switches JAX to float64 (`jax_enable_x64`), since the physics and
the observers need it.
"""

import jax as _jax

_jax.config.update("jax_enable_x64", True)

from ._model import PAPER_HEPTAGON as PAPER_HEPTAGON
from ._model import TABLE1_HEPTAGON as TABLE1_HEPTAGON
from ._model import ContactForce as ContactForce
from ._model import Finger as Finger
from ._model import Mode as Mode
from ._model import Polygon as Polygon
from ._model import Push as Push
from ._model import PushSystem as PushSystem
from ._model import contact_frame as contact_frame
from ._model import contact_friction as contact_friction
from ._model import finger_in_contact_frame as finger_in_contact_frame
from ._model import finger_motion as finger_motion
from ._model import frictionless_vector_field as frictionless_vector_field
from ._model import initial_state as initial_state
from ._model import jump_times as jump_times
from ._model import mode_vector_field as mode_vector_field
from ._model import rolling_vector_field as rolling_vector_field
from ._model import select_mode as select_mode
from ._model import sliding_vector_field as sliding_vector_field
from ._model import slip_velocity as slip_velocity
from ._model import support_friction as support_friction
from ._model import world_pose as world_pose
from ._model import world_vertices as world_vertices
from ._simulation import TRAJECTORY_COLUMNS as TRAJECTORY_COLUMNS
from ._simulation import Outcome as Outcome
from ._simulation import Trajectory as Trajectory
from ._simulation import grid_substeps as grid_substeps
from ._simulation import held_sample as held_sample
from ._simulation import simulate as simulate
from ._simulation import simulate_batch as simulate_batch
from ._simulation import simulate_grid as simulate_grid
from ._simulation import stack as stack

# isort: split

# Nonlinear observability: Lie derivatives, the codistribution, the paper's systems.
from ._model import TaylorPolynomial as TaylorPolynomial
from ._model import taylor_polynomial as taylor_polynomial
from ._observability import ControlAffineSystem as ControlAffineSystem
from ._observability import GHOConditioning as GHOConditioning
from ._observability import ObservabilityMap as ObservabilityMap
from ._observability import ObservabilityReport as ObservabilityReport
from ._observability import codistribution_labels as codistribution_labels
from ._observability import codistribution_row_scales as codistribution_row_scales
from ._observability import frictionless_contact_system as frictionless_contact_system
from ._observability import gho_conditioning as gho_conditioning
from ._observability import gho_jacobian as gho_jacobian
from ._observability import gho_map as gho_map
from ._observability import lie_derivative as lie_derivative
from ._observability import lie_derivative_tree as lie_derivative_tree
from ._observability import lie_derivatives as lie_derivatives
from ._observability import lie_sequence as lie_sequence
from ._observability import lie_words as lie_words
from ._observability import linear_system as linear_system
from ._observability import observability_codistribution as observability_codistribution
from ._observability import observability_map as observability_map
from ._observability import observability_rank as observability_rank
from ._observability import observability_report as observability_report
from ._observability import observation_space as observation_space
from ._observability import rolling_contact_system as rolling_contact_system
from ._observability import sliding_contact_system as sliding_contact_system
from ._plotting import plot_observability_map as plot_observability_map

# isort: split

# Observers (GHO, Zimmer-style Newton, an EKF), the angle sensor, the paper's experiments.
from ._estimators import ESCAPE_EDGES as ESCAPE_EDGES
from ._estimators import AbstractContinuousObserver as AbstractContinuousObserver
from ._estimators import AbstractEstimator as AbstractEstimator
from ._estimators import EdgeBank as EdgeBank
from ._estimators import EKFDetails as EKFDetails
from ._estimators import EKFEstimator as EKFEstimator
from ._estimators import EKFRun as EKFRun
from ._estimators import EKFStatus as EKFStatus
from ._estimators import EstimatorRun as EstimatorRun
from ._estimators import EstimatorStatus as EstimatorStatus
from ._estimators import GHOCorrection as GHOCorrection
from ._estimators import GHOObserver as GHOObserver
from ._estimators import GHOState as GHOState
from ._estimators import GHOStatus as GHOStatus
from ._estimators import InitialPose as InitialPose
from ._estimators import MLEData as MLEData
from ._estimators import MLEDetails as MLEDetails
from ._estimators import MLEEstimator as MLEEstimator
from ._estimators import MLEFit as MLEFit
from ._estimators import MLEStatus as MLEStatus
from ._estimators import NewtonDetails as NewtonDetails
from ._estimators import NewtonEstimator as NewtonEstimator
from ._estimators import NewtonRun as NewtonRun
from ._estimators import NewtonState as NewtonState
from ._estimators import NewtonStatus as NewtonStatus
from ._estimators import SolverSettings as SolverSettings
from ._estimators import continuous_discrete_ekf as continuous_discrete_ekf
from ._estimators import gho_correction as gho_correction
from ._estimators import gho_gain as gho_gain
from ._estimators import gho_gain_matrix as gho_gain_matrix
from ._estimators import gho_init as gho_init
from ._estimators import gho_step as gho_step
from ._estimators import gho_vector_field as gho_vector_field
from ._estimators import initial_pose as initial_pose
from ._estimators import mle_edge_bank as mle_edge_bank
from ._estimators import mle_estimate as mle_estimate
from ._estimators import mle_fit as mle_fit
from ._estimators import mle_information as mle_information
from ._estimators import newton_estimate as newton_estimate
from ._estimators import newton_init as newton_init
from ._estimators import newton_run as newton_run
from ._estimators import newton_step as newton_step
from ._estimators import observer_map as observer_map
from ._estimators import observer_map_jacobian as observer_map_jacobian
from ._estimators import perceived_pose as perceived_pose
from ._estimators import predicted_readings as predicted_readings
from ._estimators import pushable_edges as pushable_edges
from ._estimators import shift_matrix as shift_matrix
from ._estimators import window_residual as window_residual
from ._experiments import ESTIMATE_PARAMETERS as ESTIMATE_PARAMETERS
from ._experiments import PAPER_TABLE1 as PAPER_TABLE1
from ._experiments import TABLE1_ESTIMATORS as TABLE1_ESTIMATORS
from ._experiments import PlantOutcome as PlantOutcome
from ._experiments import PlantRecord as PlantRecord
from ._experiments import PolygonSearchResult as PolygonSearchResult
from ._experiments import PushEstimate as PushEstimate
from ._experiments import PushRecording as PushRecording
from ._experiments import RecordingProblem as RecordingProblem
from ._experiments import Table1Row as Table1Row
from ._experiments import Trial as Trial
from ._experiments import TrialConfig as TrialConfig
from ._experiments import TrialOutcome as TrialOutcome
from ._experiments import TrialResult as TrialResult
from ._experiments import crop_mitpush as crop_mitpush
from ._experiments import crop_recording as crop_recording
from ._experiments import csv_push_recording as csv_push_recording
from ._experiments import estimate_recording as estimate_recording
from ._experiments import estimator_trial as estimator_trial
from ._experiments import figure1_trial as figure1_trial
from ._experiments import fit_recording as fit_recording
from ._experiments import gho_trial as gho_trial
from ._experiments import initialize_distributed as initialize_distributed
from ._experiments import make_trials as make_trials
from ._experiments import mitpush_recording as mitpush_recording
from ._experiments import motion_span as motion_span
from ._experiments import newton_trial as newton_trial
from ._experiments import newton_trial_details as newton_trial_details
from ._experiments import plant_record as plant_record
from ._experiments import prepare_recording as prepare_recording
from ._experiments import random_heptagon as random_heptagon
from ._experiments import row_summary as row_summary
from ._experiments import run_trials as run_trials
from ._experiments import score_estimate as score_estimate
from ._experiments import search_table1_polygon as search_table1_polygon
from ._experiments import table1 as table1
from ._experiments import table1_config as table1_config
from ._experiments import table1_plant_counts as table1_plant_counts
from ._experiments import table1_system as table1_system
from ._experiments import table1_trials as table1_trials
from ._experiments import trial_result as trial_result
from ._experiments import true_contact as true_contact
from ._model import FrictionJet as FrictionJet
from ._model import friction_jet as friction_jet
from ._model import support_friction_jet as support_friction_jet
from ._plotting import draw_scene as draw_scene
from ._plotting import plot_figure1 as plot_figure1
from ._plotting import plot_figure4 as plot_figure4
from ._plotting import plot_push as plot_push
from ._plotting import plot_table1 as plot_table1
from ._plotting import save_scene_gif as save_scene_gif
from ._plotting import scene_poses as scene_poses
from ._sensing import AngleSensor as AngleSensor
from ._sensing import measure_angles as measure_angles
from ._sensing import sample_times as sample_times

# isort: split

# Force sensor, recordings and calibration.
from ._calibration import CALIBRATION_PARAMETERS as CALIBRATION_PARAMETERS
from ._calibration import CalibrationResult as CalibrationResult
from ._calibration import LevenbergMarquardtState as LevenbergMarquardtState
from ._calibration import calibrate as calibrate
from ._calibration import levenberg_marquardt as levenberg_marquardt
from ._calibration import synthetic_recording as synthetic_recording
from ._errors import InputError as InputError
from ._plotting import plot_calibration_residuals as plot_calibration_residuals
from ._plotting import plot_estimate as plot_estimate
from ._sensing import RECORDING_COLUMNS as RECORDING_COLUMNS
from ._sensing import ForceSensor as ForceSensor
from ._sensing import Recording as Recording
from ._sensing import RecordingError as RecordingError
from ._sensing import canonical_push as canonical_push
from ._sensing import check_recording as check_recording
from ._sensing import contact_angle as contact_angle
from ._sensing import finger_force as finger_force
from ._sensing import push_from_positions as push_from_positions
from ._sensing import read_recording as read_recording
from ._sensing import sensor_force as sensor_force
from ._sensing import sensor_from_arrays as sensor_from_arrays
from ._sensing import sensor_reading as sensor_reading
from ._sensing import write_recording as write_recording
from ._version import __version__ as __version__

# isort: split

# The MIT Push dataset's format, and a smoothing fit of a push to noisy positions.
from ._experiments import MITPushTruth as MITPushTruth
from ._experiments import synthetic_mitpush as synthetic_mitpush
from ._sensing import MITPUSH_KEYS as MITPUSH_KEYS
from ._sensing import MITPUSH_PROBE_RADIUS as MITPUSH_PROBE_RADIUS
from ._sensing import AlignedPush as AlignedPush
from ._sensing import MITPush as MITPush
from ._sensing import MITPushRepairs as MITPushRepairs
from ._sensing import PushFit as PushFit
from ._sensing import StreamRepairs as StreamRepairs
from ._sensing import align_mitpush as align_mitpush
from ._sensing import check_mitpush as check_mitpush
from ._sensing import fit_push as fit_push
from ._sensing import parse_mitpush_name as parse_mitpush_name
from ._sensing import read_mitpush as read_mitpush
from ._sensing import write_mitpush as write_mitpush
