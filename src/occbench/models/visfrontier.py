"""VisFrontierNet: VisHall3D's visible-region reconstruction (seed 000 §3, DESIGN.md §5 steps 1–6)."""

from __future__ import annotations

from collections.abc import Mapping

import torch
import torch.nn.functional as F
from torch import nn

from occbench.geometry.camera import pixel_rays, transform_points
from occbench.geometry.grid import GridSpec
from occbench.geometry.lifting import hard_lift, lift_splat, roi_voxel_features, voxel_udf
from occbench.geometry.visibility import VISIBLE, voxel_visibility
from occbench.losses.depth import bin_centers
from occbench.models.ssc_head import SSCHead
from occbench.nn.backbones import ResNetBackbone
from occbench.nn.blocks import ConvNormAct3d
from occbench.nn.deform_attn import DeformableEncoder3D
from occbench.nn.necks import FPN, DeformableEncoder
from occbench.nn.unet3d import UNet3D

HARD_LIFTING = ("project", "depth")
VOLUME_NETS = ("convs", "unet")


def space_to_depth_3d(x: torch.Tensor, factor: int) -> torch.Tensor:
    """Fold ``factor³`` neighbouring voxels into channels: ``[B, C, X, Y, Z]`` → ``[B, C·f³, X/f, Y/f, Z/f]``."""
    b, c, nx, ny, nz = x.shape
    if nx % factor or ny % factor or nz % factor:
        raise ValueError(f"volume {(nx, ny, nz)} is not divisible by {factor}")
    x = x.reshape(b, c, nx // factor, factor, ny // factor, factor, nz // factor, factor)
    return x.permute(0, 1, 3, 5, 7, 2, 4, 6).reshape(b, c * factor**3, nx // factor, ny // factor, nz // factor)


class _ConvBN2d(nn.Sequential):
    def __init__(self, in_channels: int, out_channels: int, kernel_size: int = 3) -> None:
        super().__init__(nn.Conv2d(in_channels, out_channels, kernel_size, padding=kernel_size // 2, bias=False),
                         nn.BatchNorm2d(out_channels), nn.ReLU(inplace=True))


class VisFrontierNet(nn.Module):
    """Image → visible-frontier volume → full-grid SSC logits.

    1. ResNet (``backbone``: ``depth``, ``weights``, ``trainable``) + FPN (``neck.channels``), optionally
       ``neck.deform_layers`` MaskDINO-style deformable encoder layers; the levels are resized to stride
       ``feat_stride`` and summed into ``F2D``.
    2. Depth head on ``F2D`` and the input depth ``D`` folded ``feat_stride²`` into channels (as the public
       code): context features and logits of ``Dp`` over ``depth_bins`` uniform bins on
       ``[depth_min, depth_max)``.
    3. Visibility of every full-grid voxel centre from ``D`` with margin ``theta_a`` (``visibility`` mode).
    4. ``udf=True``: UDF volume (β ``udf_beta``, radius ``udf_radius``) at full resolution folded to stride
       ``stride`` and encoded by 3-D convolutions, plus RoI-aligned ``F2D`` per coarse voxel (summed).
       ``udf=False`` (ablation baseline) lifts by hard assignment: ``hard_lifting="project"`` gives each
       voxel the feature of the pixel it projects to; ``"depth"`` (the public code's choice) keeps the RoI
       features only in voxels hit by a back-projected pixel of ``D``.
    5. ``refine``: Lift-Splat of the context features weighted by ``Dp`` added to the volume, then
       ``refine_layers`` 3-D deformable self-attention layers (``refine_heads``, ``refine_points``).
    6. A volume network (``convs``: three 3×3×3 conv blocks as the public code; ``unet``: a 3-D U-Net, the
       single-head baseline) and :class:`SSCHead` to the full grid.

    Args:
        num_classes: ``C``.
        grid: the full label grid; its shape must be divisible by ``stride``.
        image_size: ``(H, W)``, divisible by ``feat_stride``.
        empty_index: empty class (masked classification).

    ``forward`` returns a dict: ``logits [B,C,X,Y,Z]``, ``features [B,channels,X/s,Y/s,Z/s]`` (the visible
    context), ``depth_logits [B,D,H/f,W/f]``, ``expected_depth [B,H/f,W/f]`` (E[Dp]), ``visibility
    [B,X,Y,Z]`` uint8 and, with ``udf``, ``udf [B,X,Y,Z]``.
    """

    def __init__(self, num_classes: int, grid: GridSpec, image_size: tuple[int, int], *, empty_index: int = 0,
                 stride: int = 4, channels: int = 64, feat_stride: int = 8,
                 backbone: Mapping | None = None, neck: Mapping | None = None,
                 depth_bins: int = 128, depth_min: float = 0.0, depth_max: float = 51.2,
                 theta_a: float = 3.5, visibility: str = "occlusion_aware",
                 udf: bool = True, udf_beta: float = 10.0, udf_radius: float = 1.0, hard_lifting: str = "project",
                 refine: bool = True, refine_layers: int = 3, refine_heads: int = 4, refine_points: int = 4,
                 refine_ffn: int = 256, volume_net: str = "convs", unet_levels: int = 3) -> None:
        super().__init__()
        if hard_lifting not in HARD_LIFTING:
            raise ValueError(f"hard_lifting must be one of {HARD_LIFTING}, got {hard_lifting!r}")
        if volume_net not in VOLUME_NETS:
            raise ValueError(f"volume_net must be one of {VOLUME_NETS}, got {volume_net!r}")
        if visibility not in ("occlusion_aware", "oov_only"):
            raise ValueError(f"visibility must be 'occlusion_aware' or 'oov_only', got {visibility!r}")
        height, width = image_size
        if height % feat_stride or width % feat_stride:
            raise ValueError(f"image size {tuple(image_size)} must be divisible by feat_stride={feat_stride}")
        self.grid = grid
        self.coarse_grid = grid.coarsen(stride)
        self.image_size = (int(height), int(width))
        self.num_classes, self.empty_index = num_classes, empty_index
        self.stride, self.channels, self.feat_stride = stride, channels, feat_stride
        self.depth_bins, self.depth_min, self.depth_max = depth_bins, float(depth_min), float(depth_max)
        self.theta_a, self.visibility = float(theta_a), visibility
        self.udf, self.udf_beta, self.udf_radius, self.hard_lifting = udf, float(udf_beta), float(udf_radius), \
            hard_lifting
        self.refine = refine

        backbone = dict(backbone or {})
        neck = dict(neck or {})
        self.backbone = ResNetBackbone(depth=int(backbone.get("depth", 50)), weights=backbone.get("weights"),
                                       trainable=bool(backbone.get("trainable", True)))
        neck_channels = int(neck.get("channels", 256))
        self.fpn = FPN(self.backbone.out_channels, neck_channels)
        deform_layers = int(neck.get("deform_layers", 0))
        self.pixel_decoder = (DeformableEncoder(neck_channels, len(self.backbone.out_channels), deform_layers,
                                                num_heads=int(neck.get("heads", 8)),
                                                num_points=int(neck.get("points", 4)),
                                                ffn_dim=int(neck.get("ffn_dim", 4 * neck_channels)))
                              if deform_layers > 0 else None)
        self.level_proj = nn.ModuleList(_ConvBN2d(neck_channels, channels, 1) for _ in self.backbone.out_channels)

        self.depth_net = nn.Sequential(_ConvBN2d(channels + feat_stride**2, channels),
                                       _ConvBN2d(channels, channels))
        self.depth_logits = nn.Conv2d(channels, depth_bins, 1)
        self.register_buffer("bin_centers", bin_centers(self.depth_min, self.depth_max, depth_bins),
                             persistent=False)

        self.roi_proj = nn.Sequential(nn.Conv3d(channels, channels, 1), nn.ReLU(inplace=True),
                                      nn.Conv3d(channels, channels, 1))
        if udf:
            self.udf_encoder = nn.Sequential(ConvNormAct3d(stride**3, channels, kernel_size=1),
                                             ConvNormAct3d(channels, channels),
                                             nn.Conv3d(channels, channels, 3, padding=1))
        if refine:
            self.splat_proj = nn.Conv3d(channels, channels, 1)
            self.refiner = DeformableEncoder3D(channels, refine_layers, num_heads=refine_heads,
                                               num_points=refine_points, ffn_dim=refine_ffn)
        if volume_net == "convs":
            self.volume_net = nn.Sequential(*(ConvNormAct3d(channels, channels) for _ in range(3)))
        else:
            self.volume_net = UNet3D(channels, channels, num_levels=unet_levels)
        self.head = SSCHead(channels, num_classes, stride, empty_index=empty_index)
        self.register_buffer("centers", grid.centers().reshape(1, -1, 3), persistent=False)

    def image_features(self, img: torch.Tensor) -> torch.Tensor:
        """``img`` ``[B, 3, H, W]`` in 0..1 → ``F2D`` ``[B, channels, H/f, W/f]``."""
        levels = self.fpn(self.backbone(img))
        if self.pixel_decoder is not None:
            levels = self.pixel_decoder(levels)
        size = (img.shape[-2] // self.feat_stride, img.shape[-1] // self.feat_stride)
        return sum(F.interpolate(proj(lvl), size=size, mode="bilinear", align_corners=False)
                   for proj, lvl in zip(self.level_proj, levels, strict=True))

    def _depth_hits(self, depth: torch.Tensor, K: torch.Tensor, cam_from_ego: torch.Tensor) -> torch.Tensor:
        """Coarse voxels containing a back-projected pixel of ``depth`` → ``[B, 1, x, y, z]`` float."""
        b, height, width = depth.shape
        rays = pixel_rays(K, height, width).reshape(b, -1, 3)
        d = depth.reshape(b, -1, 1)
        points = transform_points(torch.linalg.inv(cam_from_ego), rays * d)
        grid = self.coarse_grid
        idx = grid.world_to_index(points)
        keep = grid.contains(idx) & (d[..., 0] > 0)
        nx, ny, nz = grid.shape
        flat = (idx[..., 0] * ny + idx[..., 1]) * nz + idx[..., 2] + torch.arange(b, device=depth.device)[:, None] * \
            grid.num_voxels
        hits = depth.new_zeros(b * grid.num_voxels)
        hits[flat[keep]] = 1.0
        return hits.view(b, 1, nx, ny, nz)

    def forward(self, img: torch.Tensor, K: torch.Tensor, cam_from_ego: torch.Tensor, depth: torch.Tensor,
                mask_invisible: bool = False) -> dict[str, torch.Tensor]:
        """Reconstruct the visible frontier.

        Args:
            img: ``[B, 3, H, W]`` in 0..1.
            K: ``[B, 3, 3]``.
            cam_from_ego: ``[B, 4, 4]``.
            depth: ``[B, H, W]`` input depth ``D`` (0 = none).
            mask_invisible: masked classification: voxels outside the visible set predict empty.

        Returns:
            The dict described in the class docstring.
        """
        b = img.shape[0]
        if img.dim() != 4 or tuple(img.shape[1:]) != (3, *self.image_size):
            raise ValueError(f"expected img [B,3,{self.image_size[0]},{self.image_size[1]}], got {tuple(img.shape)}")
        if K.shape != (b, 3, 3) or cam_from_ego.shape != (b, 4, 4) or depth.shape != (b, *self.image_size):
            raise ValueError(f"expected K [B,3,3], cam_from_ego [B,4,4], depth [B,H,W], got {tuple(K.shape)}, "
                             f"{tuple(cam_from_ego.shape)}, {tuple(depth.shape)}")
        K, cam_from_ego, depth = K.float(), cam_from_ego.float(), depth.float()
        feat = self.image_features(img)
        folded = F.pixel_unshuffle(depth[:, None] / self.depth_max, self.feat_stride)
        context = self.depth_net(torch.cat([feat, folded], dim=1))
        depth_logits = self.depth_logits(context)
        depth_prob = depth_logits.softmax(1)
        out = {"depth_logits": depth_logits,
               "expected_depth": (depth_prob * self.bin_centers[None, :, None, None]).sum(1)}

        points = self.centers.expand(b, -1, -1)
        visibility = voxel_visibility(points, K, cam_from_ego, depth, self.theta_a, self.visibility)
        out["visibility"] = visibility.view(b, *self.grid.shape)

        if self.udf or self.hard_lifting == "depth":
            roi = self.roi_proj(roi_voxel_features(feat, self.feat_stride, self.coarse_grid, K, cam_from_ego,
                                                   self.image_size))
        if self.udf:
            udf = voxel_udf(points, K, cam_from_ego, depth, self.udf_beta, self.udf_radius).view(b, 1,
                                                                                                 *self.grid.shape)
            out["udf"] = udf[:, 0]
            volume = roi + self.udf_encoder(space_to_depth_3d(udf, self.stride))
        elif self.hard_lifting == "project":
            volume = self.roi_proj(hard_lift(feat, self.feat_stride, self.coarse_grid, K, cam_from_ego,
                                             self.image_size))
        else:
            volume = roi * self._depth_hits(depth, K, cam_from_ego)

        if self.refine:
            splat = lift_splat(context, depth_prob, self.bin_centers, K, cam_from_ego, self.feat_stride,
                               self.coarse_grid)
            volume = self.refiner(volume + self.splat_proj(splat))
        features = self.volume_net(volume)
        out["features"] = features
        out["logits"] = self.head(features, out["visibility"] == VISIBLE if mask_invisible else None)
        return out
