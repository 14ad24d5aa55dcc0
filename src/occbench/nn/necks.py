"""Multi-scale necks: FPN and a light MaskDINO-style deformable-attention pixel decoder."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from occbench.nn.blocks import sine_positional_encoding_2d
from occbench.nn.deform_attn import MSDeformAttn2D


class FPN(nn.Module):
    """Feature pyramid network (Lin et al.): 1×1 laterals, nearest top-down addition, 3×3 output convs.

    Args:
        in_channels: channels of each input level (finest first).
        out_channels: channels of every output level.
        num_outs: number of outputs (default ``len(in_channels)``); extra coarser levels are made by
            stride-2 subsampling of the last output (mmdet's ``add_extra_convs=False``).
    """

    def __init__(self, in_channels: list[int], out_channels: int, num_outs: int | None = None) -> None:
        super().__init__()
        self.in_channels = list(in_channels)
        self.num_outs = len(self.in_channels) if num_outs is None else num_outs
        if self.num_outs < len(self.in_channels):
            raise ValueError(f"num_outs {self.num_outs} < number of inputs {len(self.in_channels)}")
        self.lateral = nn.ModuleList(nn.Conv2d(c, out_channels, 1) for c in self.in_channels)
        self.output = nn.ModuleList(nn.Conv2d(out_channels, out_channels, 3, padding=1)
                                    for _ in self.in_channels)
        self.out_channels = out_channels

    def forward(self, features: list[torch.Tensor]) -> list[torch.Tensor]:
        """``features``: ``[B, C_i, H_i, W_i]`` finest first → ``num_outs`` maps ``[B, out_channels, h, w]``.

        Extra levels halve the size of the previous one (rounding up).
        """
        if len(features) != len(self.in_channels):
            raise ValueError(f"expected {len(self.in_channels)} levels, got {len(features)}")
        for f, c in zip(features, self.in_channels, strict=True):
            if f.dim() != 4 or f.shape[1] != c:
                raise ValueError(f"expected a level [B,{c},H,W], got {tuple(f.shape)}")
        laterals = [conv(f) for conv, f in zip(self.lateral, features, strict=True)]
        for i in range(len(laterals) - 1, 0, -1):
            # Upsample to the exact finer size: strides need not divide the input evenly.
            laterals[i - 1] = laterals[i - 1] + F.interpolate(laterals[i], size=laterals[i - 1].shape[-2:],
                                                              mode="nearest")
        outs = [conv(lat) for conv, lat in zip(self.output, laterals, strict=True)]
        while len(outs) < self.num_outs:
            outs.append(F.max_pool2d(outs[-1], kernel_size=1, stride=2))
        return outs


class _Encoder2DLayer(nn.Module):
    """Post-norm multi-scale deformable self-attention + FFN (Deformable-DETR encoder layer)."""

    def __init__(self, channels: int, num_levels: int, num_heads: int, num_points: int, ffn_dim: int,
                 dropout: float) -> None:
        super().__init__()
        self.attn = MSDeformAttn2D(channels, num_heads, num_levels, num_points)
        self.norm1 = nn.LayerNorm(channels)
        self.ffn = nn.Sequential(nn.Linear(channels, ffn_dim), nn.ReLU(inplace=True), nn.Dropout(dropout),
                                 nn.Linear(ffn_dim, channels))
        self.norm2 = nn.LayerNorm(channels)
        self.dropout = nn.Dropout(dropout)

    def forward(self, src: torch.Tensor, pos: torch.Tensor, ref: torch.Tensor, shapes: torch.Tensor,
                starts: torch.Tensor) -> torch.Tensor:
        src = self.norm1(src + self.dropout(self.attn(src + pos, ref, src, shapes, starts)))
        return self.norm2(src + self.dropout(self.ffn(src)))


class DeformableEncoder(nn.Module):
    """Light MaskDINO-style pixel decoder: multi-scale deformable self-attention over all levels.

    The levels are flattened and concatenated; each pixel is a query at its own centre (the same normalised
    location on every level) with a sine positional encoding plus a learned level embedding; after
    ``num_layers`` post-norm attention + FFN layers the sequence is unflattened back into the levels.

    Args:
        channels: channels ``C`` of every level.
        num_levels: number of levels ``L``.
        num_layers: encoder layers.
        num_heads: attention heads.
        num_points: sampling points per head and level.
        ffn_dim: FFN hidden width.
        dropout: dropout in attention output and FFN.
    """

    def __init__(self, channels: int, num_levels: int, num_layers: int, num_heads: int = 8,
                 num_points: int = 4, ffn_dim: int = 1024, dropout: float = 0.0) -> None:
        super().__init__()
        self.channels, self.num_levels = channels, num_levels
        self.level_embed = nn.Parameter(torch.empty(num_levels, channels))
        nn.init.normal_(self.level_embed)
        self.layers = nn.ModuleList(_Encoder2DLayer(channels, num_levels, num_heads, num_points, ffn_dim,
                                                    dropout) for _ in range(num_layers))

    def forward(self, features: list[torch.Tensor]) -> list[torch.Tensor]:
        """``features``: ``L`` maps ``[B, C, H_l, W_l]`` → ``L`` refined maps of the same shapes."""
        if len(features) != self.num_levels:
            raise ValueError(f"expected {self.num_levels} levels, got {len(features)}")
        batch = features[0].shape[0]
        for f in features:
            if f.dim() != 4 or f.shape[:2] != (batch, self.channels):
                raise ValueError(f"expected levels [{batch},{self.channels},H,W], got {tuple(f.shape)}")
        device, dtype = features[0].device, features[0].dtype
        hw = [tuple(f.shape[-2:]) for f in features]
        shapes = torch.tensor(hw, dtype=torch.long, device=device)
        sizes = [h * w for h, w in hw]
        starts = torch.tensor([sum(sizes[:i]) for i in range(len(sizes))], dtype=torch.long, device=device)
        src = torch.cat([f.flatten(2).transpose(1, 2) for f in features], dim=1)  # [B, S, C]
        pos = torch.cat([sine_positional_encoding_2d(h, w, self.channels, device=device, dtype=dtype)
                         .flatten(1).transpose(0, 1) + self.level_embed[lvl]
                         for lvl, (h, w) in enumerate(hw)], dim=0)[None]  # [1, S, C]
        centres = []
        for h, w in hw:
            y, x = torch.meshgrid((torch.arange(h, device=device, dtype=dtype) + 0.5) / h,
                                  (torch.arange(w, device=device, dtype=dtype) + 0.5) / w, indexing="ij")
            centres.append(torch.stack([x, y], dim=-1).reshape(-1, 2))
        # Every pixel's own centre, used as the reference on every level: [B, S, L, 2].
        ref = torch.cat(centres, dim=0)[None, :, None, :].expand(batch, -1, self.num_levels, -1)
        for layer in self.layers:
            src = layer(src, pos, ref, shapes, starts)
        return [lvl.transpose(1, 2).reshape(batch, self.channels, h, w)
                for lvl, (h, w) in zip(src.split(sizes, dim=1), hw, strict=True)]
