"""Multi-scale necks: FPN, a light deformable-attention encoder over FPN levels, and MaskDINO's pixel decoder
(with the key tables that load MaskDINO checkpoints into it)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from occbench.nn.blocks import sine_positional_encoding_2d
from occbench.nn.deform_attn import MSDeformAttn2D, PostNormLayer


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


class _Encoder2DLayer(PostNormLayer):
    """Post-norm multi-scale deformable self-attention + FFN (Deformable-DETR encoder layer)."""

    def __init__(self, channels: int, num_levels: int, num_heads: int, num_points: int, ffn_dim: int,
                 dropout: float) -> None:
        super().__init__(MSDeformAttn2D(channels, num_heads, num_levels, num_points), channels, ffn_dim, dropout)

    def forward(self, src: torch.Tensor, pos: torch.Tensor, ref: torch.Tensor, shapes: torch.Tensor,
                starts: torch.Tensor) -> torch.Tensor:
        return self.residual(src, self.attn(src + pos, ref, src, shapes, starts))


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
        pos_offset: cell offset of the sine encoding (see ``sine_positional_encoding_2d``; MaskDINO: 1).
    """

    def __init__(self, channels: int, num_levels: int, num_layers: int, num_heads: int = 8,
                 num_points: int = 4, ffn_dim: int = 1024, dropout: float = 0.0, pos_offset: float = 0.5) -> None:
        super().__init__()
        self.channels, self.num_levels, self.pos_offset = channels, num_levels, pos_offset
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
        pos = torch.cat([sine_positional_encoding_2d(h, w, self.channels, device=device, dtype=dtype,
                                                     offset=self.pos_offset)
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


class MaskDINOPixelDecoder(nn.Module):
    """MaskDINO's pixel decoder as the VisHall3D code uses it (``MaskDINOEncoder``, R50 panoptic config).

    C3, C4, C5 are projected to ``channels`` (1×1 conv + GroupNorm(32)) and a fourth level of stride 64 is
    made from C5 (3×3 stride-2 conv + GroupNorm); ``num_layers`` multi-scale deformable self-attention layers
    (:class:`DeformableEncoder`, sine encoding with MaskDINO's normalisation) run over the four levels in
    MaskDINO's order (strides 8, 16, 32, 64). As the VisHall3D code (``luang321/vishall3d``
    ``models/modules/mmdet_wrapper.py`` L151-158) the output is the raw backbone C2 and the encoded
    strides 8, 16, 32; MaskDINO's mask branch (``adapter_1``, ``layer_1``, ``mask_features``), whose output
    the code drops, is not built.

    Args:
        in_channels: channels of C2..C5.
        channels: width ``d`` (divisible by 32 for GroupNorm(32)).
        num_layers: encoder layers (MaskDINO: 6).
        num_heads, num_points, ffn_dim: attention heads, points per head and level, FFN width (MaskDINO:
            8, 4, 2048).
    """

    def __init__(self, in_channels: list[int], channels: int = 256, num_layers: int = 6, num_heads: int = 8,
                 num_points: int = 4, ffn_dim: int = 2048) -> None:
        super().__init__()
        if len(in_channels) != 4:
            raise ValueError(f"MaskDINOPixelDecoder needs the four ResNet stages C2..C5, got {len(in_channels)}")
        if channels % 32:
            raise ValueError(f"channels must be divisible by 32 (GroupNorm(32)), got {channels}")
        self.in_channels, self.channels = list(in_channels), channels
        self.out_channels = [in_channels[0], channels, channels, channels]
        projections = [nn.Sequential(nn.Conv2d(c, channels, 1), nn.GroupNorm(32, channels)) for c in in_channels[1:]]
        projections.append(nn.Sequential(nn.Conv2d(in_channels[-1], channels, 3, stride=2, padding=1),
                                         nn.GroupNorm(32, channels)))
        self.input_proj = nn.ModuleList(projections)
        for proj in self.input_proj:
            nn.init.xavier_uniform_(proj[0].weight)
            nn.init.zeros_(proj[0].bias)
        self.transformer = DeformableEncoder(channels, 4, num_layers, num_heads=num_heads, num_points=num_points,
                                             ffn_dim=ffn_dim, pos_offset=1.0)

    def forward(self, features: list[torch.Tensor]) -> list[torch.Tensor]:
        """C2..C5 ``[B, C_i, H_i, W_i]`` → ``[C2, P3, P4, P5]`` (``P`` with ``channels`` channels)."""
        if len(features) != 4:
            raise ValueError(f"expected the four levels C2..C5, got {len(features)}")
        levels = [proj(f) for proj, f in zip(self.input_proj[:3], features[1:], strict=True)]
        levels.append(self.input_proj[3](features[-1]))
        return [features[0], *self.transformer(levels)[:3]]


_ATTN = r"(?P<part>sampling_offsets|attention_weights|value_proj|output_proj)\.(?P<p>weight|bias)$"
# MaskDINO checkpoint key → MaskDINOPixelDecoder key, for the detectron2 release (IDEA-Research/MaskDINO,
# maskdino/modeling/pixel_decoder/maskdino_encoder.py: ``sem_seg_head.pixel_decoder``) and the mmdet port the
# VisHall3D code loads (its maskdino/models/maskdino_encoder_layers.py: ``panoptic_head.pixel_decoder``, mmcv
# FFN ``layers.0.0`` / ``layers.1`` and ``norms.0`` / ``norms.1``).
MASKDINO_DECODER_KEYS: tuple[tuple[str, str], ...] = (
    (r"sem_seg_head\.pixel_decoder\.input_proj\.(?P<level>[0-3])\.(?P<op>[01])\.(?P<p>weight|bias)$",
     "input_proj.{level}.{op}.{p}"),
    (r"sem_seg_head\.pixel_decoder\.transformer\.level_embed$", "transformer.level_embed"),
    (r"sem_seg_head\.pixel_decoder\.transformer\.encoder\.layers\.(?P<layer>\d+)\.self_attn\." + _ATTN,
     "transformer.layers.{layer}.attn.{part}.{p}"),
    (r"sem_seg_head\.pixel_decoder\.transformer\.encoder\.layers\.(?P<layer>\d+)\.norm(?P<n>[12])\.(?P<p>weight|bias)$",
     "transformer.layers.{layer}.norm{n}.{p}"),
    (r"sem_seg_head\.pixel_decoder\.transformer\.encoder\.layers\.(?P<layer>\d+)\.linear1\.(?P<p>weight|bias)$",
     "transformer.layers.{layer}.ffn.0.{p}"),
    (r"sem_seg_head\.pixel_decoder\.transformer\.encoder\.layers\.(?P<layer>\d+)\.linear2\.(?P<p>weight|bias)$",
     "transformer.layers.{layer}.ffn.3.{p}"),
    (r"panoptic_head\.pixel_decoder\.input_proj\.(?P<level>[0-3])\.(?P<op>[01])\.(?P<p>weight|bias)$",
     "input_proj.{level}.{op}.{p}"),
    (r"panoptic_head\.pixel_decoder\.transformer\.level_embed$", "transformer.level_embed"),
    (r"panoptic_head\.pixel_decoder\.transformer\.encoder\.layers\.(?P<layer>\d+)\.self_attn\." + _ATTN,
     "transformer.layers.{layer}.attn.{part}.{p}"),
    (r"panoptic_head\.pixel_decoder\.transformer\.encoder\.layers\.(?P<layer>\d+)\.norms\.0\.(?P<p>weight|bias)$",
     "transformer.layers.{layer}.norm1.{p}"),
    (r"panoptic_head\.pixel_decoder\.transformer\.encoder\.layers\.(?P<layer>\d+)\.norms\.1\.(?P<p>weight|bias)$",
     "transformer.layers.{layer}.norm2.{p}"),
    (r"panoptic_head\.pixel_decoder\.transformer\.encoder\.layers\.(?P<layer>\d+)\.ffn\.layers\.0\.0\.(?P<p>weight|bias)$",
     "transformer.layers.{layer}.ffn.0.{p}"),
    (r"panoptic_head\.pixel_decoder\.transformer\.encoder\.layers\.(?P<layer>\d+)\.ffn\.layers\.1\.(?P<p>weight|bias)$",
     "transformer.layers.{layer}.ffn.3.{p}"),
)
# Parts of a MaskDINO checkpoint the VisHall3D code does not use: the mask branch, the transformer decoder,
# the loss buffers and the pixel normalisation.
MASKDINO_UNUSED_KEYS: tuple[str, ...] = (
    r"(sem_seg_head|panoptic_head)\.pixel_decoder\.(mask_features|adapter_\d+|layer_\d+)\.",
    r"(sem_seg_head|panoptic_head)\.predictor\.", r"(panoptic_head\.)?criterion\.", r"pixel_(mean|std)$",
    r"data_preprocessor\.")
