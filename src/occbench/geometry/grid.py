"""Voxel grids: one ``GridSpec`` describes every ``[X, Y, Z]`` volume in the ego frame."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import torch


def _triple(value: float | tuple[float, float, float] | list[float], name: str) -> tuple[float, float, float]:
    if isinstance(value, int | float):
        return (float(value),) * 3
    values = tuple(float(v) for v in value)
    if len(values) != 3:
        raise ValueError(f"GridSpec.{name} must be a number or 3 numbers, got {value!r}")
    return values  # type: ignore[return-value]


@dataclass(frozen=True)
class GridSpec:
    """A regular voxel grid in the ego/LiDAR frame (x forward, y left, z up).

    Voxel ``(i, j, k)`` covers ``origin + [idx, idx + 1) * voxel_size`` on each axis; its centre is
    ``origin + (idx + 0.5) * voxel_size``. Volumes on the grid are indexed ``[X, Y, Z]``.

    Args:
        origin: world coordinates (metres) of the lower corner of voxel ``(0, 0, 0)``.
        voxel_size: edge length in metres, one number or one per axis.
        shape: number of voxels ``(X, Y, Z)``.
    """

    origin: tuple[float, float, float]
    voxel_size: tuple[float, float, float]
    shape: tuple[int, int, int]

    PRESETS: ClassVar[dict[str, dict]] = {
        "semantickitti": {"origin": (0.0, -25.6, -2.0), "voxel_size": 0.2, "shape": (256, 256, 32)},
        "kitti360": {"origin": (0.0, -25.6, -2.0), "voxel_size": 0.2, "shape": (256, 256, 32)},
        "occ3d_nuscenes": {"origin": (-40.0, -40.0, -1.0), "voxel_size": 0.4, "shape": (200, 200, 16)},
    }

    def __init__(self, origin, voxel_size, shape) -> None:
        object.__setattr__(self, "origin", _triple(origin, "origin"))
        object.__setattr__(self, "voxel_size", _triple(voxel_size, "voxel_size"))
        dims = tuple(int(s) for s in shape)
        if len(dims) != 3 or min(dims) <= 0:
            raise ValueError(f"GridSpec.shape must be 3 positive integers, got {shape!r}")
        if min(self.voxel_size) <= 0:
            raise ValueError(f"GridSpec.voxel_size must be positive, got {voxel_size!r}")
        object.__setattr__(self, "shape", dims)

    @classmethod
    def preset(cls, name: str) -> GridSpec:
        """The official grid of a dataset: ``semantickitti``, ``kitti360`` or ``occ3d_nuscenes``."""
        if name not in cls.PRESETS:
            raise KeyError(f"unknown grid preset {name!r}; expected one of {sorted(cls.PRESETS)}")
        return cls(**cls.PRESETS[name])

    @classmethod
    def from_extent(cls, lower, upper, voxel_size) -> GridSpec:
        """The grid covering the box ``[lower, upper)`` with the given voxel size (sizes must divide)."""
        lower, upper, size = _triple(lower, "origin"), _triple(upper, "upper"), _triple(voxel_size, "voxel_size")
        counts = [(hi - lo) / s for lo, hi, s in zip(lower, upper, size, strict=True)]
        rounded = [round(c) for c in counts]
        if any(abs(c - r) > 1e-6 for c, r in zip(counts, rounded, strict=True)):
            raise ValueError(f"voxel size {voxel_size} does not divide the extent {lower}..{upper}")
        return cls(lower, size, rounded)

    def coarsen(self, factor: int) -> GridSpec:
        """The same extent with voxels ``factor`` times larger on every axis."""
        if any(s % factor for s in self.shape):
            raise ValueError(f"grid shape {self.shape} is not divisible by {factor}")
        return GridSpec(self.origin, [v * factor for v in self.voxel_size], [s // factor for s in self.shape])

    @property
    def upper(self) -> tuple[float, float, float]:
        """World coordinates of the grid's upper corner."""
        return tuple(o + v * s for o, v, s in zip(self.origin, self.voxel_size, self.shape, strict=True))

    @property
    def num_voxels(self) -> int:
        return self.shape[0] * self.shape[1] * self.shape[2]

    def _tensors(self, like: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        kwargs = {"dtype": like.dtype, "device": like.device} if like is not None else {}
        return torch.tensor(self.origin, **kwargs), torch.tensor(self.voxel_size, **kwargs)

    def world_to_index(self, points: torch.Tensor) -> torch.Tensor:
        """World points ``[..., 3]`` → integer voxel indices ``[..., 3]`` (int64; may lie outside the grid)."""
        origin, size = self._tensors(points)
        return torch.floor((points - origin) / size).long()

    def contains(self, idx: torch.Tensor) -> torch.Tensor:
        """Whether integer indices ``[..., 3]`` lie inside the grid → bool ``[...]``."""
        upper = torch.tensor(self.shape, device=idx.device)
        return ((idx >= 0) & (idx < upper)).all(dim=-1)

    def centers(self, device: torch.device | str | None = None, dtype: torch.dtype = torch.float32) -> torch.Tensor:
        """Centres of all voxels → ``[X, Y, Z, 3]`` in metres."""
        axes = [
            o + (torch.arange(n, device=device, dtype=dtype) + 0.5) * v
            for o, v, n in zip(self.origin, self.voxel_size, self.shape, strict=True)
        ]
        return torch.stack(torch.meshgrid(*axes, indexing="ij"), dim=-1)

    def to_dict(self) -> dict:
        return {"origin": list(self.origin), "voxel_size": list(self.voxel_size), "shape": list(self.shape)}
