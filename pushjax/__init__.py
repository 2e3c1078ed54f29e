"""pushjax: observing the pose and motion of a pushed polygon from contact.

Importing pushjax switches JAX to float64 (`jax_enable_x64`), since the physics and
the observers need it.
"""

import jax as _jax

_jax.config.update("jax_enable_x64", True)

from ._batch import stack as stack
from ._cmd_demo import PAPER_HEPTAGON as PAPER_HEPTAGON
from ._dynamics import ContactForce as ContactForce
from ._dynamics import Mode as Mode
from ._dynamics import contact_frame as contact_frame
from ._dynamics import contact_friction as contact_friction
from ._dynamics import finger_in_contact_frame as finger_in_contact_frame
from ._dynamics import frictionless_vector_field as frictionless_vector_field
from ._dynamics import mode_vector_field as mode_vector_field
from ._dynamics import rolling_vector_field as rolling_vector_field
from ._dynamics import select_mode as select_mode
from ._dynamics import sliding_vector_field as sliding_vector_field
from ._dynamics import slip_velocity as slip_velocity
from ._dynamics import world_pose as world_pose
from ._friction import support_friction as support_friction
from ._geometry import Finger as Finger
from ._geometry import Polygon as Polygon
from ._geometry import world_vertices as world_vertices
from ._push import Push as Push
from ._push import finger_motion as finger_motion
from ._push import jump_times as jump_times
from ._simulate import TRAJECTORY_COLUMNS as TRAJECTORY_COLUMNS
from ._simulate import Outcome as Outcome
from ._simulate import Trajectory as Trajectory
from ._simulate import initial_state as initial_state
from ._simulate import simulate as simulate
from ._system import PushSystem as PushSystem

# isort: split

# Nonlinear observability: Lie derivatives, the codistribution, the paper's systems.
from ._gho_map import GHOConditioning as GHOConditioning
from ._gho_map import gho_conditioning as gho_conditioning
from ._gho_map import gho_jacobian as gho_jacobian
from ._gho_map import gho_map as gho_map
from ._lie import lie_derivative as lie_derivative
from ._lie import lie_derivative_tree as lie_derivative_tree
from ._lie import lie_derivatives as lie_derivatives
from ._lie import lie_sequence as lie_sequence
from ._lie import lie_words as lie_words
from ._observability import ObservabilityReport as ObservabilityReport
from ._observability import codistribution_labels as codistribution_labels
from ._observability import codistribution_row_scales as codistribution_row_scales
from ._observability import observability_codistribution as observability_codistribution
from ._observability import observability_rank as observability_rank
from ._observability import observability_report as observability_report
from ._observability import observation_space as observation_space
from ._observability_map import ObservabilityMap as ObservabilityMap
from ._observability_map import observability_map as observability_map
from ._observability_map import plot_observability_map as plot_observability_map
from ._observability_systems import ControlAffineSystem as ControlAffineSystem
from ._observability_systems import frictionless_contact_system as frictionless_contact_system
from ._observability_systems import linear_system as linear_system
from ._observability_systems import rolling_contact_system as rolling_contact_system
from ._observability_systems import sliding_contact_system as sliding_contact_system
from ._taylor import TaylorPolynomial as TaylorPolynomial
from ._taylor import taylor_polynomial as taylor_polynomial

# isort: split

# Observers (GHO, Zimmer-style Newton), the angle sensor, the paper's experiments.
from ._angle_sensor import AngleSensor as AngleSensor
from ._angle_sensor import held_sample as held_sample
from ._angle_sensor import measure_angles as measure_angles
from ._angle_sensor import sample_times as sample_times
from ._experiments import ESCAPE_EDGES as ESCAPE_EDGES
from ._experiments import PAPER_TABLE1 as PAPER_TABLE1
from ._experiments import PlantRecord as PlantRecord
from ._experiments import Table1Row as Table1Row
from ._experiments import Trial as Trial
from ._experiments import TrialConfig as TrialConfig
from ._experiments import TrialOutcome as TrialOutcome
from ._experiments import TrialResult as TrialResult
from ._experiments import figure1_trial as figure1_trial
from ._experiments import gho_trial as gho_trial
from ._experiments import make_trials as make_trials
from ._experiments import plant_record as plant_record
from ._experiments import row_summary as row_summary
from ._experiments import run_trials as run_trials
from ._experiments import table1 as table1
from ._experiments import table1_config as table1_config
from ._experiments import table1_system as table1_system
from ._experiments import table1_trials as table1_trials
from ._experiments import trial_result as trial_result
from ._figures import plot_figure1 as plot_figure1
from ._figures import plot_figure4 as plot_figure4
from ._figures import plot_table1 as plot_table1
from ._figures import save_scene_gif as save_scene_gif
from ._figures import scene_poses as scene_poses
from ._friction_jet import FrictionJet as FrictionJet
from ._friction_jet import friction_jet as friction_jet
from ._friction_jet import support_friction_jet as support_friction_jet
from ._gain import gho_gain as gho_gain
from ._gain import gho_gain_matrix as gho_gain_matrix
from ._gain import shift_matrix as shift_matrix
from ._gho import GHOCorrection as GHOCorrection
from ._gho import GHOObserver as GHOObserver
from ._gho import GHOState as GHOState
from ._gho import GHOStatus as GHOStatus
from ._gho import gho_correction as gho_correction
from ._gho import gho_init as gho_init
from ._gho import gho_step as gho_step
from ._gho import gho_vector_field as gho_vector_field
from ._gho import observer_map as observer_map
from ._gho import observer_map_jacobian as observer_map_jacobian
from ._gho import perceived_pose as perceived_pose
from ._newton import InitialPose as InitialPose
from ._newton import NewtonDetails as NewtonDetails
from ._newton import NewtonEstimator as NewtonEstimator
from ._newton import NewtonRun as NewtonRun
from ._newton import NewtonState as NewtonState
from ._newton import NewtonStatus as NewtonStatus
from ._newton import initial_pose as initial_pose
from ._newton import newton_init as newton_init
from ._newton import newton_run as newton_run
from ._newton import newton_step as newton_step
from ._newton import newton_trial as newton_trial
from ._newton import newton_trial_details as newton_trial_details
from ._newton import window_residual as window_residual

# isort: split

# Force sensor, recordings and calibration.
from ._calibration import CALIBRATION_PARAMETERS as CALIBRATION_PARAMETERS
from ._calibration import CalibrationResult as CalibrationResult
from ._calibration import LevenbergMarquardtState as LevenbergMarquardtState
from ._calibration import calibrate as calibrate
from ._calibration import levenberg_marquardt as levenberg_marquardt
from ._calibration import synthetic_recording as synthetic_recording
from ._finger_path import canonical_push as canonical_push
from ._finger_path import push_from_positions as push_from_positions
from ._force_sensor import ForceSensor as ForceSensor
from ._force_sensor import contact_angle as contact_angle
from ._force_sensor import finger_force as finger_force
from ._force_sensor import sensor_force as sensor_force
from ._force_sensor import sensor_from_arrays as sensor_from_arrays
from ._force_sensor import sensor_reading as sensor_reading
from ._recording import RECORDING_COLUMNS as RECORDING_COLUMNS
from ._recording import Recording as Recording
from ._recording import RecordingError as RecordingError
from ._recording import check_recording as check_recording
from ._recording import read_recording as read_recording
from ._recording import write_recording as write_recording

__version__ = "0.1.0"
