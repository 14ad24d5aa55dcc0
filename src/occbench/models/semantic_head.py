"""MLP semantic head on voxelized Gaussian features (the thesis' semantic tuning, §4.2.5)."""

from __future__ import annotations

import torch
from torch import nn

from occbench.nn.blocks import MLP


class SemanticHead(nn.Module):
    """Per-voxel class logits from aggregated Gaussian features.

    Args:
        in_dim: Gaussian feature size ``D``.
        num_classes: ``C`` (the free class included; the caller excludes it, occupancy decides free).
        hidden_dim: hidden width.
        num_layers: linear layers (ReLU between them).
    """

    def __init__(self, in_dim: int, num_classes: int, hidden_dim: int = 256, num_layers: int = 2) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(in_dim)
        self.mlp = MLP(in_dim, hidden_dim, num_classes, num_layers)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        """``features`` ``[..., D]`` → logits ``[..., C]``."""
        if features.shape[-1] != self.norm.normalized_shape[0]:
            raise ValueError(f"expected features [..., {self.norm.normalized_shape[0]}], got {tuple(features.shape)}")
        return self.mlp(self.norm(features))
