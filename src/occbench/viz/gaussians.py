"""Images the Gaussian stages log: feature PCA → RGB, BEV occupancy, side-by-side panels.

All return float ``[3, H, W]`` images in ``[0, 1]`` (TensorBoard's ``add_image`` layout).
"""

from __future__ import annotations

import numpy as np
import torch


def features_to_rgb(*maps: torch.Tensor) -> list[torch.Tensor]:
    """Project feature maps onto the first 3 principal axes of all of them together, scaled jointly to [0, 1].

    Args:
        maps: ``[H_i, W_i, C]`` feature maps (one basis for all, so colours are comparable).

    Returns:
        ``[3, H_i, W_i]`` per map.
    """
    if not maps or any(m.dim() != 3 or m.shape[-1] != maps[0].shape[-1] for m in maps):
        raise ValueError(f"expected maps [H,W,C] with one C, got {[tuple(m.shape) for m in maps]}")
    flat = [m.detach().float().cpu().reshape(-1, m.shape[-1]) for m in maps]
    stacked = torch.cat(flat)
    mean = stacked.mean(0)
    q = min(3, *stacked.shape)
    _, _, basis = torch.pca_lowrank(stacked - mean, q=q, center=False)
    projected = [(f - mean) @ basis for f in flat]
    low = torch.cat(projected).amin(0)
    high = torch.cat(projected).amax(0)
    out = []
    for p, m in zip(projected, maps, strict=True):
        p = (p - low) / (high - low).clamp(min=1e-8)
        if q < 3:
            p = torch.cat([p, p.new_zeros(p.shape[0], 3 - q)], dim=1)
        out.append(p.reshape(*m.shape[:2], 3).permute(2, 0, 1))
    return out


def bev_occupancy(labels: torch.Tensor, free_index: int, colors: np.ndarray | torch.Tensor,
                  ignore_index: int = 255) -> torch.Tensor:
    """Bird's-eye view of a label volume: each column shows its highest occupied voxel's class colour.

    The image has ego +x (forward) up and +y (left) to the left; empty columns are black.

    Args:
        labels: ``[X, Y, Z]`` class ids.
        free_index: the unoccupied class.
        colors: ``[C, 3]`` uint8 RGB per class.

    Returns:
        ``[3, X, Y]``.
    """
    if labels.dim() != 3:
        raise ValueError(f"labels must be [X,Y,Z], got {tuple(labels.shape)}")
    labels = labels.detach().cpu().long()
    occupied = (labels != free_index) & (labels != ignore_index)
    z = torch.arange(labels.shape[2])
    top = torch.where(occupied, z, torch.full_like(z, -1)).amax(dim=2)  # [X, Y]
    cls = labels.gather(2, top.clamp(min=0)[..., None])[..., 0]
    palette = torch.tensor(np.array(colors, dtype=np.float32)) / 255.0
    rgb = palette[cls.clamp(0, palette.shape[0] - 1)] * (top >= 0).float()[..., None]  # [X, Y, 3]
    return rgb.flip(0, 1).permute(2, 0, 1)


def side_by_side(*images: torch.Tensor, gap: int = 2) -> torch.Tensor:
    """Concatenate ``[3, H, W_i]`` images left to right with white gaps, padding heights to the tallest."""
    if not images or any(i.dim() != 3 or i.shape[0] != 3 for i in images):
        raise ValueError(f"expected images [3,H,W], got {[tuple(i.shape) for i in images]}")
    height = max(i.shape[1] for i in images)
    parts = []
    for k, img in enumerate(images):
        img = img.detach().float().cpu()
        if img.shape[1] < height:
            img = torch.cat([img, img.new_zeros(3, height - img.shape[1], img.shape[2])], dim=1)
        if k:
            parts.append(torch.ones(3, height, gap))
        parts.append(img)
    return torch.cat(parts, dim=2)
