"""Small shared pieces: 3D conv-norm-act, MLP, sine positional encodings."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn

from occbench.nn.adabn import AdaptiveBatchNorm3d

NORMS_3D = ("bn", "gn", "none", "adabn")


class ConvNormAct3d(nn.Module):
    """``Conv3d`` → norm → ReLU, with an optional noise-level-conditioned norm.

    Args:
        in_channels: input channels.
        out_channels: output channels.
        kernel_size: cubic kernel size.
        stride: convolution stride.
        dilation: convolution dilation; padding keeps the size ("same") at stride 1.
        norm: ``"bn"`` (``BatchNorm3d``), ``"gn"`` (``GroupNorm`` with up to 8 groups), ``"none"`` or
            ``"adabn"`` (:class:`AdaptiveBatchNorm3d`; ``forward`` then requires ``level``).
        act: whether to apply ReLU.
    """

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int = 3, stride: int = 1,
                 dilation: int = 1, norm: str = "bn", act: bool = True) -> None:
        super().__init__()
        if norm not in NORMS_3D:
            raise ValueError(f"norm must be one of {NORMS_3D}, got {norm!r}")
        self.conditional = norm == "adabn"
        self.conv = nn.Conv3d(in_channels, out_channels, kernel_size, stride=stride,
                              padding=dilation * (kernel_size - 1) // 2, dilation=dilation,
                              bias=norm == "none")
        if norm == "bn":
            self.norm = nn.BatchNorm3d(out_channels)
        elif norm == "gn":
            self.norm = nn.GroupNorm(math.gcd(8, out_channels), out_channels)
        elif norm == "adabn":
            self.norm = AdaptiveBatchNorm3d(out_channels)
        else:
            self.norm = nn.Identity()
        self.act = nn.ReLU(inplace=True) if act else nn.Identity()

    def forward(self, x: torch.Tensor, level: torch.Tensor | None = None) -> torch.Tensor:
        """``x`` ``[B,Cin,X,Y,Z]``, ``level`` ``[B]`` (iff ``norm="adabn"``) → ``[B,Cout,X',Y',Z']``."""
        if x.dim() != 5:
            raise ValueError(f"expected x [B,C,X,Y,Z], got {tuple(x.shape)}")
        x = self.conv(x)
        if self.conditional:
            if level is None:
                raise ValueError("norm='adabn' needs the noise level")
            x = self.norm(x, level)
        else:
            x = self.norm(x)
        return self.act(x)


class MLP(nn.Module):
    """Multi-layer perceptron on the last dimension: ``[..., in_dim] → [..., out_dim]``.

    ``num_layers`` linear layers with ReLU between them (none after the last).
    """

    def __init__(self, in_dim: int, hidden_dim: int, out_dim: int, num_layers: int = 2) -> None:
        super().__init__()
        if num_layers < 1:
            raise ValueError(f"num_layers must be >= 1, got {num_layers}")
        dims = [in_dim] + [hidden_dim] * (num_layers - 1) + [out_dim]
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(dims[:-1], dims[1:], strict=True))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x`` ``[..., in_dim]`` → ``[..., out_dim]``."""
        if x.shape[-1] != self.layers[0].in_features:
            raise ValueError(f"expected last dim {self.layers[0].in_features}, got {tuple(x.shape)}")
        for i, layer in enumerate(self.layers):
            x = layer(x)
            if i < len(self.layers) - 1:
                x = torch.relu(x)
        return x


def _sine_1d(n: int, num_feats: int, temperature: float, device: torch.device | None,
             dtype: torch.dtype) -> torch.Tensor:
    """DETR sine encoding of ``n`` cell centres normalised to ``(0, 2π)`` → ``[n, num_feats]``."""
    pos = (torch.arange(n, device=device, dtype=dtype) + 0.5) / n * (2 * math.pi)
    dim_t = torch.arange(num_feats, device=device, dtype=dtype)
    dim_t = temperature ** (2 * torch.div(dim_t, 2, rounding_mode="floor") / num_feats)
    angles = pos[:, None] / dim_t
    # Interleave sin on even and cos on odd features, as DETR does.
    return torch.stack([angles[:, 0::2].sin(), angles[:, 1::2].cos()], dim=-1).flatten(1)


def sine_positional_encoding_2d(height: int, width: int, dim: int, temperature: float = 10000.0,
                                device: torch.device | None = None,
                                dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """DETR-style normalised sine positional encoding of an ``H×W`` map.

    The first ``dim/2`` channels encode the row (y), the rest the column (x), each from the cell centre
    normalised to ``(0, 2π)``.

    Returns:
        ``[dim, H, W]``.
    """
    if dim % 4 != 0:
        raise ValueError(f"dim must be divisible by 4, got {dim}")
    pos_y = _sine_1d(height, dim // 2, temperature, device, dtype)
    pos_x = _sine_1d(width, dim // 2, temperature, device, dtype)
    return torch.cat([pos_y[:, None, :].expand(height, width, -1),
                      pos_x[None, :, :].expand(height, width, -1)], dim=-1).permute(2, 0, 1)


def sine_positional_encoding_3d(shape: Sequence[int], dim: int, temperature: float = 10000.0,
                                device: torch.device | None = None,
                                dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """Sine positional encoding of an ``X×Y×Z`` volume (DETR's 2-D encoding extended to three axes).

    Each axis gets ``2·ceil(dim/6)`` channels (X first, then Y, Z); the concatenation is truncated to ``dim``.

    Returns:
        ``[dim, X, Y, Z]``.
    """
    if len(shape) != 3 or dim < 1:
        raise ValueError(f"expected a 3-D shape and dim >= 1, got {tuple(shape)}, {dim}")
    size_x, size_y, size_z = (int(s) for s in shape)
    feats = 2 * math.ceil(dim / 6)
    pos_x, pos_y, pos_z = (_sine_1d(n, feats, temperature, device, dtype) for n in (size_x, size_y, size_z))
    pos = torch.cat([pos_x[:, None, None, :].expand(-1, size_y, size_z, -1),
                     pos_y[None, :, None, :].expand(size_x, -1, size_z, -1),
                     pos_z[None, None, :, :].expand(size_x, size_y, -1, -1)], dim=-1)
    return pos[..., :dim].permute(3, 0, 1, 2)
