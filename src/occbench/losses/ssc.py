"""Semantic scene completion losses: weighted cross-entropy and MonoScene's scene-class affinity losses.

The affinity losses follow MonoScene (``monoscene/loss/ssc_loss.py``): statistics are pooled over every
supervised voxel of the batch, and each precision / recall / specificity term enters as a binary
cross-entropy against 1 (``-log x``, clamped at 100 as ``F.binary_cross_entropy`` does).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def class_weights(frequencies: torch.Tensor) -> torch.Tensor:
    """MonoScene's class weights ``1 / ln(f + 0.001)``.

    Args:
        frequencies: ``[C]`` voxel counts per class (raw counts, not fractions: below 1 the log is
            not positive and the weight would be negative or infinite).

    Returns:
        ``[C]`` float weights.
    """
    if frequencies.dim() != 1:
        raise ValueError(f"frequencies must be [C], got {tuple(frequencies.shape)}")
    freq = frequencies.double()
    if bool((freq < 1).any()):
        raise ValueError(f"frequencies must be voxel counts >= 1 for 1/ln(f+0.001) to be positive, "
                         f"got min {freq.min().item()}")
    return (1.0 / torch.log(freq + 0.001)).float()


def _check(logits: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None) -> None:
    if logits.dim() != 5 or target.shape != logits.shape[:1] + logits.shape[2:]:
        raise ValueError(f"expected logits [B,C,X,Y,Z] and target [B,X,Y,Z], got {tuple(logits.shape)}, "
                         f"{tuple(target.shape)}")
    if mask is not None and mask.shape != target.shape:
        raise ValueError(f"mask must match target {tuple(target.shape)}, got {tuple(mask.shape)}")


def _supervised(target: torch.Tensor, ignore_index: int, mask: torch.Tensor | None) -> torch.Tensor:
    valid = target != ignore_index
    return valid & mask.bool() if mask is not None else valid


def _bce_one(x: torch.Tensor) -> torch.Tensor:
    # Ratios of sums can exceed 1 by a rounding error, which F.binary_cross_entropy rejects.
    x = x.clamp(0.0, 1.0)
    return F.binary_cross_entropy(x, torch.ones_like(x), reduction="none")


def ssc_ce_loss(logits: torch.Tensor, target: torch.Tensor, weight: torch.Tensor | None = None,
                ignore_index: int = 255, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Class-weighted cross-entropy over supervised voxels (PyTorch's weighted mean).

    Args:
        logits: ``[B, C, X, Y, Z]``.
        target: ``[B, X, Y, Z]`` int64 labels; ``ignore_index`` is skipped.
        weight: ``[C]`` class weights or ``None``.
        mask: optional ``[B, X, Y, Z]`` bool, voxels to supervise (False acts like ``ignore_index``).

    Returns:
        Scalar; 0 (still attached to ``logits``) when no voxel is supervised.
    """
    _check(logits, target, mask)
    if weight is not None and weight.shape != (logits.shape[1],):
        raise ValueError(f"weight must be [C={logits.shape[1]}], got {tuple(weight.shape)}")
    valid = _supervised(target, ignore_index, mask)
    if not bool(valid.any()):
        return logits.sum() * 0.0
    target = torch.where(valid, target, torch.full_like(target, ignore_index)).long()
    weight = weight.to(logits) if weight is not None else None
    return F.cross_entropy(logits, target, weight=weight, ignore_index=ignore_index)


def geo_scal_loss(logits: torch.Tensor, target: torch.Tensor, empty_index: int = 0, ignore_index: int = 255,
                  mask: torch.Tensor | None = None) -> torch.Tensor:
    """MonoScene's geometric scene-class affinity loss (binary occupied vs empty).

    With ``p = softmax(logits)``, ``q = 1 - p_empty`` and ``y = [label != empty]`` over supervised voxels:
    ``P = Σ y q / Σ q``, ``R = Σ y q / Σ y``, ``S = Σ (1-y) p_empty / Σ (1-y)`` and the loss is
    ``BCE(P, 1) + BCE(R, 1) + BCE(S, 1)``. Unlike MonoScene (which returns NaN there), a term whose
    denominator is 0 is left out.

    Args:
        logits: ``[B, C, X, Y, Z]``.
        target: ``[B, X, Y, Z]`` int64.
        mask: optional ``[B, X, Y, Z]`` bool of voxels to supervise.

    Returns:
        Scalar.
    """
    _check(logits, target, mask)
    valid = _supervised(target, ignore_index, mask)
    empty = F.softmax(logits, dim=1)[:, empty_index][valid]
    occupied = 1.0 - empty
    y = (target[valid] != empty_index).to(logits.dtype)
    inter = (y * occupied).sum()
    sum_q, sum_y, sum_n = occupied.sum(), y.sum(), (1 - y).sum()
    tiny = torch.finfo(logits.dtype).tiny
    loss = (torch.where(sum_q > 0, _bce_one(inter / sum_q.clamp(min=tiny)), 0.0)
            + torch.where(sum_y > 0, _bce_one(inter / sum_y.clamp(min=1)), 0.0)
            + torch.where(sum_n > 0, _bce_one(((1 - y) * empty).sum() / sum_n.clamp(min=1)), 0.0))
    return loss + logits.sum() * 0.0


def sem_scal_loss(logits: torch.Tensor, target: torch.Tensor, ignore_index: int = 255,
                  mask: torch.Tensor | None = None) -> torch.Tensor:
    """MonoScene's semantic scene-class affinity loss, averaged over the classes present in the target.

    For every class ``c`` (empty included) with at least one supervised voxel:
    ``P_c = Σ p_c y_c / Σ p_c`` (only if ``Σ p_c > 0``), ``R_c = Σ p_c y_c / Σ y_c`` and
    ``S_c = Σ (1-p_c)(1-y_c) / Σ (1-y_c)`` (only if some voxel is not ``c``); the class loss is the sum of
    ``BCE(·, 1)`` of those terms and the result is their mean over present classes.

    Args:
        logits: ``[B, C, X, Y, Z]``.
        target: ``[B, X, Y, Z]`` int64.
        mask: optional ``[B, X, Y, Z]`` bool of voxels to supervise.

    Returns:
        Scalar; 0 when no voxel is supervised.
    """
    _check(logits, target, mask)
    num_classes = logits.shape[1]
    valid = _supervised(target, ignore_index, mask)
    probs = F.softmax(logits, dim=1).movedim(1, -1)[valid]  # [M, C]
    labels = target[valid].long()
    if labels.numel() and (int(labels.min()) < 0 or int(labels.max()) >= num_classes):
        raise ValueError(f"target labels must be in [0, {num_classes}) or {ignore_index}")
    total = probs.new_tensor(float(labels.numel()))
    count = torch.bincount(labels, minlength=num_classes).to(probs.dtype)
    sum_p = probs.sum(0)
    # Σ p_c y_c without a one-hot tensor: each voxel adds its own class's probability.
    sum_py = probs.new_zeros(num_classes).index_add(0, labels, probs.gather(1, labels[:, None])[:, 0])
    precision = sum_py / sum_p.clamp(min=torch.finfo(probs.dtype).tiny)
    recall = sum_py / count.clamp(min=1)
    # Σ (1-p_c)(1-y_c) = Σ (1-p_c) - Σ (1-p_c) y_c.
    specificity = ((total - sum_p) - (count - sum_py)) / (total - count).clamp(min=1)
    present = count > 0
    loss = (torch.where(present & (sum_p > 0), _bce_one(precision), 0.0)
            + torch.where(present, _bce_one(recall), 0.0)
            + torch.where(present & (total - count > 0), _bce_one(specificity), 0.0))
    return loss.sum() / present.sum().clamp(min=1)
