"""Adaptive BatchNorm: non-affine BatchNorm with a per-sample affine predicted from the noise level."""

from __future__ import annotations

import torch
from torch import nn


class AdaptiveBatchNorm3d(nn.Module):
    """``BatchNorm3d(affine=False)`` followed by a per-sample scale and shift from an MLP of the noise level.

    ``out = norm(x) · (1 + γ(level)) + β(level)`` with ``[γ, β] = MLP(level)`` (Linear(1, hidden) → SiLU →
    Linear(hidden, 2C)). The residual form ``1 + γ`` with a zero-initialised last layer starts as plain
    normalisation, so the conditioning is learned from an identity.

    Args:
        num_features: channels ``C``.
        hidden: MLP hidden width.
        eps: BatchNorm epsilon.
        momentum: BatchNorm running-statistics momentum.
    """

    def __init__(self, num_features: int, hidden: int = 64, eps: float = 1e-5, momentum: float = 0.1) -> None:
        super().__init__()
        self.num_features = num_features
        self.norm = nn.BatchNorm3d(num_features, eps=eps, momentum=momentum, affine=False)
        self.mlp = nn.Sequential(nn.Linear(1, hidden), nn.SiLU(), nn.Linear(hidden, 2 * num_features))
        nn.init.zeros_(self.mlp[2].weight)
        nn.init.zeros_(self.mlp[2].bias)

    def affine(self, level: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-sample ``(γ, β)``, each ``[B, C]``, for noise levels ``level`` ``[B]``."""
        if level.dim() != 1:
            raise ValueError(f"expected level [B], got {tuple(level.shape)}")
        gamma, beta = self.mlp(level.to(self.mlp[0].weight.dtype)[:, None]).chunk(2, dim=-1)
        return gamma, beta

    def forward(self, x: torch.Tensor, level: torch.Tensor) -> torch.Tensor:
        """Normalise ``x`` ``[B,C,X,Y,Z]`` and modulate it by ``level`` ``[B]`` (float) → ``[B,C,X,Y,Z]``."""
        if x.dim() != 5 or x.shape[1] != self.num_features:
            raise ValueError(f"expected x [B,{self.num_features},X,Y,Z], got {tuple(x.shape)}")
        if level.shape != (x.shape[0],):
            raise ValueError(f"expected level [{x.shape[0]}], got {tuple(level.shape)}")
        gamma, beta = self.affine(level)
        return self.norm(x) * (1 + gamma[:, :, None, None, None]) + beta[:, :, None, None, None]
