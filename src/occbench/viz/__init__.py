"""Images for TensorBoard and reports: depth colouring, label colouring, BEV semantic maps."""

from occbench.viz.images import bev_semantic_map, class_colors, colorize_depth, colorize_labels

__all__ = ["bev_semantic_map", "class_colors", "colorize_depth", "colorize_labels"]
