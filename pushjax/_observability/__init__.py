"""Observability (layer 3).

Lie derivatives, the paper's control-affine systems, the codistribution and its rank,
the GHO map, and observability maps.
"""

from ._codistribution import ObservabilityReport as ObservabilityReport
from ._codistribution import codistribution_labels as codistribution_labels
from ._codistribution import codistribution_row_scales as codistribution_row_scales
from ._codistribution import observability_codistribution as observability_codistribution
from ._codistribution import observability_rank as observability_rank
from ._codistribution import observability_report as observability_report
from ._codistribution import observation_space as observation_space
from ._gho_map import GHOConditioning as GHOConditioning
from ._gho_map import gho_conditioning as gho_conditioning
from ._gho_map import gho_jacobian as gho_jacobian
from ._gho_map import gho_map as gho_map
from ._lie import lie_derivative as lie_derivative
from ._lie import lie_derivative_tree as lie_derivative_tree
from ._lie import lie_derivatives as lie_derivatives
from ._lie import lie_sequence as lie_sequence
from ._lie import lie_words as lie_words
from ._map import ObservabilityMap as ObservabilityMap
from ._map import observability_map as observability_map
from ._systems import ControlAffineSystem as ControlAffineSystem
from ._systems import frictionless_contact_system as frictionless_contact_system
from ._systems import linear_system as linear_system
from ._systems import rolling_contact_system as rolling_contact_system
from ._systems import sliding_contact_system as sliding_contact_system
