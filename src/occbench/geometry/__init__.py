"""Cameras, voxel grids, projection, visibility, lifting and warping (plain PyTorch)."""

from occbench.geometry.camera import pixel_rays, project_points, transform_points
from occbench.geometry.grid import GridSpec

__all__ = ["GridSpec", "pixel_rays", "project_points", "transform_points"]
