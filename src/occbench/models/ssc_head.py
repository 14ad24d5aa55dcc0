"""Masked classification head: per-voxel class logits from a stride-``s`` volume, upsampled to the full grid."""

from __future__ import annotations

import torch
from torch import nn

# Logit given to non-empty classes outside the mask: finite, so a loss that did reach such voxels stays finite.
_MASKED_LOGIT = -1.0e4


class SSCHead(nn.Module):
    """Learned upsampling (transposed convolutions, ×2 each) then 1×1×1 classification, as the VisHall3D code.

    ``log2(stride)`` blocks ``ConvTranspose3d(k=3, s=2)`` → BatchNorm → ReLU (the first halves the channels)
    bring the volume to the full grid; a 1×1×1 conv → ReLU → 1×1×1 conv gives the logits. With a ``mask``,
    voxels outside it are classified as ``empty_index`` with certainty (masked classification: the visible
    frontier model predicts only its visible set).

    Args:
        in_channels: channels of the input volume.
        num_classes: ``C``.
        stride: integer power of two, ratio of the full grid to the input volume (1 = no upsampling).
        empty_index: the class given to masked-out voxels.
    """

    def __init__(self, in_channels: int, num_classes: int, stride: int = 4, empty_index: int = 0) -> None:
        super().__init__()
        if stride < 1 or stride & (stride - 1):
            raise ValueError(f"stride must be a power of two, got {stride}")
        self.in_channels, self.num_classes, self.stride = in_channels, num_classes, stride
        hidden = max(in_channels // 2, 1) if stride > 1 else in_channels
        blocks: list[nn.Module] = []
        channels = in_channels
        for _ in range(stride.bit_length() - 1):
            blocks += [nn.ConvTranspose3d(channels, hidden, kernel_size=3, stride=2, padding=1, output_padding=1),
                       nn.BatchNorm3d(hidden), nn.ReLU(inplace=True)]
            channels = hidden
        self.upsample = nn.Sequential(*blocks)
        self.classifier = nn.Sequential(nn.Conv3d(hidden, hidden, 1), nn.ReLU(inplace=True),
                                        nn.Conv3d(hidden, num_classes, 1))
        masked = torch.full((num_classes,), _MASKED_LOGIT)
        masked[empty_index] = 0.0
        self.register_buffer("masked_logits", masked, persistent=False)

    def forward(self, x: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """Classify.

        Args:
            x: ``[B, Cin, x, y, z]``.
            mask: optional ``[B, s·x, s·y, s·z]`` bool, voxels to classify; the rest predict empty.

        Returns:
            ``[B, C, s·x, s·y, s·z]`` logits.
        """
        if x.dim() != 5 or x.shape[1] != self.in_channels:
            raise ValueError(f"expected x [B,{self.in_channels},x,y,z], got {tuple(x.shape)}")
        logits = self.classifier(self.upsample(x))
        if mask is not None:
            if mask.shape != (logits.shape[0], *logits.shape[2:]):
                raise ValueError(f"mask must be [B,X,Y,Z]={(logits.shape[0], *logits.shape[2:])}, "
                                 f"got {tuple(mask.shape)}")
            fill = self.masked_logits.to(logits.dtype)[None, :, None, None, None]
            logits = torch.where(mask[:, None].bool(), logits, fill)
        return logits
