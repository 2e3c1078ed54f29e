"""The model (layer 1).

Geometry, the push system, finger motion, support friction and its surrogates, the
reduced dynamics, initial states, and the paper's objects.
"""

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
from ._friction_jet import FrictionJet as FrictionJet
from ._friction_jet import friction_jet as friction_jet
from ._friction_jet import support_friction_jet as support_friction_jet
from ._geometry import Finger as Finger
from ._geometry import Polygon as Polygon
from ._geometry import world_vertices as world_vertices
from ._initial_state import initial_state as initial_state
from ._paper import PAPER_HEPTAGON as PAPER_HEPTAGON
from ._paper import TABLE1_HEPTAGON as TABLE1_HEPTAGON
from ._push import Push as Push
from ._push import finger_motion as finger_motion
from ._push import jump_times as jump_times
from ._system import PushSystem as PushSystem
from ._taylor import TaylorPolynomial as TaylorPolynomial
from ._taylor import taylor_polynomial as taylor_polynomial
