"""Occ3D evaluation of Gaussians shared by the pre-training and semantic-tuning stages.

GaussTR's protocol (the thesis §4.1; ``docs/gaussian.md``): aggregate Gaussians into voxels, call a voxel
occupied where its density exceeds a threshold (4e-2), give occupied voxels a class, and score with the
Occ3D metric inside the camera mask. Classes come from zero-shot probabilities (:class:`ZeroShotHead`:
softmax of Gaussian features · text embeddings, aggregated like any feature) when the features are
teacher-aligned, or from a semantic head after tuning; otherwise only binary IoU is meaningful.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from occbench.gaussians import voxelize
from occbench.gaussians.voxelize import BOX_RULES
from occbench.geometry.grid import GridSpec
from occbench.models.gaussian_transformer import Gaussians


def check_box_rule(box_rule: str) -> str:
    """``box_rule`` if it is a voxelizer box rule, else a ``ValueError`` naming ``model.voxel_box_rule``."""
    if box_rule not in BOX_RULES:
        raise ValueError(f"model.voxel_box_rule={box_rule!r}: expected one of {', '.join(BOX_RULES)}")
    return box_rule


def voxelize_gaussians(gaussians: Gaussians, features: torch.Tensor, grid: GridSpec,
                       box_rule: str = "center") -> tuple[torch.Tensor, torch.Tensor]:
    """Aggregate each sample's Gaussians into ``grid``.

    Args:
        gaussians: ``B`` samples of ``N`` Gaussians.
        features: ``[B, N, F]`` per-Gaussian values to aggregate (features or class probabilities).
        grid: the voxel grid.
        box_rule: which voxels a Gaussian reaches, ``center`` or ``gausstr`` (:mod:`occbench.gaussians.voxelize`).

    Returns:
        ``density`` ``[B, X, Y, Z]`` and opacity-weighted mean ``features`` ``[B, X, Y, Z, F]``.
    """
    batch, num = gaussians.means.shape[:2]
    if features.dim() != 3 or features.shape[:2] != (batch, num):
        raise ValueError(f"features must be [B={batch}, N={num}, F], got {tuple(features.shape)}")
    covariances = gaussians.covariances()
    densities, feats = [], []
    for b in range(batch):
        density, feat = voxelize(gaussians.means[b], covariances[b], gaussians.opacities[b], features[b], grid,
                                 box_rule=box_rule)
        densities.append(density)
        feats.append(feat)
    return torch.stack(densities), torch.stack(feats)


def zero_shot_probabilities(features: torch.Tensor, text_embeddings: torch.Tensor,
                            free_index: int | None) -> torch.Tensor:
    """Class probabilities of features by dot product with class text embeddings (GaussTR's zero-shot head).

    Args:
        features: ``[..., D]``.
        text_embeddings: ``[C, D]``.
        free_index: a class that is decided by density, never by semantics (probability 0), or ``None``.

    Returns:
        ``[..., C]`` softmax probabilities.
    """
    if text_embeddings.dim() != 2 or features.shape[-1] != text_embeddings.shape[1]:
        raise ValueError(f"expected features [...,D] and text_embeddings [C,D], got {tuple(features.shape)}, "
                         f"{tuple(text_embeddings.shape)}")
    logits = features @ text_embeddings.to(features.dtype).T
    if free_index is not None:
        logits[..., free_index] = float("-inf")
    return logits.softmax(dim=-1)


# GaussTR's 21 CLIP prompts in the order of its text-embedding file and the Occ3D-nuScenes class each one
# scores (``hustvl/GaussTR`` 9ddd19d, ``gausstr/models/utils.py`` L204–221 ``OCC3D_CATEGORIES``, mapped to
# labels by ``gausstr_head.py`` L169); "sky" scores free. No prompt names ``others`` or ``other_flat``.
GAUSSTR_PROMPTS = (
    ("barrier", "barrier"), ("bicycle", "bicycle"), ("bus", "bus"), ("car", "car"),
    ("construction vehicle", "construction_vehicle"), ("motorcycle", "motorcycle"), ("person", "pedestrian"),
    ("cone", "traffic_cone"), ("trailer", "trailer"), ("truck", "truck"), ("road", "driveable_surface"),
    ("sidewalk", "sidewalk"), ("terrain", "terrain"), ("grass", "terrain"), ("building", "manmade"),
    ("wall", "manmade"), ("fence", "manmade"), ("pole", "manmade"), ("sign", "manmade"),
    ("vegetation", "vegetation"), ("sky", "free"),
)
ZERO_SHOT_HEADS = ("gausstr", "per_class")


def prompt_denoising(probs: torch.Tensor, threshold: float, logit_scale: float = 100.0) -> torch.Tensor:
    """GaussTR's prompt denoising (``gausstr_head.py`` L53–60) of aggregated voxel probabilities.

    Args:
        probs: ``[B, ..., P]`` per-voxel prompt probabilities of ``B`` samples.
        threshold: a prompt whose ``softmax(logit_scale · probs)`` never reaches it in a sample's volume is
            zeroed in that sample (GaussTR: 0.1; 0 keeps every prompt).
        logit_scale: GaussTR's 100.

    Returns:
        ``softmax(probs)`` over ``P`` (GaussTR normalises the aggregated probabilities again) with the
        denoised prompts set to 0.
    """
    normalised = probs.softmax(-1)
    if threshold <= 0:
        return normalised
    peak = (probs * logit_scale).softmax(-1).flatten(1, -2).amax(1)  # [B, P]
    keep = (peak >= threshold).to(normalised.dtype)
    return normalised * keep.reshape(probs.shape[0], *([1] * (probs.dim() - 2)), probs.shape[-1])


def merge_prompts(probs: torch.Tensor, prompt_classes: torch.Tensor, num_classes: int) -> torch.Tensor:
    """Class scores ``[..., C]``: the maximum over each class's prompts of ``probs`` ``[..., P]`` (GaussTR's
    ``merge_probs``, ``gausstr_head.py`` L63–72); ``-inf`` for a class no prompt names.

    Args:
        prompt_classes: ``[P]`` int64 class of every prompt.
    """
    if prompt_classes.shape != probs.shape[-1:]:
        raise ValueError(f"prompt_classes must be [{probs.shape[-1]}], got {tuple(prompt_classes.shape)}")
    scores = probs.new_full((*probs.shape[:-1], num_classes), float("-inf"))
    return scores.scatter_reduce(-1, prompt_classes.expand_as(probs), probs, reduce="amax", include_self=True)


class ZeroShotHead(nn.Module):
    """Zero-shot classes of voxelized Gaussians from text embeddings (no parameters).

    - ``gausstr`` (``GaussTRHead.forward(mode="predict")``, ``gausstr_head.py`` L155–171): every Gaussian
      carries ``softmax(feature · prompt embeddings)`` over the ``P`` prompts; the voxel averages are
      normalised again and denoised (:func:`prompt_denoising`), synonym prompts merge by max into their class
      (:func:`merge_prompts`), and a voxel whose best prompt scores free (GaussTR's "sky") is free even where
      its density says occupied.
    - ``per_class`` (one embedding per class): softmax over the classes with the free logit at ``-inf``; the
      aggregated probabilities rank the occupied classes and density alone decides free.

    Args:
        text_embeddings: ``[P, D]``.
        prompt_classes: ``P`` class names, the class of each embedding row (``per_class``: the class names in
            order).
        class_names: the dataset's ``C`` class names.
        free_index: the free class.
        head: ``gausstr`` | ``per_class``.
        denoise_threshold, logit_scale: of :func:`prompt_denoising` (``gausstr`` only).
    """

    def __init__(self, text_embeddings: torch.Tensor, prompt_classes: Sequence[str], class_names: Sequence[str],
                 free_index: int, head: str = "gausstr", denoise_threshold: float = 0.1,
                 logit_scale: float = 100.0) -> None:
        super().__init__()
        if head not in ZERO_SHOT_HEADS:
            raise ValueError(f"model.zero_shot.head must be one of {ZERO_SHOT_HEADS}, got {head!r}")
        class_names = list(class_names)
        unknown = sorted(set(prompt_classes) - set(class_names))
        if unknown:
            raise ValueError(f"model.zero_shot.prompt_classes names unknown classes {unknown}; "
                             f"the dataset's are {class_names}")
        if len(prompt_classes) != text_embeddings.shape[0]:
            raise ValueError(f"model.zero_shot.prompt_classes has {len(prompt_classes)} entries for "
                             f"{text_embeddings.shape[0]} text embeddings")
        if head == "per_class" and list(prompt_classes) != class_names:
            raise ValueError("model.zero_shot.head=per_class needs one text embedding per class, in class order")
        self.head, self.free_index, self.num_classes = head, int(free_index), len(class_names)
        self.denoise_threshold, self.logit_scale = float(denoise_threshold), float(logit_scale)
        self.register_buffer("text_embeddings", text_embeddings.float().clone(), persistent=False)
        self.register_buffer("prompt_classes", torch.tensor([class_names.index(c) for c in prompt_classes]),
                             persistent=False)

    @property
    def free_competes(self) -> bool:
        """Whether the free class can win the argmax of :meth:`class_scores` (GaussTR's sky)."""
        return self.head == "gausstr"

    def gaussian_values(self, features: torch.Tensor) -> torch.Tensor:
        """``features`` ``[..., D]`` → what each Gaussian carries into voxelization ``[..., P]``."""
        if self.head == "per_class":
            return zero_shot_probabilities(features, self.text_embeddings, self.free_index)
        return (features @ self.text_embeddings.to(features.dtype).T).softmax(-1)

    def class_scores(self, voxel_values: torch.Tensor) -> torch.Tensor:
        """Aggregated ``[B, X, Y, Z, P]`` → class scores ``[B, X, Y, Z, C]``."""
        if self.head == "per_class":
            return voxel_values
        probs = prompt_denoising(voxel_values, self.denoise_threshold, self.logit_scale)
        return merge_prompts(probs, self.prompt_classes, self.num_classes)


def occupancy_labels(density: torch.Tensor, threshold: float, free_index: int,
                     class_scores: torch.Tensor | None = None, free_competes: bool = False) -> torch.Tensor:
    """Voxel labels: ``free_index`` where ``density <= threshold``, else the best class.

    Args:
        density: ``[..., X, Y, Z]``.
        threshold: density above which a voxel is occupied (GaussTR: 4e-2).
        free_index: label of unoccupied voxels.
        class_scores: ``[..., X, Y, Z, C]`` scores whose argmax labels occupied voxels; ``None`` labels every
            occupied voxel with the first non-free class (binary occupancy only).
        free_competes: let the free class win the argmax (GaussTR's sky prompt); otherwise only non-free
            classes compete.

    Returns:
        ``[..., X, Y, Z]`` int64.
    """
    if class_scores is not None and class_scores.shape[:-1] != density.shape:
        raise ValueError(f"class_scores must be {tuple(density.shape)} + [C], got {tuple(class_scores.shape)}")
    occupied = density > threshold
    if class_scores is None:
        semantic = torch.full_like(density, 1 if free_index == 0 else 0, dtype=torch.long)
    else:
        scores = class_scores
        if not free_competes:
            scores = class_scores.clone()
            scores[..., free_index] = float("-inf")
        semantic = scores.argmax(dim=-1)
    return torch.where(occupied, semantic, torch.full_like(semantic, free_index))


def occ3d_scalars(values: dict, split: str, class_names: list[str], free_index: int,
                  semantic: bool) -> dict[str, torch.Tensor]:
    """What an Occ3D stage logs from ``Occ3DMetrics.compute()``: ``<split>/iou`` and, when the
    predictions carry semantics, ``<split>/miou`` and ``<split>/class/<name>`` for every non-free class."""
    scalars = {f"{split}/iou": values["iou"]}
    if semantic:
        scalars[f"{split}/miou"] = values["miou"]
        scalars.update({f"{split}/class/{name}": values["iou_per_class"][i]
                        for i, name in enumerate(class_names) if i != free_index})
    return scalars
