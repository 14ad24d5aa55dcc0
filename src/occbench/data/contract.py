"""The data contract (``docs/data_contract.md``) as a check every dataset's samples must pass."""

from __future__ import annotations

import math
from collections.abc import Mapping

import torch

from occbench.data.info import DatasetInfo

CONTRACT_KEYS = ("img", "img_prev", "img_next", "K", "cam_from_ego", "prev_from_cur", "next_from_cur", "depth",
                 "teacher_feat", "lidar_depth", "voxel_label", "voxel_label_full", "camera_mask", "visibility", "meta")
REQUIRED_KEYS = ("img", "K", "cam_from_ego", "meta")
META_KEYS = ("dataset", "sequence", "frame_id", "grid")
_FLOAT = (torch.float32,)


def _fail(key: str, message: str) -> None:
    raise ValueError(f"sample key {key!r}: {message}")


def _tensor(sample: Mapping, key: str, shape: tuple, dtypes: tuple[torch.dtype, ...]) -> torch.Tensor:
    """The tensor under ``key`` after checking its type, shape (``None`` = any size) and dtype."""
    value = sample[key]
    if not isinstance(value, torch.Tensor):
        _fail(key, f"expected a torch.Tensor, got {type(value).__name__}")
    if value.dim() != len(shape) or any(s is not None and s != v for s, v in zip(shape, value.shape, strict=True)):
        expected = "[" + ",".join("*" if s is None else str(s) for s in shape) + "]"
        _fail(key, f"expected shape {expected}, got {list(value.shape)}")
    if value.dtype not in dtypes:
        _fail(key, f"expected dtype {' or '.join(str(d) for d in dtypes)}, got {value.dtype}")
    if value.is_floating_point() and not torch.isfinite(value).all():
        _fail(key, "contains non-finite values")
    return value


def _pose(sample: Mapping, key: str, views: int) -> None:
    pose = _tensor(sample, key, (views, 4, 4), _FLOAT).double()
    bottom = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=torch.float64)
    if not torch.allclose(pose[:, 3], bottom.expand(views, 4), atol=1e-5):
        _fail(key, f"last row must be [0,0,0,1], got {pose[:, 3].tolist()}")
    rot = pose[:, :3, :3]
    error = (rot @ rot.transpose(1, 2) - torch.eye(3, dtype=torch.float64)).abs().amax()
    if error > 1e-3 or (torch.linalg.det(rot) < 0).any():
        _fail(key, f"rotation part is not a proper rotation (orthonormality error {float(error):.2e})")


def check_sample(sample: Mapping, info: DatasetInfo) -> None:
    """Validate one sample against the data contract and its dataset's ``info``.

    Checks the key set (known keys only; the required ``img``, ``K``, ``cam_from_ego``, ``meta``; exactly
    ``info.keys`` when the dataset declares them), shapes (``V = info.num_cameras``, ``(H, W) =
    info.image_size``, ``[X, Y, Z] = info.grid.shape``), dtypes and value ranges.

    Raises:
        ValueError: naming the first offending key and what was expected.
    """
    if not isinstance(sample, Mapping):
        raise ValueError(f"a sample must be a dict, got {type(sample).__name__}")
    keys = set(sample)
    unknown = sorted(keys - set(CONTRACT_KEYS))
    if unknown:
        _fail(unknown[0], f"not a data-contract key (known: {', '.join(CONTRACT_KEYS)})")
    for key in REQUIRED_KEYS:
        if key not in keys:
            _fail(key, "missing; every sample needs img, K, cam_from_ego and meta")
    if info.keys:
        for key in sorted(set(info.keys) - keys):
            _fail(key, f"missing, but dataset {info.name!r} declares it in info.keys")
        for key in sorted(keys - set(info.keys)):
            _fail(key, f"present, but dataset {info.name!r} does not declare it in info.keys")

    views, (height, width) = info.num_cameras, info.image_size
    grid = tuple(info.grid.shape)
    for key in ("img", "img_prev", "img_next"):
        if key in sample:
            img = _tensor(sample, key, (views, 3, height, width), _FLOAT)
            if img.numel() and (img.min() < 0 or img.max() > 1):
                _fail(key, f"values must lie in [0, 1], got [{float(img.min()):.3g}, {float(img.max()):.3g}]")
    K = _tensor(sample, "K", (views, 3, 3), _FLOAT)
    if not torch.allclose(K[:, 2], torch.tensor([0.0, 0.0, 1.0]).expand(views, 3)) or (K[:, 0, 0] <= 0).any() \
            or (K[:, 1, 1] <= 0).any():
        _fail("K", "expected intrinsics with positive fx, fy and last row [0,0,1]")
    for key in ("cam_from_ego", "prev_from_cur", "next_from_cur"):
        if key in sample:
            _pose(sample, key, views)
    for key in ("depth", "lidar_depth"):
        if key in sample:
            depth = _tensor(sample, key, (views, height, width), _FLOAT)
            if depth.numel() and depth.min() < 0:
                _fail(key, f"depth must be >= 0 (0 = none), got minimum {float(depth.min()):.3g}")
    if "teacher_feat" in sample:
        feat = _tensor(sample, "teacher_feat", (views, None, None, None), (torch.float32, torch.float16))
        if feat.shape[2] > height or feat.shape[3] > width:
            _fail("teacher_feat", f"feature map {list(feat.shape[2:])} is larger than the image {[height, width]}")
    if "voxel_label" in sample:
        label = _tensor(sample, "voxel_label", grid, (torch.int64,))
        bad = (label < 0) | ((label >= info.num_classes) & (label != info.ignore_index))
        if bad.any():
            values = sorted(set(label[bad].unique().tolist()))[:5]
            _fail("voxel_label", f"class ids must be in [0, {info.num_classes}) or {info.ignore_index}, got {values}")
    if "voxel_label_full" in sample:
        # The official full-resolution labels of a dataset trained on a coarser grid: an integer multiple of it.
        full = _tensor(sample, "voxel_label_full", (None, None, None), (torch.uint8,))
        if any(f % g for f, g in zip(full.shape, grid, strict=True)):
            _fail("voxel_label_full", f"shape {list(full.shape)} is not a multiple of the label grid {list(grid)}")
        bad = (full >= info.num_classes) & (full != info.ignore_index)
        if bad.any():
            _fail("voxel_label_full", f"class ids must be in [0, {info.num_classes}) or {info.ignore_index}, got "
                                      f"{sorted(set(full[bad].unique().tolist()))[:5]}")
    if "camera_mask" in sample:
        _tensor(sample, "camera_mask", grid, (torch.bool,))
    if "visibility" in sample:
        vis = _tensor(sample, "visibility", grid, (torch.uint8,))
        if vis.numel() and vis.max() > 2:
            _fail("visibility", f"values must be 0 (visible), 1 (occluded) or 2 (out of view), got {int(vis.max())}")

    meta = sample["meta"]
    if not isinstance(meta, Mapping):
        _fail("meta", f"expected a dict, got {type(meta).__name__}")
    for key in META_KEYS:
        if key not in meta:
            _fail("meta", f"missing entry {key!r} (needs {', '.join(META_KEYS)})")
    expected = info.grid.to_dict()
    got = meta["grid"]
    if not isinstance(got, Mapping) or set(got) != set(expected) or not all(
            len(got[k]) == len(expected[k]) and all(math.isclose(float(a), float(b), abs_tol=1e-6)
                                                    for a, b in zip(got[k], expected[k], strict=True))
            for k in expected):
        _fail("meta", f"grid {got!r} does not match the dataset grid {expected!r}")
