"""Simulation (layer 2): one push by diffrax, with events and mode switches; the same
on a fixed grid of Runge–Kutta steps; batching.

Modules by concept: `_trajectory` (what a push returns), `_events` (the conditions
that end or switch a mode, and their root finder), `_solve` (the one fixed-mode plant
solve, shared with the observers and estimators), `_simulate` (the segment loop),
`_grid` (the fixed-grid scan with the mode chosen in each step, for fits that
compile it), `_batch` (stacking trials, and `simulate` over a batch of initial states,
sharded) and `_hold` (sample-and-hold of a measured signal).
"""

from ._batch import simulate_batch as simulate_batch
from ._batch import stack as stack
from ._grid import grid_substeps as grid_substeps
from ._grid import simulate_grid as simulate_grid
from ._hold import held_sample as held_sample
from ._simulate import simulate as simulate
from ._trajectory import TRAJECTORY_COLUMNS as TRAJECTORY_COLUMNS
from ._trajectory import Outcome as Outcome
from ._trajectory import Trajectory as Trajectory
