"""Conv adapters from rendered Gaussian features to the four ResNet stages (the thesis' ResNet supervision).

Seed 001 §4.2.1: rendered features are mapped "to the shape of the four ResNet output stages with four
convolutional layers" and a cosine loss is taken against each stage. Each adapter resizes the rendered map to
its stage's resolution (area averaging) and applies one 3×3 convolution to the stage's channel count; a
strided patch convolution would need D·C₅·32² weights at stride 32.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class StageAdapters(nn.Module):
    """One 3×3 conv per ResNet stage, from the rendered feature size to that stage's channels.

    Args:
        in_channels: rendered feature size ``D``.
        stage_channels: channels of the target stages (e.g. ``[256, 512, 1024, 2048]`` for ResNet-50).
    """

    def __init__(self, in_channels: int, stage_channels: list[int]) -> None:
        super().__init__()
        self.convs = nn.ModuleList(nn.Conv2d(in_channels, c, 3, padding=1) for c in stage_channels)

    def forward(self, rendered: torch.Tensor, sizes: list[tuple[int, int]]) -> list[torch.Tensor]:
        """Map rendered features to every stage.

        Args:
            rendered: ``[B, D, H, W]`` rendered feature maps.
            sizes: ``(H_i, W_i)`` of each target stage.

        Returns:
            ``[B, C_i, H_i, W_i]`` per stage.
        """
        if rendered.dim() != 4 or rendered.shape[1] != self.convs[0].in_channels:
            raise ValueError(f"expected rendered [B,{self.convs[0].in_channels},H,W], got {tuple(rendered.shape)}")
        if len(sizes) != len(self.convs):
            raise ValueError(f"expected {len(self.convs)} stage sizes, got {len(sizes)}")
        return [conv(F.adaptive_avg_pool2d(rendered, size)) for conv, size in zip(self.convs, sizes, strict=True)]
