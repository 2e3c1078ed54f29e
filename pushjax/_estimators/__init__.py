"""Observers and estimators (layer 4): the estimator interface, the GHO gain and observer,
Zimmer's Newton estimator."""

from ._base import ESCAPE_EDGES as ESCAPE_EDGES
from ._base import AbstractContinuousObserver as AbstractContinuousObserver
from ._base import AbstractEstimator as AbstractEstimator
from ._base import EstimatorRun as EstimatorRun
from ._base import EstimatorStatus as EstimatorStatus
from ._base import SolverSettings as SolverSettings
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
from ._newton import newton_estimate as newton_estimate
from ._newton import newton_init as newton_init
from ._newton import newton_run as newton_run
from ._newton import newton_step as newton_step
from ._newton import window_residual as window_residual
