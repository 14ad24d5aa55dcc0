"""SemanticKITTI semantic scene completion metrics (official ``evaluate_completion.py`` protocol)."""

from __future__ import annotations

import torch
from torch import Tensor
from torchmetrics import Metric

# Voxels per bincount call: bounds the int64 temporaries of one update (32 MiB each) on any batch size.
_CHUNK = 1 << 22
# The official evaluator adds float32 machine epsilon to the precision and recall denominators.
_F32_EPS = float(torch.finfo(torch.float32).eps)
# The official per-class IoU denominator epsilon (``np_ioueval.py``).
_IOU_EPS = 1e-15


def _check_labels(name: str, labels: Tensor) -> None:
    if labels.dtype.is_floating_point or labels.dtype.is_complex or labels.dtype == torch.bool:
        raise ValueError(f"{name} must be an integer tensor of class ids, got dtype {labels.dtype}")


def confusion_matrix(pred: Tensor, target: Tensor, keep: Tensor, num_classes: int) -> Tensor:
    """Confusion matrix of the kept voxels, rows = target class, columns = predicted class.

    Args:
        pred: ``[*]`` integer predicted class ids.
        target: ``[*]`` integer target class ids, same shape.
        keep: ``[*]`` bool, the voxels to count; every kept ``pred`` and ``target`` must lie in
            ``[0, num_classes)``.
        num_classes: ``C``.

    Returns:
        ``[C, C]`` int64 counts on ``pred``'s device.
    """
    if pred.shape != target.shape or keep.shape != target.shape:
        raise ValueError(
            f"pred, target and keep must have the same shape, got {tuple(pred.shape)}, "
            f"{tuple(target.shape)}, {tuple(keep.shape)}"
        )
    if keep.dtype != torch.bool:
        raise ValueError(f"keep must be bool, got {keep.dtype}")
    _check_labels("pred", pred)
    _check_labels("target", target)
    pred, target, keep = pred.reshape(-1), target.reshape(-1), keep.reshape(-1)
    counts = torch.zeros(num_classes * num_classes, dtype=torch.long, device=pred.device)
    for start in range(0, pred.numel(), _CHUNK):
        sel = keep[start : start + _CHUNK]
        p = pred[start : start + _CHUNK][sel].long()
        t = target[start : start + _CHUNK][sel].long()
        # Out-of-range ids would alias into other cells of the flat bincount; the official code fails on them.
        for name, labels in (("pred", p), ("target", t)):
            out = (labels < 0) | (labels >= num_classes)
            if out.any():
                bad = torch.unique(labels[out]).tolist()
                raise ValueError(f"{name} must be class ids in [0, {num_classes}) where evaluated, got {bad}")
        counts += torch.bincount(t * num_classes + p, minlength=num_classes * num_classes)
    return counts.view(num_classes, num_classes)


class SSCMetrics(Metric):
    """Dataset-level SSC metrics, equal to the official SemanticKITTI ``evaluate_completion.py``.

    The state is one ``[C, C]`` int64 confusion matrix (rows = target, columns = prediction) summed over
    all updates and, under DDP, over ranks. Voxels whose target is ``ignore_index`` (invalid or unknown)
    or where ``mask`` is False are dropped; the empty class is *not* ignored, so an object predicted on
    an empty voxel is a false positive.

    ``compute()`` returns 0-d float32 tensors, fractions in [0, 1]:

    - ``iou``: completion IoU, occupied = any class other than ``empty_index``:
      TP / (N - n[empty, empty]) over kept voxels (NaN if nothing is occupied in prediction or target,
      as in the official script).
    - ``precision``, ``recall``: completion TP over predicted-occupied / target-occupied voxels
      (official float32-epsilon denominators).
    - ``miou``: mean of ``iou_per_class`` over every class except ``empty_index`` (a class absent from
      both prediction and target counts as 0).
    - ``iou_per_class``: ``[C]`` TP / (TP + FP + FN + 1e-15).

    Args:
        num_classes: ``C`` including the empty class (20 for SemanticKITTI, 19 for SSCBench-KITTI-360).
        empty_index: the empty class.
        ignore_index: target value of voxels that are not evaluated; must not be a class id.
        kwargs: torchmetrics ``Metric`` options (``dist_sync_on_step``, ``compute_on_cpu``, ...).
    """

    is_differentiable = False
    higher_is_better = True
    full_state_update = False
    confmat: Tensor

    def __init__(self, num_classes: int, empty_index: int = 0, ignore_index: int = 255, **kwargs) -> None:
        super().__init__(**kwargs)
        if num_classes < 2:
            raise ValueError(f"num_classes must be >= 2, got {num_classes}")
        if not 0 <= empty_index < num_classes:
            raise ValueError(f"empty_index={empty_index} is not in [0, {num_classes})")
        if 0 <= ignore_index < num_classes:
            raise ValueError(f"ignore_index={ignore_index} collides with a class id in [0, {num_classes})")
        self.num_classes = num_classes
        self.empty_index = empty_index
        self.ignore_index = ignore_index
        self.add_state(
            "confmat", default=torch.zeros(num_classes, num_classes, dtype=torch.long), dist_reduce_fx="sum"
        )

    def update(self, pred: Tensor, target: Tensor, mask: Tensor | None = None) -> None:
        """Add a batch.

        Args:
            pred: ``[B, X, Y, Z]`` integer predicted class ids in ``[0, C)`` (argmax of the logits).
            target: ``[B, X, Y, Z]`` integer target class ids, ``ignore_index`` where not evaluated.
            mask: ``[B, X, Y, Z]`` bool, voxels to evaluate (e.g. not ``.invalid``); ``None`` = all.

        Raises:
            ValueError: on mismatched shapes, non-integer labels, or an evaluated voxel whose prediction
                (or target) is not a class id, e.g. a prediction equal to ``ignore_index``.
        """
        if pred.shape != target.shape:
            raise ValueError(f"pred {tuple(pred.shape)} and target {tuple(target.shape)} differ in shape")
        if mask is not None and mask.shape != target.shape:
            raise ValueError(f"mask {tuple(mask.shape)} must have the shape of target {tuple(target.shape)}")
        if mask is not None and mask.dtype != torch.bool:
            raise ValueError(f"mask must be bool, got {mask.dtype}")
        keep = target != self.ignore_index
        if mask is not None:
            keep &= mask
        self.confmat += confusion_matrix(pred, target, keep, self.num_classes).to(self.confmat.device)

    def compute(self) -> dict[str, Tensor]:
        conf = self.confmat.double()
        tp = conf.diag()
        # Symmetric in FP/FN, so the official rows = prediction convention gives the same numbers.
        iou_per_class = tp / (conf.sum(0) + conf.sum(1) - tp + _IOU_EPS)
        semantic = torch.arange(self.num_classes, device=conf.device) != self.empty_index
        occ_tp = conf[semantic][:, semantic].sum()
        e = self.empty_index
        return {
            "iou": (occ_tp / (conf.sum() - conf[e, e])).float(),
            "precision": (occ_tp / (conf[:, semantic].sum() + _F32_EPS)).float(),
            "recall": (occ_tp / (conf[semantic].sum() + _F32_EPS)).float(),
            "miou": iou_per_class[semantic].mean().float(),
            "iou_per_class": iou_per_class.float(),
        }
