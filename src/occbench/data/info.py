"""What a stage needs to know about its dataset, handed over by every datamodule as ``datamodule.info``."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import torch

from occbench.geometry.grid import GridSpec


@dataclass
class DatasetInfo:
    """Static description of a dataset as a model sees it.

    Attributes:
        name: dataset name, e.g. ``synthetic_mono``, ``semantickitti``, ``occ3d_nuscenes``.
        grid: the label grid of ``voxel_label``.
        class_names: ``C`` class names in train-id order.
        class_frequencies: ``[C]`` voxel counts per class on the training split (loss weights).
        metric: ``ssc`` (SemanticKITTI protocol, empty class ``empty_index``) or ``occ3d``
            (camera-mask protocol, free class ``free_index``).
        image_size: ``(H, W)`` of ``img``.
        num_cameras: ``V``.
        empty_index: the empty class of the SSC protocol (0 for SemanticKITTI-style tables).
        free_index: the free class of the Occ3D protocol (17 for Occ3D-nuScenes).
        ignore_index: label value excluded from losses and metrics.
        text_embeddings: ``[C, D]`` class embeddings for zero-shot classification, when provided.
        keys: the sample keys this dataset provides (``docs/data_contract.md``).
    """

    name: str
    grid: GridSpec
    class_names: list[str]
    class_frequencies: torch.Tensor
    metric: Literal["ssc", "occ3d"]
    image_size: tuple[int, int]
    num_cameras: int
    empty_index: int | None = 0
    free_index: int | None = None
    ignore_index: int = 255
    text_embeddings: torch.Tensor | None = None
    keys: frozenset[str] = field(default_factory=frozenset)

    @property
    def num_classes(self) -> int:
        return len(self.class_names)
