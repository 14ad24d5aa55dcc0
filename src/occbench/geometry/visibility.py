"""Voxel visibility with respect to a depth map (VisHall3D's visible frontier)."""

from __future__ import annotations

import torch

from occbench.geometry.camera import in_image, project_points

VISIBLE, OCCLUDED, OUT_OF_VIEW = 0, 1, 2


def check_camera(points: torch.Tensor, K: torch.Tensor, cam_from_ego: torch.Tensor) -> None:
    """Shape check shared by the per-voxel projection functions: ``[B,N,3]``, ``[B,3,3]``, ``[B,4,4]``."""
    b = points.shape[0]
    if points.dim() != 3 or points.shape[-1] != 3 or K.shape != (b, 3, 3) or cam_from_ego.shape != (b, 4, 4):
        raise ValueError(f"expected points [B,N,3], K [B,3,3], cam_from_ego [B,4,4], got "
                         f"{tuple(points.shape)}, {tuple(K.shape)}, {tuple(cam_from_ego.shape)}")


def lookup_depth(points: torch.Tensor, K: torch.Tensor, cam_from_ego: torch.Tensor,
                 depth: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Project points and read the depth map at the pixel each one lands in (``floor(uv)``).

    Args:
        points: ``[B, N, 3]`` ego-frame points.
        K: ``[B, 3, 3]`` intrinsics of the ``H×W`` image.
        cam_from_ego: ``[B, 4, 4]``.
        depth: ``[B, H, W]`` depth map.

    Returns:
        ``(point_depth [B,N], map_depth [B,N], in_view [B,N] bool)``; ``map_depth`` is 0 out of view.
    """
    check_camera(points, K, cam_from_ego)
    if depth.dim() != 3 or depth.shape[0] != points.shape[0]:
        raise ValueError(f"depth must be [B,H,W] with B={points.shape[0]}, got {tuple(depth.shape)}")
    height, width = depth.shape[-2:]
    uv, z = project_points(points, K.to(points.dtype), cam_from_ego.to(points.dtype))
    in_view = in_image(uv, z, height, width)
    col = uv[..., 0].floor().long().clamp(0, width - 1)
    row = uv[..., 1].floor().long().clamp(0, height - 1)
    sampled = depth.flatten(1).gather(1, row * width + col)
    return z, torch.where(in_view, sampled, torch.zeros_like(sampled)), in_view


def voxel_visibility(points: torch.Tensor, K: torch.Tensor, cam_from_ego: torch.Tensor, depth: torch.Tensor,
                     theta_a: float, mode: str = "occlusion_aware") -> torch.Tensor:
    """Classify points (voxel centres) as visible, occluded or out of view.

    A point is out of view when it is behind the camera or projects outside the image. Otherwise, in
    ``occlusion_aware`` mode it is visible when ``d_v < D(x_v, y_v) + θ_a`` (``D`` read at the pixel it
    lands in) and occluded otherwise; a pixel without depth (``D = 0``) says nothing is in front, so its
    points count as visible. In ``oov_only`` mode every in-image point is visible.

    Args:
        points: ``[B, N, 3]`` ego-frame points.
        K: ``[B, 3, 3]`` intrinsics of the ``H×W`` image.
        cam_from_ego: ``[B, 4, 4]``.
        depth: ``[B, H, W]`` depth map (0 = none).
        theta_a: visibility margin in metres, ``>= 0``.
        mode: ``occlusion_aware`` or ``oov_only``.

    Returns:
        ``[B, N]`` uint8 with values ``VISIBLE``, ``OCCLUDED``, ``OUT_OF_VIEW``.
    """
    if theta_a < 0:
        raise ValueError(f"theta_a must be >= 0 metres, got {theta_a}")
    if mode not in ("occlusion_aware", "oov_only"):
        raise ValueError(f"mode must be 'occlusion_aware' or 'oov_only', got {mode!r}")
    z, map_depth, in_view = lookup_depth(points, K, cam_from_ego, depth)
    result = torch.full(z.shape, OUT_OF_VIEW, dtype=torch.uint8, device=z.device)
    if mode == "oov_only":
        visible = in_view
    else:
        visible = in_view & ((map_depth <= 0) | (z < map_depth + theta_a))
    result[in_view] = OCCLUDED
    result[visible] = VISIBLE
    return result
