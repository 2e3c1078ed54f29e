"""Plotting (layer 8): scenes, the paper's figures, observability maps."""

from ._figures import plot_figure1 as plot_figure1
from ._figures import plot_figure4 as plot_figure4
from ._figures import plot_table1 as plot_table1
from ._figures import save_scene_gif as save_scene_gif
from ._figures import scene_poses as scene_poses
from ._observability import plot_observability_map as plot_observability_map
