"""3D U-Net with optional noise-level conditioning (AdaBN in every block)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from occbench.nn.blocks import ConvNormAct3d


class _DoubleConv(nn.Module):
    """Two 3×3×3 conv-norm-ReLU blocks."""

    def __init__(self, in_channels: int, out_channels: int, norm: str) -> None:
        super().__init__()
        self.conv1 = ConvNormAct3d(in_channels, out_channels, norm=norm)
        self.conv2 = ConvNormAct3d(out_channels, out_channels, norm=norm)

    def forward(self, x: torch.Tensor, level: torch.Tensor | None) -> torch.Tensor:
        return self.conv2(self.conv1(x, level), level)


class _Up(nn.Module):
    """Transposed-conv ×2 upsampling → norm → ReLU."""

    def __init__(self, in_channels: int, out_channels: int, norm: str) -> None:
        super().__init__()
        self.deconv = nn.ConvTranspose3d(in_channels, out_channels, kernel_size=2, stride=2, bias=False)
        # A 1×1×1 conv-norm-act reuses ConvNormAct3d's norm handling (bn / gn / adabn) after the deconv.
        self.post = ConvNormAct3d(out_channels, out_channels, kernel_size=1, norm=norm)

    def forward(self, x: torch.Tensor, level: torch.Tensor | None) -> torch.Tensor:
        return self.post(self.deconv(x), level)


class UNet3D(nn.Module):
    """3D U-Net: conv-norm-ReLU blocks, strided-conv downsampling, transposed-conv upsampling, skips.

    ``num_levels`` counts resolutions (``num_levels − 1`` downsamplings by 2). Level ``i`` has
    ``channels · channel_mults[i]`` channels (default multipliers ``1, 2, 4, …``). Inputs whose sizes are
    not divisible by ``2^(num_levels−1)`` are zero-padded at the far end of each axis and the output is
    cropped back. A final 1×1×1 convolution (no norm, no activation) gives the output features.

    Args:
        in_channels: input channels ``Cin``.
        channels: output channels and width of the first level.
        num_levels: number of resolutions (≥ 1).
        cond: use :class:`~occbench.nn.adabn.AdaptiveBatchNorm3d` in every block; ``forward`` then
            requires ``level``. Requires ``norm="bn"``.
        norm: ``"bn"`` | ``"gn"`` | ``"none"`` for the unconditioned blocks.
        channel_mults: per-level width multipliers (length ``num_levels``).
    """

    def __init__(self, in_channels: int, channels: int, num_levels: int = 3, cond: bool = False,
                 norm: str = "bn", channel_mults: Sequence[int] | None = None) -> None:
        super().__init__()
        if num_levels < 1:
            raise ValueError(f"num_levels must be >= 1, got {num_levels}")
        if norm not in ("bn", "gn", "none"):
            raise ValueError(f"norm must be 'bn', 'gn' or 'none', got {norm!r}")
        if cond and norm != "bn":
            raise ValueError("cond=True replaces BatchNorm by AdaBN and needs norm='bn'")
        mults = list(channel_mults) if channel_mults is not None else [2**i for i in range(num_levels)]
        if len(mults) != num_levels:
            raise ValueError(f"channel_mults needs {num_levels} entries, got {mults}")
        self.in_channels = in_channels
        self.cond = cond
        self.num_levels = num_levels
        block_norm = "adabn" if cond else norm
        widths = [channels * m for m in mults]
        self.stem = _DoubleConv(in_channels, widths[0], block_norm)
        self.downs = nn.ModuleList(ConvNormAct3d(widths[i], widths[i + 1], stride=2, norm=block_norm)
                                   for i in range(num_levels - 1))
        self.encoders = nn.ModuleList(_DoubleConv(widths[i + 1], widths[i + 1], block_norm)
                                      for i in range(num_levels - 1))
        self.ups = nn.ModuleList(_Up(widths[i + 1], widths[i], block_norm) for i in range(num_levels - 1))
        self.decoders = nn.ModuleList(_DoubleConv(2 * widths[i], widths[i], block_norm)
                                      for i in range(num_levels - 1))
        self.head = nn.Conv3d(widths[0], channels, kernel_size=1)

    def forward(self, x: torch.Tensor, level: torch.Tensor | None = None) -> torch.Tensor:
        """Run the U-Net.

        Args:
            x: ``[B, Cin, X, Y, Z]``.
            level: ``[B]`` float noise level; required iff ``cond=True``, ignored otherwise.

        Returns:
            ``[B, channels, X, Y, Z]``.
        """
        if x.dim() != 5 or x.shape[1] != self.in_channels:
            raise ValueError(f"expected x [B,{self.in_channels},X,Y,Z], got {tuple(x.shape)}")
        if self.cond:
            if level is None or level.shape != (x.shape[0],):
                raise ValueError(f"cond=True needs level [{x.shape[0]}], got "
                                 f"{None if level is None else tuple(level.shape)}")
        else:
            level = None
        size = x.shape[2:]
        factor = 2 ** (self.num_levels - 1)
        pad = [(-s) % factor for s in size]
        if any(pad):
            # F.pad takes (last-dim before, after, ...) pairs from the last axis backwards.
            x = F.pad(x, (0, pad[2], 0, pad[1], 0, pad[0]))
        h = self.stem(x, level)
        skips = []
        for down, enc in zip(self.downs, self.encoders, strict=True):
            skips.append(h)
            h = enc(down(h, level), level)
        for i in reversed(range(self.num_levels - 1)):
            h = self.decoders[i](torch.cat([self.ups[i](h, level), skips[i]], dim=1), level)
        out = self.head(h)
        return out[:, :, : size[0], : size[1], : size[2]]
