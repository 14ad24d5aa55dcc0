"""3D U-Nets: double-conv blocks with optional noise-level conditioning (AdaBN in every block), or the
VisHall3D code's dilated-bottleneck U-Net."""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from occbench.nn.blocks import Bottleneck3D, ConvNormAct3d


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


def _pad_to_multiple(x: torch.Tensor, factor: int) -> torch.Tensor:
    """Zero-pad ``[B, C, X, Y, Z]`` at the far end of each axis to multiples of ``factor``."""
    pad = [(-s) % factor for s in x.shape[2:]]
    # F.pad takes (last-dim before, after, ...) pairs from the last axis backwards.
    return F.pad(x, (0, pad[2], 0, pad[1], 0, pad[0])) if any(pad) else x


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
        h = self.stem(_pad_to_multiple(x, 2 ** (self.num_levels - 1)), level)
        skips = []
        for down, enc in zip(self.downs, self.encoders, strict=True):
            skips.append(h)
            h = enc(down(h, level), level)
        for i in reversed(range(self.num_levels - 1)):
            h = self.decoders[i](torch.cat([self.ups[i](h, level), skips[i]], dim=1), level)
        out = self.head(h)
        return out[:, :, : size[0], : size[1], : size[2]]


class _Process(nn.Sequential):
    """Bottlenecks at one resolution (the code's ``Process``), one per dilation."""

    def __init__(self, channels: int, dilations: Sequence[int]) -> None:
        super().__init__(*(Bottleneck3D(channels, (d, d, d)) for d in dilations))


class BottleneckUNet3D(nn.Module):
    """The VisHall3D code's 3-D U-Net (``luang321/vishall3d`` ``models/modules/unet3d.py`` L209-257, MonoScene's).

    Level ``i`` has ``channels · channel_mults[i]`` channels (default ``1, 2, 4``). The encoder runs
    :class:`~occbench.nn.blocks.Bottleneck3D` blocks with dilations ``1, 2, 3`` at the first level and
    ``1, 1, 1`` below; downsampling is average pooling then a 1×1×1 conv-BN; the decoder upsamples by a
    transposed conv-BN-ReLU, adds the skip (the level's input before its bottlenecks) and runs dilations
    ``1, 2, 3`` at every level but the first (for three levels exactly the code's ``process_l1``,
    ``process_l2``, ``process_l3_u``, ``process_l2_u``). A 1×1×1 conv-BN-ReLU adapts ``in_channels`` when it
    differs from the first width, and a final 1×1×1 convolution gives the output (the paper's U-Net ends in
    one; the code's feeds its head directly). Inputs are zero-padded to multiples of ``2^(num_levels−1)`` and
    the output is cropped back.

    Args:
        in_channels: input channels ``Cin``.
        channels: output channels and width of the first level (widths divisible by 4).
        num_levels: number of resolutions (≥ 1).
        channel_mults: per-level width multipliers (length ``num_levels``).
    """

    def __init__(self, in_channels: int, channels: int, num_levels: int = 3,
                 channel_mults: Sequence[int] | None = None) -> None:
        super().__init__()
        if num_levels < 1:
            raise ValueError(f"num_levels must be >= 1, got {num_levels}")
        mults = list(channel_mults) if channel_mults is not None else [2**i for i in range(num_levels)]
        if len(mults) != num_levels:
            raise ValueError(f"channel_mults needs {num_levels} entries, got {mults}")
        widths = [channels * m for m in mults]
        if any(w % 4 for w in widths):
            raise ValueError(f"bottleneck widths must be divisible by 4, got {widths}")
        self.in_channels, self.num_levels = in_channels, num_levels
        self.stem = (ConvNormAct3d(in_channels, widths[0], kernel_size=1) if in_channels != widths[0]
                     else nn.Identity())
        self.encoders = nn.ModuleList(_Process(w, (1, 2, 3) if i == 0 else (1, 1, 1)) for i, w in enumerate(widths))
        self.downs = nn.ModuleList(nn.Sequential(nn.AvgPool3d(2), nn.Conv3d(widths[i], widths[i + 1], 1, bias=False),
                                                 nn.BatchNorm3d(widths[i + 1])) for i in range(num_levels - 1))
        self.ups = nn.ModuleList(nn.Sequential(nn.ConvTranspose3d(widths[i + 1], widths[i], 3, stride=2, padding=1,
                                                                  output_padding=1),
                                               nn.BatchNorm3d(widths[i]), nn.ReLU(inplace=True))
                                 for i in range(num_levels - 1))
        self.decoders = nn.ModuleList(_Process(widths[i], (1, 2, 3)) for i in range(1, num_levels - 1))
        self.head = nn.Conv3d(widths[0], channels, kernel_size=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``[B, Cin, X, Y, Z]`` → ``[B, channels, X, Y, Z]``."""
        if x.dim() != 5 or x.shape[1] != self.in_channels:
            raise ValueError(f"expected x [B,{self.in_channels},X,Y,Z], got {tuple(x.shape)}")
        size = x.shape[2:]
        h = self.stem(_pad_to_multiple(x, 2 ** (self.num_levels - 1)))
        skips = []
        for i, encoder in enumerate(self.encoders):
            # As the code, the skip of a level is that level's input, before its bottlenecks.
            if i < self.num_levels - 1:
                skips.append(h)
            h = encoder(h)
            if i < self.num_levels - 1:
                h = self.downs[i](h)
        for i in reversed(range(self.num_levels - 1)):
            h = self.ups[i](h) + skips[i]
            if i > 0:
                h = self.decoders[i - 1](h)
        return self.head(h)[:, :, : size[0], : size[1], : size[2]]
