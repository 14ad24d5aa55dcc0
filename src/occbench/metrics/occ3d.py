"""Occ3D-nuScenes occupancy metrics (official CVPR23-Occ ``Metric_mIoU`` with ``use_image_mask=True``)."""

from __future__ import annotations

import torch
from torch import Tensor
from torchmetrics import Metric

from occbench.metrics.ssc import confusion_matrix


class Occ3DMetrics(Metric):
    """Dataset-level Occ3D metrics over the voxels inside the camera mask.

    The state is one ``[C, C]`` int64 confusion matrix (rows = target, columns = prediction, like the
    official histogram) summed over all updates and, under DDP, over ranks. As in the official
    ``hist_info``, target values outside ``[0, C)`` (e.g. 255) are dropped; the free class stays in the
    matrix, so predicting free on an occupied voxel is a false negative of that voxel's class.

    ``compute()`` returns 0-d float32 tensors, fractions in [0, 1]:

    - ``miou``: NaN-mean of ``iou_per_class`` over every class except ``free_index`` (classes 0..16 for
      Occ3D-nuScenes); a class with zero union (absent from prediction and target) is NaN and skipped.
    - ``iou``: binary IoU with occupied = class other than ``free_index`` (GaussTR ``compute_occ_iou``):
      TP / (N - n[free, free]).
    - ``iou_per_class``: ``[C]`` TP / (TP + FP + FN), NaN where the union is zero (free included).

    Args:
        num_classes: ``C`` including free (18 for Occ3D-nuScenes).
        free_index: the free class.
        kwargs: torchmetrics ``Metric`` options.
    """

    is_differentiable = False
    higher_is_better = True
    full_state_update = False
    confmat: Tensor

    def __init__(self, num_classes: int = 18, free_index: int = 17, **kwargs) -> None:
        super().__init__(**kwargs)
        if num_classes < 2:
            raise ValueError(f"num_classes must be >= 2, got {num_classes}")
        if not 0 <= free_index < num_classes:
            raise ValueError(f"free_index={free_index} is not in [0, {num_classes})")
        self.num_classes = num_classes
        self.free_index = free_index
        self.add_state(
            "confmat", default=torch.zeros(num_classes, num_classes, dtype=torch.long), dist_reduce_fx="sum"
        )

    def update(self, pred: Tensor, target: Tensor, camera_mask: Tensor) -> None:
        """Add a batch.

        Args:
            pred: ``[B, X, Y, Z]`` integer predicted class ids in ``[0, C)``.
            target: ``[B, X, Y, Z]`` integer target class ids (``semantics``).
            camera_mask: ``[B, X, Y, Z]`` bool, voxels observed by a camera (``mask_camera``).

        Raises:
            ValueError: on mismatched shapes, non-integer labels, a non-bool mask, or an evaluated voxel
                whose prediction is not a class id.
        """
        if pred.shape != target.shape or camera_mask.shape != target.shape:
            raise ValueError(
                f"pred {tuple(pred.shape)}, target {tuple(target.shape)} and camera_mask "
                f"{tuple(camera_mask.shape)} must have the same shape"
            )
        if camera_mask.dtype != torch.bool:
            raise ValueError(f"camera_mask must be bool, got {camera_mask.dtype}")
        keep = camera_mask & (target >= 0) & (target < self.num_classes)
        self.confmat += confusion_matrix(pred, target, keep, self.num_classes).to(self.confmat.device)

    def compute(self) -> dict[str, Tensor]:
        conf = self.confmat.double()
        tp = conf.diag()
        iou_per_class = tp / (conf.sum(0) + conf.sum(1) - tp)
        f = self.free_index
        occupied = torch.arange(self.num_classes, device=conf.device) != f
        occ_tp = conf[occupied][:, occupied].sum()
        return {
            "miou": iou_per_class[occupied].nanmean().float(),
            "iou": (occ_tp / (conf.sum() - conf[f, f])).float(),
            "iou_per_class": iou_per_class.float(),
        }
