"""pushjax: observing the pose and motion of a pushed polygon from contact.

Importing pushjax switches JAX to float64 (`jax_enable_x64`), since the physics and
the observers need it.
"""

import jax as _jax

_jax.config.update("jax_enable_x64", True)

from ._batch import stack as stack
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

__version__ = "0.1.0"
