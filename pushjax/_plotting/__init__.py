"""Plotting (layer 8): scenes, the paper's figures, observability maps, calibration.

Every `plot_*` function (and `draw_scene`) draws on the matplotlib Axes it is given,
or on a new pyplot figure, and returns the Figure; none selects a backend or saves.
"""

from ._calibration import plot_calibration_residuals as plot_calibration_residuals
from ._estimate import plot_estimate as plot_estimate
from ._figures import plot_figure1 as plot_figure1
from ._figures import plot_figure4 as plot_figure4
from ._figures import plot_table1 as plot_table1
from ._figures import save_scene_gif as save_scene_gif
from ._figures import scene_poses as scene_poses
from ._observability import plot_observability_map as plot_observability_map
from ._scene import draw_scene as draw_scene
from ._scene import plot_push as plot_push
