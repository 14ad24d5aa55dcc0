"""3-D Gaussians: parameterisation, differentiable splatting into cameras and aggregation into voxels."""

from occbench.gaussians.covariance import covariance, quat_to_rotmat
from occbench.gaussians.rasterize import (
    gsplat_available,
    project_gaussians,
    rasterize,
    rasterize_dense_reference,
)
from occbench.gaussians.voxelize import voxelize, voxelize_loop_reference

__all__ = [
    "covariance",
    "gsplat_available",
    "project_gaussians",
    "quat_to_rotmat",
    "rasterize",
    "rasterize_dense_reference",
    "voxelize",
    "voxelize_loop_reference",
]
