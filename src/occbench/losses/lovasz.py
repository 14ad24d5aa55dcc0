"""Multiclass Lovász-softmax loss (Berman et al., CVPR 2018), re-derived from the paper's Algorithm 1.

kornia's ``lovasz_softmax_loss`` is deliberately not used: its vectorised sort appears to gather raw label
ids instead of each class's binary foreground, which is wrong for more than two classes.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch


def lovasz_grad(gt_sorted: torch.Tensor) -> torch.Tensor:
    """Gradient of the Lovász extension of the Jaccard loss w.r.t. errors sorted in decreasing order.

    Args:
        gt_sorted: ``[P]`` binary foreground indicators, ordered like the sorted errors.

    Returns:
        ``[P]`` weights ``g`` such that the loss is ``dot(errors_sorted, g)``.
    """
    if gt_sorted.dim() != 1:
        raise ValueError(f"gt_sorted must be [P], got {tuple(gt_sorted.shape)}")
    gt = gt_sorted if gt_sorted.is_floating_point() else gt_sorted.float()
    gts = gt.sum()
    intersection = gts - gt.cumsum(0)
    union = gts + (1.0 - gt).cumsum(0)
    jaccard = 1.0 - intersection / union
    # Successive differences of the Jaccard loss of the growing prefixes.
    return torch.cat([jaccard[:1], jaccard[1:] - jaccard[:-1]])


def lovasz_softmax(probas: torch.Tensor, labels: torch.Tensor, ignore_index: int | None = 255,
                   classes: str | Sequence[int] = "present") -> torch.Tensor:
    """Multiclass Lovász-softmax loss over a flat set of samples.

    For each counted class ``c``: errors ``|[label = c] - p_c|`` sorted in decreasing order, dotted with
    :func:`lovasz_grad` of the sorted foreground; the loss is the mean over counted classes.

    Args:
        probas: ``[N, C]`` class probabilities (softmax already applied).
        labels: ``[N]`` integer labels; samples equal to ``ignore_index`` are removed first.
        ignore_index: void label, or ``None`` to keep every sample.
        classes: ``"present"`` (classes that occur in ``labels``), ``"all"``, or an explicit list of ids.

    Returns:
        Scalar; 0 (attached to ``probas``) when no sample or no class is left.
    """
    if probas.dim() != 2 or labels.shape != probas.shape[:1]:
        raise ValueError(f"expected probas [N,C] and labels [N], got {tuple(probas.shape)}, "
                         f"{tuple(labels.shape)}")
    if isinstance(classes, str) and classes not in ("present", "all"):
        raise ValueError(f"classes must be 'present', 'all' or a list of ids, got {classes!r}")
    if ignore_index is not None:
        keep = labels != ignore_index
        probas, labels = probas[keep], labels[keep]
    if probas.numel() == 0:
        return probas.sum() * 0.0
    num_classes = probas.shape[1]
    candidates = range(num_classes) if isinstance(classes, str) else classes
    losses = []
    for c in candidates:
        fg = (labels == c).to(probas.dtype)
        if classes == "present" and not bool(fg.any()):
            continue
        errors = (fg - probas[:, c]).abs()
        errors_sorted, order = torch.sort(errors, descending=True)
        losses.append(torch.dot(errors_sorted, lovasz_grad(fg[order])))
    if not losses:
        return probas.sum() * 0.0
    return torch.stack(losses).mean()
