"""Images for TensorBoard and reports: depth colouring, label colouring, BEV semantic maps (``images``); 3-D
renders of voxel grids (``voxels``) and the qualitative figure of a sample (``figure``, ``python -m occbench.viz``)."""

from occbench.viz.images import bev_semantic_map, class_colors, colorize_depth, colorize_labels

__all__ = ["bev_semantic_map", "class_colors", "colorize_depth", "colorize_labels"]
