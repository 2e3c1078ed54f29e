"""Simulation (layer 2): one push by diffrax, with events and mode switches; batching."""

from ._batch import stack as stack
from ._simulate import TRAJECTORY_COLUMNS as TRAJECTORY_COLUMNS
from ._simulate import Outcome as Outcome
from ._simulate import Trajectory as Trajectory
from ._simulate import simulate as simulate
