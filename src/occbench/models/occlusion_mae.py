"""OcclusionMAE: VisHall3D's hallucination of occluded and out-of-view voxels (seed 000 §4)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from occbench.models.ssc_head import SSCHead
from occbench.models.visfrontier import space_to_depth_3d
from occbench.nn.adabn import AdaptiveBatchNorm3d
from occbench.nn.noise import structured_noise
from occbench.nn.unet3d import UNet3D

FUSIONS = ("concat", "add")


class OcclusionMAE(nn.Module):
    """Denoise the visible prediction and complete the full volume.

    The visible prediction (class ids, ``num_classes`` = mask token for voxels outside the visible set) is
    perturbed in training by :func:`~occbench.nn.noise.structured_noise` (level ``σ`` per sample, up to
    ``max_shift`` voxels, along ``noise_axes``), embedded per voxel (``embed_dim`` channels), folded to
    stride ``stride`` and projected to ``channels``; adaptive BatchNorm conditioned on ``σ / max_shift``
    modulates these latent features; they are fused with the visible-context volume ``F_vis`` (``concat``
    as the seed; ``add`` as the public code) and a 3-D U-Net with the :class:`SSCHead` predicts every voxel.
    In evaluation there is no noise and the level is 0. ``denoise=False`` removes both the noise and AdaBN
    (plain BatchNorm with a learned affine instead).

    Args:
        num_classes: ``C``.
        context_channels: channels of ``F_vis``.
        channels: width of the latent features and the U-Net.
        stride: ratio of the full grid to ``F_vis``.
        max_shift: largest noise level in voxels.
        denoise: structured noise + AdaBN on (seed) or off (ablation).
        noise_axes: horizontal axes of the shifts (``(0, 1)`` seed: depth and lateral; ``(0,)`` public code).
        coherent_columns: shift whole vertical columns together.
        fuse: ``concat`` | ``add``.
        embed_dim: per-voxel label-embedding width before folding.
        unet_levels: U-Net resolutions.
        unet_channel_mults: U-Net width multipliers per level (``None``: 1, 2, 4, ...).
        unet_cond: also condition every U-Net block on the noise level (AdaBN throughout).
        empty_index: empty class of the head.
    """

    def __init__(self, num_classes: int, context_channels: int, channels: int = 64, stride: int = 4, *,
                 max_shift: int = 3, denoise: bool = True, noise_axes: Sequence[int] = (0, 1),
                 coherent_columns: bool = True, fuse: str = "concat", embed_dim: int = 8, unet_levels: int = 3,
                 unet_channel_mults: Sequence[int] | None = None, unet_cond: bool = False,
                 empty_index: int = 0) -> None:
        super().__init__()
        if fuse not in FUSIONS:
            raise ValueError(f"fuse must be one of {FUSIONS}, got {fuse!r}")
        if fuse == "add" and context_channels != channels:
            raise ValueError(f"fuse='add' needs context_channels == channels, got {context_channels}, {channels}")
        if unet_cond and not denoise:
            raise ValueError("unet_cond conditions on the noise level and needs denoise=True")
        self.num_classes, self.context_channels, self.channels, self.stride = (num_classes, context_channels,
                                                                               channels, stride)
        self.max_shift, self.denoise, self.noise_axes = int(max_shift), denoise, tuple(noise_axes)
        self.coherent_columns, self.fuse, self.unet_cond = coherent_columns, fuse, unet_cond
        self.mask_token = num_classes
        self.embed = nn.Embedding(num_classes + 1, embed_dim)
        self.latent = nn.Sequential(nn.Conv3d(embed_dim * stride**3, channels, 1), nn.ReLU(inplace=True),
                                    nn.Conv3d(channels, channels, 1))
        self.norm = AdaptiveBatchNorm3d(channels) if denoise else nn.BatchNorm3d(channels)
        unet_in = channels + context_channels if fuse == "concat" else channels
        self.unet = UNet3D(unet_in, channels, num_levels=unet_levels, cond=unet_cond, channel_mults=unet_channel_mults)
        self.head = SSCHead(channels, num_classes, stride, empty_index=empty_index)

    def forward(self, visible: torch.Tensor, context: torch.Tensor,
                generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """Complete the scene.

        Args:
            visible: ``[B, X, Y, Z]`` int64 class ids, ``num_classes`` (the mask token) outside the visible set.
            context: ``[B, context_channels, X/s, Y/s, Z/s]`` visible-context features ``F_vis``.
            generator: random generator of the noise (training only).

        Returns:
            ``logits [B, C, X, Y, Z]``, ``level [B]`` (voxels; 0 in evaluation) and ``noised [B, X, Y, Z]``.
        """
        if visible.dim() != 4:
            raise ValueError(f"expected visible [B,X,Y,Z], got {tuple(visible.shape)}")
        b = visible.shape[0]
        coarse = tuple(s // self.stride for s in visible.shape[1:])
        if context.shape != (b, self.context_channels, *coarse):
            raise ValueError(f"expected context [{b},{self.context_channels},{coarse}], got {tuple(context.shape)}")
        if int(visible.min()) < 0 or int(visible.max()) > self.mask_token:
            raise ValueError(f"visible labels must be in [0, {self.mask_token}] (mask token {self.mask_token})")
        if self.training and self.denoise:
            noised, level = structured_noise(visible, self.max_shift, axes=self.noise_axes,
                                             coherent_columns=self.coherent_columns, generator=generator)
        else:
            noised, level = visible, torch.zeros(b, device=visible.device)
        z = self.latent(space_to_depth_3d(self.embed(noised).permute(0, 4, 1, 2, 3), self.stride))
        norm_level = level / max(self.max_shift, 1)
        z = self.norm(z, norm_level) if self.denoise else self.norm(z)
        z = torch.cat([z, context], dim=1) if self.fuse == "concat" else z + context
        z = self.unet(z, norm_level if self.unet_cond else None)
        return {"logits": self.head(z), "level": level, "noised": noised}
