"""Adaptive BatchNorm: non-affine BatchNorm with an affine predicted from the noise level (per sample) or from
a condition volume (per voxel)."""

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


class MapAdaptiveBatchNorm3d(nn.Module):
    """Non-affine BatchNorm modulated per voxel by a condition volume (the VisHall3D code's AdaBN).

    ``out = norm(x) · (1 + γ) + β`` with ``[γ, β] = net(cond)``, ``net`` = 3×3×3 conv (``C/2``) → ReLU →
    3×3×3 conv (``C``) → ReLU → 1×1×1 conv (``2C``, no bias): the code's ``t_embedder`` on the folded
    per-voxel displacement map (``luang321/vishall3d`` ``models/modules/Hmae.py`` L66-70, L166-169). The last
    layer starts at zero (the code keeps PyTorch's default), so training starts from plain normalisation.

    Args:
        num_features: channels ``C`` of ``x``.
        cond_channels: channels of ``cond``.
    """

    def __init__(self, num_features: int, cond_channels: int) -> None:
        super().__init__()
        self.num_features = num_features
        self.norm = nn.BatchNorm3d(num_features, affine=False)
        hidden = max(num_features // 2, 1)
        self.net = nn.Sequential(nn.Conv3d(cond_channels, hidden, 3, padding=1), nn.ReLU(inplace=True),
                                 nn.Conv3d(hidden, num_features, 3, padding=1), nn.ReLU(inplace=True),
                                 nn.Conv3d(num_features, 2 * num_features, 1, bias=False))
        nn.init.zeros_(self.net[-1].weight)

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """``x`` ``[B, C, X, Y, Z]``, ``cond`` ``[B, Cc, X, Y, Z]`` → ``[B, C, X, Y, Z]``."""
        if x.dim() != 5 or x.shape[1] != self.num_features:
            raise ValueError(f"expected x [B,{self.num_features},X,Y,Z], got {tuple(x.shape)}")
        if cond.dim() != 5 or cond.shape[0] != x.shape[0] or cond.shape[2:] != x.shape[2:]:
            raise ValueError(f"expected cond [{x.shape[0]},Cc,{','.join(map(str, x.shape[2:]))}], got "
                             f"{tuple(cond.shape)}")
        gamma, beta = self.net(cond.to(x.dtype)).chunk(2, dim=1)
        return self.norm(x) * (1 + gamma) + beta
