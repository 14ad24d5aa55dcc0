"""Explicit Gaussian pre-training: GaussTR and the thesis' VFM-free replacements (the thesis §4).

Every decoder layer's Gaussians (or only the last, ``supervise_layers="last"``) are splatted into all cameras
of the sample and supervised by:

- features (``feature_sup``): ``teacher`` — cosine loss (weight 5) between rendered and teacher features
  after one shared PCA to ``pca_dim`` dimensions (the Gaussians are rendered in the reduced space, target
  maps reduced at 1/16 resolution then bilinearly upsampled, as GaussTR); ``resnet`` — cosine loss against
  each of the four (detached) ResNet stages through four conv adapters, summed; ``none``.
- depth (``depth_sup``, any combination): ``teacher`` — SILog + 0.2·L1 against the input depth map with
  pixels at or beyond ``max_depth`` set to 1e-3 (GaussTR); ``warp`` — photometric reprojection of t−1 and
  t+1 with the rendered depth (per-pixel minimum, auto-masking; the SSIM loss and the mean of
  ``photometric``); ``smooth`` — edge-aware smoothness of mean-normalised inverse depth; ``lidar`` — L1 or
  SILog against projected LiDAR returns.

The rendered depth is gsplat's accumulated ``Σ w·z`` throughout. Validation voxelizes the last layer and
scores Occ3D IoU (and zero-shot mIoU through a :class:`~occbench.stages.occ_eval.ZeroShotHead` when the
features are teacher-aligned and text embeddings exist). Evaluation reference points are seeded per sample
(``GaussianOccupancyNet``), so validation, test, ``occbench.evaluate`` and ``occbench.export`` give one
checkpoint one prediction per sample. ``docs/gaussian.md`` lists every component with its sources.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Literal, get_args

import lightning as L
import torch
import torch.nn.functional as F

from occbench.data.info import DatasetInfo
from occbench.errors import ConfigError
from occbench.gaussians import rasterize
from occbench.gaussians.rasterize import Backend
from occbench.gaussians.voxelize import BoxRule
from occbench.geometry.grid import GridSpec
from occbench.geometry.warping import inverse_warp
from occbench.losses.depth import downsample_depth, l1_loss, silog_loss
from occbench.losses.feature import cosine_feature_loss, pca_reduce
from occbench.losses.photometric import REDUCTIONS, SSIM_LOSSES, edge_aware_smoothness, reprojection_loss
from occbench.metrics import Occ3DMetrics
from occbench.models.feature_adapters import StageAdapters
from occbench.models.gaussian_transformer import (
    DecoderVariant,
    FeatureInput,
    GaussianDepth,
    GaussianOccupancyNet,
    Gaussians,
)
from occbench.stages.common import EvaluatedStage, build_optimizer, total_loss
from occbench.stages.occ_eval import (
    GAUSSTR_PROMPTS,
    ZeroShotHead,
    occ3d_scalars,
    occupancy_labels,
    voxelize_gaussians,
)
from occbench.utils.checkpoint import load_checkpoint
from occbench.utils.knobs import check_own_arguments

FeatureSup = Literal["teacher", "resnet", "none"]
FEATURE_SUPS = get_args(FeatureSup)
DepthSup = Literal["teacher", "warp", "smooth", "lidar"]
DEPTH_SUPS = get_args(DepthSup)
LidarLoss = Literal["l1", "silog"]
LIDAR_LOSSES = get_args(LidarLoss)
DEFAULT_LOSS_WEIGHTS = {"feature": 5.0, "depth": 1.0, "warp": 1.0, "smooth": 1e-3, "lidar": 1.0}
DEFAULT_PHOTOMETRIC = {"ssim": "thesis", "reduction": "supervised"}
DEFAULT_ZERO_SHOT = {"head": "gausstr", "prompt_classes": None, "denoise_threshold": 0.1, "logit_scale": 100.0}
BACKBONE_PREFIX = "model.backbone."


def farthest_corner(grid: GridSpec) -> float:
    """Distance (m) from the ego origin to the farthest corner of ``grid`` (56.8 m for Occ3D-nuScenes)."""
    corners = torch.cartesian_prod(*(torch.tensor([lo, hi], dtype=torch.float64)
                                     for lo, hi in zip(grid.origin, grid.upper, strict=True)))
    return float(corners.norm(dim=1).max())


def optimizer_steps_per_epoch(trainer: L.Trainer) -> int:
    """Optimiser steps of one epoch, so that the milestones of ``optim`` fall on their epochs.

    From Lightning's estimate over the run, which counts ``accumulate_grad_batches`` and loads the training
    dataloader: ``trainer.num_training_batches`` is still infinite when ``configure_optimizers`` runs.
    """
    steps = trainer.estimated_stepping_batches
    if not math.isfinite(steps):
        raise ValueError("the learning-rate milestones need a training dataloader of known length and "
                         "trainer.max_epochs")
    return max(1, int(steps) // max(int(trainer.max_epochs or 1), 1))


def check_effective_batch(trainer: L.Trainer, expected: int | None) -> None:
    """Raise a ``ConfigError`` unless devices × nodes × ``accumulate_grad_batches`` × ``data.batch_size`` is
    ``expected`` (``model.effective_batch``; ``None`` skips the check)."""
    if expected is None:
        return
    batch_size = int(getattr(trainer.datamodule, "batch_size", 1) or 1)
    accumulate = int(trainer.accumulate_grad_batches)
    effective = trainer.world_size * accumulate * batch_size
    if effective != int(expected):
        raise ConfigError(f"model.effective_batch={expected}: this run's effective batch is {effective} "
                          f"({trainer.world_size} device(s) × trainer.accumulate_grad_batches={accumulate} × "
                          f"data.batch_size={batch_size}); set scale.gauss.accumulate_grad_batches to match")


def read_checkpoint(path: Path, key: str, expected: str) -> tuple[Mapping | None, Mapping | None]:
    """``state_dict`` and ``hyper_parameters`` of the Lightning checkpoint that config ``key`` names (``None``
    where absent); an unreadable, unsafe or missing file raises a ``CheckpointError`` naming ``key``."""
    ckpt = load_checkpoint(path, key, expected)
    if not isinstance(ckpt, Mapping):
        return None, None
    state, hparams = ckpt.get("state_dict"), ckpt.get("hyper_parameters")
    return (state if isinstance(state, Mapping) else None), (hparams if isinstance(hparams, Mapping) else None)


def check_distilled_checkpoint(path: str | Path) -> None:
    """Raise a clear error unless ``path`` is a checkpoint holding this stage's ResNet backbone weights."""
    path = Path(path)
    state, _ = read_checkpoint(path, "model.distilled_ckpt",
                               "a gaussian_pretrain checkpoint trained with feature_input=resnet")
    if state is None or not any(k.startswith(BACKBONE_PREFIX) for k in state):
        raise ValueError(f"model.distilled_ckpt={path} holds no backbone weights (no '{BACKBONE_PREFIX}*' keys "
                         "in its state_dict); use the checkpoint of a gaussian_pretrain run with "
                         "feature_input=resnet")


class GaussianPretrainStage(EvaluatedStage):
    """LightningModule of the Gaussian pre-training stage.

    Args:
        info: the datamodule's :class:`DatasetInfo` (Occ3D-style: ``free_index`` set).
        feature_input: ``teacher`` | ``resnet`` | ``distilled``.
        backbone: ``{depth, weights, trainable, allow_moving_target}`` of the ResNet (``resnet`` / ``distilled``
            input). A trainable ResNet under ``feature_sup=resnet`` is refused unless ``allow_moving_target``:
            its own stages are the target, which then moves with the network (the thesis §4.2.1 freezes it).
        distilled_ckpt: checkpoint whose ``model.backbone.*`` weights initialise a ``distilled`` backbone.
        gaussians_per_view: queries per camera.
        embed_dim, num_layers, num_heads, num_points, ffn_dim: decoder sizes.
        feature_dim: Gaussian feature size; ``None`` = the teacher's dimension (required to equal it with
            ``feature_sup="teacher"``).
        teacher_dim: channels of ``teacher_feat``; ``None`` = the text-embedding dimension of ``info``.
        gaussian_depth: ``teacher`` | ``mlp``.
        max_depth: teacher depth clamp and far-pixel limit (51.2 m).
        depth_range: output range of the depth MLP (metres); an upper bound ``None`` is the distance to the
            farthest corner of the dataset's grid (:func:`farthest_corner`).
        scale_range, scale_base_px, scale_reference_width, max_scale_factor: Gaussian scales (see
            :class:`~occbench.models.gaussian_transformer.GaussianTransformer`).
        decoder_variant: ``occbench`` | ``gausstr`` (see ``GaussianTransformer``).
        feature_sup: ``teacher`` | ``resnet`` | ``none``.
        pca_dim: PCA size of teacher-feature supervision (128; capped at the teacher dimension).
        depth_sup: subset of ``teacher``, ``warp``, ``smooth``, ``lidar``.
        lidar_loss: ``l1`` | ``silog``.
        loss_weights: weights of ``feature``, ``depth`` (teacher), ``warp``, ``smooth`` and ``lidar``.
        photometric: ``ssim`` (``thesis`` 1 − SSIM | ``monodepth2`` (1 − SSIM)/2) and ``reduction``
            (``supervised`` | ``all``) of the warping loss (:func:`~occbench.losses.reprojection_loss`).
        zero_shot: ``head`` (``gausstr`` | ``per_class``), ``prompt_classes`` (the class of each text-embedding
            row; ``None``: GaussTR's 21 prompts for a 21-row bank, else one row per class), ``denoise_threshold``
            and ``logit_scale`` (see :class:`~occbench.stages.occ_eval.ZeroShotHead`).
        effective_batch: devices × accumulated batches × batch size this run must reach (``None``: any).
        supervise_layers: ``all`` (GaussTR) or ``last``.
        render_stride: render at ``1/render_stride`` of the input resolution (1 = GaussTR).
        render_backend: ``auto`` | ``torch`` | ``gsplat``.
        near_plane, far_plane: renderer culling (GaussTR: 0.1, 100).
        density_threshold: voxel density above which a voxel is occupied (4e-2).
        voxel_box_rule: voxels a Gaussian reaches in evaluation, ``center`` | ``gausstr`` (see
            :mod:`occbench.gaussians.voxelize`).
        log_images: log TensorBoard images on the first validation batch of every epoch.
        optim: see :func:`occbench.stages.common.build_optimizer`.
    """

    def __init__(self, info: DatasetInfo, feature_input: FeatureInput = "teacher", backbone: Mapping | None = None,
                 distilled_ckpt: str | None = None, gaussians_per_view: int = 300, embed_dim: int = 256,
                 num_layers: int = 3, num_heads: int = 8, num_points: int = 4, ffn_dim: int = 2048,
                 feature_dim: int | None = None, teacher_dim: int | None = None,
                 gaussian_depth: GaussianDepth = "teacher",
                 max_depth: float = 51.2, depth_range: Sequence[float | None] = (0.5, None),
                 scale_range: Sequence[float] = (1.0, 16.0), scale_base_px: float = 7.5,
                 scale_reference_width: float = 1600.0, max_scale_factor: float = 1.0,
                 decoder_variant: DecoderVariant = "occbench",
                 feature_sup: FeatureSup = "teacher", pca_dim: int = 128,
                 depth_sup: Sequence[DepthSup] = ("teacher",),
                 lidar_loss: LidarLoss = "l1",
                 loss_weights: Mapping[str, float] | None = None, photometric: Mapping | None = None,
                 zero_shot: Mapping | None = None, supervise_layers: Literal["all", "last"] = "all",
                 render_stride: int = 1,
                 render_backend: Backend = "auto", near_plane: float = 0.1, far_plane: float = 100.0,
                 density_threshold: float = 4e-2, voxel_box_rule: BoxRule = "center",
                 log_images: bool = True, optim: Mapping | None = None,
                 effective_batch: int | None = None) -> None:
        check_own_arguments(GaussianPretrainStage, locals())
        super().__init__()
        self.save_hyperparameters(ignore=["info"])
        self.info = info
        if gaussians_per_view < 1:
            raise ValueError(f"model.gaussians_per_view={gaussians_per_view}: at least one Gaussian per view is needed")
        depth_sup = tuple(depth_sup)
        backbone = dict(backbone or {})
        trainable = bool(backbone.get("trainable", feature_input != "distilled"))
        self._check_options(info, feature_input, feature_sup, depth_sup, gaussian_depth, render_stride)
        self._check_moving_target(feature_input, feature_sup, trainable,
                                  bool(backbone.get("allow_moving_target", False)))
        self.photometric = {**DEFAULT_PHOTOMETRIC, **dict(photometric or {})}
        if self.photometric["ssim"] not in SSIM_LOSSES or self.photometric["reduction"] not in REDUCTIONS:
            raise ValueError(f"model.photometric must set ssim in {SSIM_LOSSES} and reduction in {REDUCTIONS}, "
                             f"got {self.photometric}")
        depth_range = (float(depth_range[0]),
                       farthest_corner(info.grid) if depth_range[1] is None else float(depth_range[1]))
        self.hparams["depth_range"] = list(depth_range)  # resolved, so the checkpoint rebuilds this network
        if teacher_dim is None and info.text_embeddings is not None:
            teacher_dim = int(info.text_embeddings.shape[1])
        needs_teacher_dim = feature_input == "teacher" or feature_sup == "teacher"
        if needs_teacher_dim and teacher_dim is None:
            raise ValueError("the teacher feature dimension is unknown: set model.teacher_dim (the dataset "
                             "provides no text embeddings to infer it from)")
        if feature_dim is None:
            if teacher_dim is None:
                raise ValueError("model.feature_dim=null means 'the teacher dimension', which is unknown here; "
                                 "set model.feature_dim (64 for ResNet supervision)")
            feature_dim = teacher_dim
        if feature_sup == "teacher" and feature_dim != teacher_dim:
            raise ValueError(f"feature_sup=teacher renders Gaussian features against {teacher_dim}-d teacher "
                             f"features, but model.feature_dim={feature_dim}")
        self.feature_dim, self.teacher_dim = int(feature_dim), teacher_dim
        self.feature_input, self.feature_sup, self.depth_sup = feature_input, feature_sup, depth_sup
        self.loss_weights = {**DEFAULT_LOSS_WEIGHTS, **dict(loss_weights or {})}

        if feature_input == "distilled":
            if distilled_ckpt is None:
                raise ValueError("feature_input=distilled needs model.distilled_ckpt (a checkpoint of a "
                                 "gaussian_pretrain run with feature_input=resnet)")
            check_distilled_checkpoint(distilled_ckpt)
        self.model = GaussianOccupancyNet(
            feature_input, teacher_dim, backbone_depth=int(backbone.get("depth", 50)),
            backbone_weights=None if feature_input == "distilled" else backbone.get("weights"),
            backbone_trainable=trainable,
            embed_dim=embed_dim, queries_per_view=gaussians_per_view, num_layers=num_layers, num_heads=num_heads,
            num_points=num_points, ffn_dim=ffn_dim, feature_dim=self.feature_dim, gaussian_depth=gaussian_depth,
            max_depth=max_depth, depth_range=depth_range, scale_range=tuple(scale_range),
            scale_base_px=scale_base_px, scale_reference_width=scale_reference_width,
            max_scale_factor=max_scale_factor, decoder_variant=decoder_variant)
        if feature_input == "distilled":
            self.model.backbone.load_weights(distilled_ckpt, prefix=BACKBONE_PREFIX)
        self.adapters = (StageAdapters(self.feature_dim, list(self.model.backbone.out_channels))
                         if feature_sup == "resnet" else None)
        text = info.text_embeddings
        self.zero_shot = feature_sup == "teacher" and text is not None and text.shape[1] == self.feature_dim
        self.zero_shot_head = self._zero_shot_head(info, zero_shot) if self.zero_shot else None
        self.metrics = torch.nn.ModuleDict({s: Occ3DMetrics(info.num_classes, info.free_index)
                                            for s in ("val", "test")})

    @staticmethod
    def _check_moving_target(feature_input: str, feature_sup: str, trainable: bool, allowed: bool) -> None:
        if feature_sup == "resnet" and feature_input in ("resnet", "distilled") and trainable and not allowed:
            raise ValueError(
                "model.backbone.trainable=true with model.feature_sup=resnet trains the ResNet against its own "
                "stages, a target that moves with the network (the thesis §4.2.1 freezes it): set "
                "model.backbone.trainable=false, or model.backbone.allow_moving_target=true if this is meant")

    @staticmethod
    def _zero_shot_head(info: DatasetInfo, options: Mapping | None) -> ZeroShotHead:
        """The zero-shot head of ``model.zero_shot`` over the dataset's text embeddings ``[P, D]``."""
        options = {**DEFAULT_ZERO_SHOT, **dict(options or {})}
        unknown = sorted(set(options) - set(DEFAULT_ZERO_SHOT))
        if unknown:
            raise ValueError(f"model.zero_shot: unknown keys {unknown}; expected {sorted(DEFAULT_ZERO_SHOT)}")
        text, prompt_classes = info.text_embeddings, options["prompt_classes"]
        if prompt_classes is None:
            if text.shape[0] == len(GAUSSTR_PROMPTS):
                prompt_classes = [cls for _, cls in GAUSSTR_PROMPTS]
            elif text.shape[0] == info.num_classes:
                prompt_classes = list(info.class_names)
            else:
                raise ValueError(f"model.zero_shot.prompt_classes=null: {text.shape[0]} text embeddings are "
                                 f"neither GaussTR's {len(GAUSSTR_PROMPTS)} prompts nor one per class "
                                 f"({info.num_classes}); list the class of every embedding")
        return ZeroShotHead(text, list(prompt_classes), info.class_names, info.free_index, options["head"],
                            options["denoise_threshold"], options["logit_scale"])

    @staticmethod
    def _check_options(info: DatasetInfo, feature_input: str, feature_sup: str, depth_sup: tuple[str, ...],
                       gaussian_depth: str, render_stride: int) -> None:
        if len(set(depth_sup)) != len(depth_sup):
            raise ValueError(f"model.depth_sup must list distinct entries of {DEPTH_SUPS}, got {list(depth_sup)}")
        if int(render_stride) < 1:
            raise ValueError(f"model.render_stride must be >= 1, got {render_stride}")
        if feature_sup == "resnet" and feature_input == "teacher":
            raise ValueError("feature_sup=resnet supervises with the ResNet's own stages: it needs "
                             "feature_input=resnet or distilled")
        if info.free_index is None:
            raise ValueError(f"dataset {info.name!r} has no free class: Gaussian stages evaluate the Occ3D protocol")
        needed = set()
        if feature_input == "teacher" or feature_sup == "teacher":
            needed.add("teacher_feat")
        if gaussian_depth == "teacher" or "teacher" in depth_sup:
            needed.add("depth")
        if "warp" in depth_sup:
            needed |= {"img_prev", "img_next", "prev_from_cur", "next_from_cur"}
        if "lidar" in depth_sup:
            needed.add("lidar_depth")
        missing = sorted(needed - set(info.keys)) if info.keys else []
        if missing:
            raise ValueError(f"dataset {info.name!r} does not provide {missing}, which this configuration "
                             f"(feature_input={feature_input}, feature_sup={feature_sup}, depth_sup={list(depth_sup)}, "
                             f"gaussian_depth={gaussian_depth}) needs")

    # ------------------------------------------------------------------ forward / rendering

    def forward(self, batch: dict) -> tuple[list[Gaussians], list[torch.Tensor] | None]:
        """Per-layer Gaussians and the ResNet stages (``None`` for teacher input); see the model."""
        return self.model(batch)

    def predict_gaussians(self, batch: dict) -> Gaussians:
        """The last decoder layer's Gaussians (the ones used at test time)."""
        return self.model(batch)[0][-1]

    def render_size(self) -> tuple[int, int]:
        height, width = self.info.image_size
        s = int(self.hparams.render_stride)
        if height % s or width % s:
            raise ValueError(f"image size {(height, width)} is not divisible by model.render_stride={s}")
        return height // s, width // s

    def render_K(self, K: torch.Tensor) -> torch.Tensor:
        """Intrinsics at the render resolution (pixel centres at +0.5 scale exactly)."""
        scale = K.new_tensor([1.0, 1.0, 1.0])
        scale[:2] = 1.0 / int(self.hparams.render_stride)
        return K * scale[:, None]

    def render(self, gaussians: Gaussians, colors: torch.Tensor, batch: dict) -> tuple[torch.Tensor, torch.Tensor]:
        """Splat every sample's Gaussians into its cameras.

        Args:
            gaussians: ``B`` samples of ``N`` Gaussians.
            colors: ``[B, N, D]`` values to render.
            batch: provides ``K`` and ``cam_from_ego`` ``[B, V, ...]``.

        Returns:
            ``colors`` ``[B, V, D, h, w]`` and accumulated depth ``[B, V, h, w]`` at the render resolution.
        """
        height, width = self.render_size()
        Ks = self.render_K(batch["K"])
        out_colors, out_depth = [], []
        for b in range(colors.shape[0]):
            rendered, depth, _ = rasterize(
                gaussians.means[b], gaussians.quats[b], gaussians.scales[b], gaussians.opacities[b], colors[b],
                batch["cam_from_ego"][b].to(colors.dtype), Ks[b].to(colors.dtype), width, height,
                near_plane=self.hparams.near_plane, far_plane=self.hparams.far_plane,
                backend=self.hparams.render_backend)
            out_colors.append(rendered.permute(0, 3, 1, 2))
            out_depth.append(depth)
        return torch.stack(out_colors), torch.stack(out_depth)

    # ------------------------------------------------------------------ losses

    def _targets(self, batch: dict) -> dict[str, torch.Tensor]:
        """Supervision targets at the render resolution, views flattened: ``[B·V, ...]``."""
        s = int(self.hparams.render_stride)
        flat = {}
        for key in ("img", "img_prev", "img_next"):
            if key in batch:
                img = batch[key].flatten(0, 1)
                flat[key] = F.avg_pool2d(img, s) if s > 1 else img
        if "teacher" in self.depth_sup:
            depth = downsample_depth(batch["depth"].flatten(0, 1), s)
            # GaussTR: far (and sky) pixels stay supervised, towards ~0 accumulated depth.
            flat["teacher_depth"] = torch.where(depth >= self.hparams.max_depth, torch.full_like(depth, 1e-3), depth)
        if "lidar" in self.depth_sup:
            flat["lidar_depth"] = downsample_depth(batch["lidar_depth"].flatten(0, 1), s)
        return flat

    def _feature_colors(self, gaussians: Gaussians, batch: dict) -> tuple[torch.Tensor, torch.Tensor | None]:
        """What to render as colours and, for teacher supervision, the PCA-reduced target maps.

        Returns:
            ``colors`` ``[B, N, D']`` and target ``[B·V, D', h16, w16]`` or ``None``.
        """
        if self.feature_sup != "teacher":
            return gaussians.features, None
        teacher = batch["teacher_feat"].to(gaussians.features.dtype)  # [B,V,C,h,w]
        target = teacher.flatten(0, 1).permute(0, 2, 3, 1)  # [BV,h,w,C]
        q = min(int(self.hparams.pca_dim), target.shape[-1], target[..., 0].numel())
        colors, target_q = pca_reduce(gaussians.features, target, q=q)
        return colors, target_q.permute(0, 3, 1, 2)

    def layer_losses(self, gaussians: Gaussians, batch: dict, targets: dict[str, torch.Tensor],
                     stages: list[torch.Tensor] | None) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        """Weighted loss terms of one layer's Gaussians and what was rendered (for images).

        Returns:
            ``({term: weighted scalar}, {"features": [B·V,D',h,w], "depth": [B·V,h,w], ...})``.
        """
        w = self.loss_weights
        colors, teacher_q = self._feature_colors(gaussians, batch)
        rendered, depth = self.render(gaussians, colors, batch)
        rendered, depth = rendered.flatten(0, 1), depth.flatten(0, 1)
        outputs = {"features": rendered, "depth": depth}
        terms: dict[str, torch.Tensor] = {}
        if self.feature_sup == "teacher":
            target = F.interpolate(teacher_q, size=rendered.shape[-2:], mode="bilinear", align_corners=False)
            outputs["feature_target"] = target
            terms["feature"] = w["feature"] * cosine_feature_loss(rendered, target)
        elif self.feature_sup == "resnet":
            stage_targets = [t.detach() for t in stages]
            adapted = self.adapters(rendered, [tuple(t.shape[-2:]) for t in stage_targets])
            outputs["feature_target"] = stage_targets[0]
            terms["feature"] = w["feature"] * sum(cosine_feature_loss(a, t)
                                                  for a, t in zip(adapted, stage_targets, strict=True))
        if "teacher" in self.depth_sup:
            target = targets["teacher_depth"]
            valid = target > 0
            terms["depth"] = w["depth"] * (silog_loss(depth, target, valid) + 0.2 * l1_loss(depth, target, valid))
        if "lidar" in self.depth_sup:
            target = targets["lidar_depth"]
            valid = target > 0
            fn = l1_loss if self.hparams.lidar_loss == "l1" else silog_loss
            terms["lidar"] = w["lidar"] * fn(depth, target, valid)
        if "warp" in self.depth_sup:
            K = self.render_K(batch["K"]).flatten(0, 1).to(depth.dtype)
            warped, valid = [], []
            for key, pose in (("img_prev", "prev_from_cur"), ("img_next", "next_from_cur")):
                img, ok = inverse_warp(targets[key], depth.clamp(min=1e-3), K, batch[pose].flatten(0, 1))
                warped.append(img)
                valid.append(ok)
            loss, mask = reprojection_loss(targets["img"], warped, [targets["img_prev"], targets["img_next"]],
                                           valid, automask=True, ssim=self.photometric["ssim"],
                                           reduction=self.photometric["reduction"])
            terms["warp"] = w["warp"] * loss
            outputs.update(warped=warped[0], automask=mask)
        if "smooth" in self.depth_sup:
            terms["smooth"] = w["smooth"] * edge_aware_smoothness(depth[:, None], targets["img"])
        return terms, outputs

    def training_step(self, batch: dict, batch_idx: int) -> torch.Tensor | None:
        layers, stages = self(batch)
        targets = self._targets(batch)
        supervised = layers if self.hparams.supervise_layers == "all" else layers[-1:]
        named = {}
        for i, gaussians in enumerate(supervised):
            terms, _ = self.layer_losses(gaussians, batch, targets, stages)
            for name, value in terms.items():
                named[f"{name}/{i}" if len(supervised) > 1 else name] = value
        if not named:
            raise ValueError("no loss term is active: set model.feature_sup or model.depth_sup")
        total = total_loss(self, named, batch, batch_idx)
        if total is None:
            return None
        batch_size = batch["img"].shape[0]
        self.log_dict({f"train/{k}": v.detach() for k, v in named.items()}, batch_size=batch_size)
        self.log("train/loss", total.detach(), prog_bar=True, batch_size=batch_size)
        return total

    # ------------------------------------------------------------------ evaluation

    def predict_labels(self, gaussians: Gaussians) -> tuple[torch.Tensor, torch.Tensor]:
        """Occ3D labels ``[B, X, Y, Z]`` (zero-shot classes or binary) and the density ``[B, X, Y, Z]``."""
        threshold, free = self.hparams.density_threshold, self.info.free_index
        if not self.zero_shot:
            density, _ = voxelize_gaussians(gaussians, gaussians.opacities[..., None], self.info.grid,
                                            self.hparams.voxel_box_rule)
            return occupancy_labels(density, threshold, free), density
        head = self.zero_shot_head
        density, voxel_values = voxelize_gaussians(gaussians, head.gaussian_values(gaussians.features),
                                                   self.info.grid, self.hparams.voxel_box_rule)
        return occupancy_labels(density, threshold, free, head.class_scores(voxel_values),
                                head.free_competes), density

    @torch.no_grad()
    def predict_voxels(self, batch: dict) -> torch.Tensor:
        """Occ3D labels ``[B, X, Y, Z]`` of the last decoder layer (what ``occbench.export`` writes)."""
        layers, _ = self(batch)
        return self.predict_labels(layers[-1])[0]

    def _eval_step(self, batch: dict, batch_idx: int, split: str) -> None:
        layers, stages = self(batch)
        labels, _ = self.predict_labels(layers[-1])
        self.metrics[split].update(labels, batch["voxel_label"], batch["camera_mask"].bool())
        if split == "val" and batch_idx == 0 and self.hparams.log_images:
            self._log_images(layers[-1], batch, labels, stages)

    def _eval_epoch_end(self, split: str) -> None:
        values = self.metrics[split].compute()
        self.log_dict(occ3d_scalars(values, split, self.info.class_names, self.info.free_index, self.zero_shot))
        self.metrics[split].reset()

    def _tensorboard(self):
        from lightning.pytorch.loggers import TensorBoardLogger

        for logger in self.loggers:
            if isinstance(logger, TensorBoardLogger):
                return logger.experiment
        return None

    def _log_images(self, gaussians: Gaussians, batch: dict, labels: torch.Tensor,
                    stages: list[torch.Tensor] | None) -> None:
        """Rendered depth / features / warp / BEV of the first sample's first camera (TensorBoard only)."""
        writer = self._tensorboard()
        if writer is None:
            return
        from occbench.data.classes import get_table
        from occbench.viz.gaussians import bev_occupancy, features_to_rgb, side_by_side
        from occbench.viz.images import colorize_depth

        first = gaussians.select(0)
        sample = {k: v[:1] for k, v in batch.items() if isinstance(v, torch.Tensor)}
        _, outputs = self.layer_losses(first, sample, self._targets(sample),
                                       None if stages is None else [s[:sample["img"].shape[1]] for s in stages])
        step, max_depth = self.global_step, float(self.hparams.max_depth)
        depth_panels = [colorize_depth(outputs["depth"][0], max_depth)]
        for key in ("depth", "lidar_depth"):
            if key in sample:
                target = downsample_depth(sample[key][0, :1], int(self.hparams.render_stride))[0]
                depth_panels.append(colorize_depth(target, max_depth))
        writer.add_image("val/depth_render_vs_targets", side_by_side(*depth_panels), step)
        rendered = outputs["features"][0].permute(1, 2, 0)
        target = outputs.get("feature_target")
        maps = [rendered] if target is None or target.shape[1] != rendered.shape[-1] else \
            [rendered, target[0].permute(1, 2, 0)]
        writer.add_image("val/features_render_vs_target", side_by_side(*features_to_rgb(*maps)), step)
        if "warped" in outputs:
            mask = outputs["automask"][0].float().expand(3, -1, -1)
            target_img = self._targets(sample)["img"][0]
            writer.add_image("val/warp_target_warped_automask",
                             side_by_side(target_img, outputs["warped"][0], mask), step)
        try:
            colors = get_table(self.info.name).colors
        except KeyError:
            colors = get_table("occ3d_nuscenes").colors
        free = self.info.free_index
        writer.add_image("val/bev_pred_vs_gt", side_by_side(bev_occupancy(labels[0], free, colors),
                                                            bev_occupancy(batch["voxel_label"][0], free, colors)),
                         step)

    def on_fit_start(self) -> None:
        check_effective_batch(self.trainer, self.hparams.effective_batch)

    def configure_optimizers(self):
        return build_optimizer(self.parameters(), self.hparams.optim, optimizer_steps_per_epoch(self.trainer))
