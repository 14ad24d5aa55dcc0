"""Small shared pieces: 3D conv-norm-act, the VisHall3D code's 3-D bottleneck and 2-D U-Net, MLP, sine
positional encodings."""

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


class Bottleneck3D(nn.Module):
    """Factorised dilated 3-D bottleneck (MonoScene's, which the VisHall3D code's 3-D U-Net uses).

    ``1×1×1`` to ``C/4`` → ``1×1×3`` (dilation ``d₀``) → ``1×3×1`` (``d₁``) → ``3×1×1`` (``d₂``), each factor
    also fed forward to the later ones, → ``1×1×1`` back to ``C``, plus the input (``luang321/vishall3d``
    ``models/modules/unet3d.py`` L37-140, at stride 1). BatchNorm after every convolution.

    Args:
        channels: ``C`` (divisible by 4).
        dilations: ``(d₀, d₁, d₂)``.
    """

    def __init__(self, channels: int, dilations: Sequence[int] = (1, 1, 1)) -> None:
        super().__init__()
        if channels % 4:
            raise ValueError(f"channels must be divisible by 4, got {channels}")
        planes = channels // 4
        self.conv1 = nn.Conv3d(channels, planes, 1, bias=False)
        self.bn1 = nn.BatchNorm3d(planes)
        d0, d1, d2 = (int(d) for d in dilations)
        self.conv2 = nn.Conv3d(planes, planes, (1, 1, 3), dilation=(1, 1, d0), padding=(0, 0, d0), bias=False)
        self.bn2 = nn.BatchNorm3d(planes)
        self.conv3 = nn.Conv3d(planes, planes, (1, 3, 1), dilation=(1, d1, 1), padding=(0, d1, 0), bias=False)
        self.bn3 = nn.BatchNorm3d(planes)
        self.conv4 = nn.Conv3d(planes, planes, (3, 1, 1), dilation=(d2, 1, 1), padding=(d2, 0, 0), bias=False)
        self.bn4 = nn.BatchNorm3d(planes)
        self.conv5 = nn.Conv3d(planes, channels, 1, bias=False)
        self.bn5 = nn.BatchNorm3d(channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``[B, C, X, Y, Z]`` → ``[B, C, X, Y, Z]``."""
        out2 = self.bn2(self.conv2(torch.relu(self.bn1(self.conv1(x)))))
        out3 = self.bn3(self.conv3(torch.relu(out2))) + out2
        out4 = self.bn4(self.conv4(torch.relu(out3))) + out2 + out3
        return torch.relu(self.bn5(self.conv5(torch.relu(out4))) + x)


def _conv_bn_2d(in_channels: int, out_channels: int, kernel_size: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(in_channels, out_channels, kernel_size, stride=stride, padding=kernel_size // 2,
                                   bias=False), nn.BatchNorm2d(out_channels))


def _deconv_bn_2d(in_channels: int, out_channels: int) -> nn.Sequential:
    return nn.Sequential(nn.ConvTranspose2d(in_channels, out_channels, 3, stride=2, padding=1, output_padding=1,
                                            bias=False), nn.BatchNorm2d(out_channels))


class SmallUNet2d(nn.Module):
    """The VisHall3D code's small 2-D U-Net of the depth head (``models/modules/vfnet.py`` L332-377).

    Two stride-2 levels of widths ``2·C`` and ``4·C`` (3×3 conv-BN-ReLU pairs), transposed-conv upsampling
    with 1×1 conv-BN skips, ReLU after each merge, and a final 1×1 convolution to ``out_channels``.

    Args:
        in_channels: ``C``.
        out_channels: output channels.
    """

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__()
        c = in_channels
        self.conv1, self.conv2 = _conv_bn_2d(c, 2 * c, 3, 2), _conv_bn_2d(2 * c, 2 * c, 3)
        self.conv3, self.conv4 = _conv_bn_2d(2 * c, 4 * c, 3, 2), _conv_bn_2d(4 * c, 4 * c, 3)
        self.conv5, self.conv6 = _deconv_bn_2d(4 * c, 2 * c), _deconv_bn_2d(2 * c, c)
        self.redir1, self.redir2 = _conv_bn_2d(c, c, 1), _conv_bn_2d(2 * c, 2 * c, 1)
        self.out = nn.Conv2d(c, out_channels, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``[B, C, h, w]`` with ``h``, ``w`` divisible by 4 → ``[B, out_channels, h, w]``."""
        if x.dim() != 4 or x.shape[-2] % 4 or x.shape[-1] % 4:
            raise ValueError(f"expected x [B,C,h,w] with h, w divisible by 4, got {tuple(x.shape)}")
        conv2 = torch.relu(self.conv2(torch.relu(self.conv1(x))))
        conv4 = torch.relu(self.conv4(torch.relu(self.conv3(conv2))))
        conv5 = torch.relu(self.conv5(conv4) + self.redir2(conv2))
        conv6 = torch.relu(self.conv6(conv5) + self.redir1(x))
        return self.out(conv6)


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
             dtype: torch.dtype, offset: float = 0.5) -> torch.Tensor:
    """DETR sine encoding of cells ``(i + offset) / n`` scaled to ``2π`` → ``[n, num_feats]``."""
    pos = (torch.arange(n, device=device, dtype=dtype) + offset) / n * (2 * math.pi)
    dim_t = torch.arange(num_feats, device=device, dtype=dtype)
    dim_t = temperature ** (2 * torch.div(dim_t, 2, rounding_mode="floor") / num_feats)
    angles = pos[:, None] / dim_t
    # Interleave sin on even and cos on odd features, as DETR does.
    return torch.stack([angles[:, 0::2].sin(), angles[:, 1::2].cos()], dim=-1).flatten(1)


def sine_positional_encoding_2d(height: int, width: int, dim: int, temperature: float = 10000.0,
                                device: torch.device | None = None,
                                dtype: torch.dtype = torch.float32, offset: float = 0.5) -> torch.Tensor:
    """DETR-style normalised sine positional encoding of an ``H×W`` map.

    The first ``dim/2`` channels encode the row (y), the rest the column (x), each from ``(i + offset) / n``
    scaled to ``2π``: ``offset=0.5`` is the cell centre; ``offset=1`` is DETR's cumulative-sum normalisation,
    which the MaskDINO pixel decoder's ``PositionEmbeddingSine(normalize=True)`` uses.

    Returns:
        ``[dim, H, W]``.
    """
    if dim % 4 != 0:
        raise ValueError(f"dim must be divisible by 4, got {dim}")
    pos_y = _sine_1d(height, dim // 2, temperature, device, dtype, offset)
    pos_x = _sine_1d(width, dim // 2, temperature, device, dtype, offset)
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
