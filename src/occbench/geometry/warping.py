"""Inverse warping of a source frame into a target view with the target's depth (view synthesis).

Implemented with ``grid_sample`` rather than ``kornia.geometry.depth.warp_frame_depth`` because the latter
samples with ``align_corners=True`` on integer pixel coordinates and returns no validity mask.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from occbench.geometry.camera import pixel_rays, transform_points


def inverse_warp(src_img: torch.Tensor, depth: torch.Tensor, K: torch.Tensor, src_from_tgt: torch.Tensor,
                 eps: float = 1e-6) -> tuple[torch.Tensor, torch.Tensor]:
    """Synthesise the target view by sampling the source image where each target pixel lands in it.

    Target pixel centres (+0.5) are back-projected with ``depth``, moved into the source camera, projected
    with ``K`` (both cameras share intrinsics) and the source is sampled bilinearly there
    (``align_corners=False``, matching the +0.5 convention; border padding so valid pixels within half a
    pixel of the edge are not darkened).

    Args:
        src_img: ``[B, C, H, W]`` source image.
        depth: ``[B, H, W]`` target-camera depth (0 = unknown).
        K: ``[B, 3, 3]`` intrinsics.
        src_from_tgt: ``[B, 4, 4]`` target-camera → source-camera transform.

    Returns:
        ``(warped [B, C, H, W], valid [B, 1, H, W] bool)``; valid where ``depth > 0``, the point is in
        front of the source camera and lands inside the source image.
    """
    b, h, w = src_img.shape[0], src_img.shape[-2], src_img.shape[-1]
    shapes_ok = depth.shape == (b, h, w) and K.shape == (b, 3, 3) and src_from_tgt.shape == (b, 4, 4)
    if src_img.dim() != 4 or not shapes_ok:
        raise ValueError(f"expected src_img [B,C,H,W], depth [B,H,W], K [B,3,3], src_from_tgt [B,4,4], got "
                         f"{tuple(src_img.shape)}, {tuple(depth.shape)}, {tuple(K.shape)}, "
                         f"{tuple(src_from_tgt.shape)}")
    dtype = src_img.dtype
    K, src_from_tgt = K.to(dtype), src_from_tgt.to(dtype)
    points = (pixel_rays(K, h, w) * depth[..., None].to(dtype)).reshape(b, -1, 3)
    points = transform_points(src_from_tgt, points)
    z = points[..., 2]
    pix = points @ K.transpose(-1, -2)
    uv = pix[..., :2] / z.clamp(min=eps)[..., None]
    valid = (depth.reshape(b, -1) > 0) & (z > eps) & (uv[..., 0] >= 0) & (uv[..., 0] < w) \
        & (uv[..., 1] >= 0) & (uv[..., 1] < h)
    grid = torch.stack([uv[..., 0] / w, uv[..., 1] / h], dim=-1) * 2 - 1
    # Keep invalid coordinates finite so grid_sample never sees inf/NaN.
    grid = torch.where(valid[..., None], grid, torch.full_like(grid, -2.0)).reshape(b, h, w, 2)
    warped = F.grid_sample(src_img, grid, mode="bilinear", padding_mode="border", align_corners=False)
    return warped, valid.reshape(b, 1, h, w)
