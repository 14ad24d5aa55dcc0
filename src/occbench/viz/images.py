"""Image-making helpers: depth colouring, label colouring with a class table's colours, BEV semantic maps.

Every function returns float images ``[3, H, W]`` in ``[0, 1]`` (TensorBoard's ``add_image`` layout) or
label maps, on the input's device.
"""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib
import numpy as np
import torch


def colorize_depth(depth: torch.Tensor, max_depth: float, cmap: str = "turbo") -> torch.Tensor:
    """Colour a depth map; pixels without depth (``<= 0``) are black.

    Args:
        depth: ``[H, W]`` metres.
        max_depth: depth mapped to the end of the colour map (shared by images to be compared).

    Returns:
        ``[3, H, W]`` float in ``[0, 1]``.
    """
    if depth.dim() != 2:
        raise ValueError(f"expected depth [H,W], got {tuple(depth.shape)}")
    if max_depth <= 0:
        raise ValueError(f"max_depth must be positive, got {max_depth}")
    values = (depth.detach().float().cpu() / max_depth).clamp(0, 1).numpy()
    rgb = torch.from_numpy(matplotlib.colormaps[cmap](values)[..., :3].astype(np.float32))
    rgb = rgb * (depth.detach().cpu() > 0)[..., None]
    return rgb.permute(2, 0, 1).to(depth.device)


def colorize_labels(labels: torch.Tensor, colors: torch.Tensor) -> torch.Tensor:
    """Colour a label map with one RGB colour per class; ids that are not classes (e.g. 255) are white.

    Args:
        labels: ``[H, W]`` integer class ids.
        colors: ``[C, 3]`` uint8 RGB.

    Returns:
        ``[3, H, W]`` float in ``[0, 1]``.
    """
    if labels.dim() != 2 or colors.dim() != 2 or colors.shape[1] != 3:
        raise ValueError(f"expected labels [H,W] and colors [C,3], got {tuple(labels.shape)}, {tuple(colors.shape)}")
    table = torch.cat([colors.to(labels.device).float() / 255.0, torch.ones(1, 3, device=labels.device)])
    index = labels.long()
    index = torch.where((index >= 0) & (index < colors.shape[0]), index, torch.full_like(index, colors.shape[0]))
    return table[index].permute(2, 0, 1)


def bev_semantic_map(labels: torch.Tensor, empty_index: int = 0, ignore_index: int = 255) -> torch.Tensor:
    """Bird's-eye view of a voxel volume: the class of the top-most non-empty voxel of every column.

    Columns with no labelled voxel are ``empty_index``. The map is laid out as seen from above with the
    ego frame's x (forward) up and y (left) to the left: row 0 is the largest x, column 0 the largest y.

    Args:
        labels: ``[X, Y, Z]`` integer class ids (z up).

    Returns:
        ``[X, Y]`` int64 map in image layout.
    """
    if labels.dim() != 3:
        raise ValueError(f"expected labels [X,Y,Z], got {tuple(labels.shape)}")
    occupied = (labels != empty_index) & (labels != ignore_index)
    height = torch.arange(labels.shape[2], device=labels.device)
    top = torch.where(occupied, height, torch.full_like(height, -1)).amax(dim=2)
    bev = labels.gather(2, top.clamp(min=0)[..., None])[..., 0].long()
    bev = torch.where(top >= 0, bev, torch.full_like(bev, empty_index))
    return bev.flip(0).flip(1)


def class_colors(class_names: Sequence[str]) -> torch.Tensor:
    """The colours of the benchmark class table whose names match ``class_names`` → ``[C, 3]`` uint8.

    Falls back to a fixed pseudo-random palette when no table matches.
    """
    from occbench.data.classes import KITTI360, OCC3D_NUSCENES, SEMANTIC_KITTI

    names = tuple(class_names)
    for table in (SEMANTIC_KITTI, KITTI360, OCC3D_NUSCENES):
        if tuple(table.names) == names:
            return torch.from_numpy(np.array(table.colors, dtype=np.uint8))
    rng = np.random.default_rng(0)
    return torch.from_numpy(rng.integers(0, 256, size=(len(names), 3), dtype=np.uint8))
