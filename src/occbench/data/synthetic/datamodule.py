"""Dataset and LightningDataModule of the synthetic benchmark, with an on-disk cache keyed by the
generator config's hash (``<cache_dir>/<digest>/<split>/<index>.pt``)."""

from __future__ import annotations

import json
import os
import pickle
import tempfile
from collections.abc import Sequence
from pathlib import Path

import lightning as L
import torch
from torch.utils.data import DataLoader, Dataset

from occbench.data.collate import collate
from occbench.data.info import DatasetInfo
from occbench.data.sampling import check_train_fraction, make_loader
from occbench.data.synthetic.generator import SPLITS, SyntheticConfig, generate_labels, generate_sample
from occbench.data.synthetic.standins import class_prototypes

_IMAGES = ("img", "img_prev", "img_next")


def sample_keys(config: SyntheticConfig) -> frozenset[str]:
    """The keys of the samples a config generates."""
    keys = {"img", "img_prev", "img_next", "K", "cam_from_ego", "prev_from_cur", "next_from_cur", "depth",
            "lidar_depth", "voxel_label", "camera_mask", "visibility", "meta"}
    if config.teacher_dim > 0:
        keys.add("teacher_feat")
    return frozenset(keys)


def _encode(sample: dict) -> dict:
    """Compact on-disk form: 8-bit images and labels, float16 features (the generator already rounds to
    these precisions, so decoding restores the sample exactly)."""
    out = dict(sample)
    for key in _IMAGES:
        out[key] = (sample[key] * 255).round().to(torch.uint8)
    out["voxel_label"] = sample["voxel_label"].to(torch.uint8)
    if "teacher_feat" in sample:
        out["teacher_feat"] = sample["teacher_feat"].half()
    return out


def _decode(stored: dict) -> dict:
    out = dict(stored)
    for key in _IMAGES:
        out[key] = stored[key].float() / 255
    out["voxel_label"] = stored["voxel_label"].long()
    if "teacher_feat" in stored:
        out["teacher_feat"] = stored["teacher_feat"].float()
    return out


def _atomic_save(obj: object, path: Path) -> None:
    """Write then rename, so that concurrent workers and interrupted runs never leave a partial file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as handle:
            torch.save(obj, handle)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


class SyntheticDataset(Dataset):
    """``num_samples`` synthetic samples of one split; sample ``i`` depends only on ``(config, split, i)``.

    Args:
        config: the generator config.
        split: ``train``, ``val`` or ``test``.
        num_samples: dataset length.
        cache_dir: root of the sample cache (``None``: generate every time).
    """

    def __init__(self, config: SyntheticConfig, split: str, num_samples: int,
                 cache_dir: str | os.PathLike | None = None) -> None:
        if split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
        if num_samples < 0:
            raise ValueError(f"num_samples must be >= 0, got {num_samples}")
        self.config = config
        self.split = split
        self.num_samples = int(num_samples)
        self.root = None if cache_dir is None else Path(cache_dir) / config.digest()
        if self.root is not None:
            self.root.mkdir(parents=True, exist_ok=True)
            info = self.root / "config.json"
            if not info.exists():
                info.write_text(json.dumps({"config": vars(config) | {"image_size": list(config.image_size)}},
                                           indent=2))

    def __len__(self) -> int:
        return self.num_samples

    def path(self, index: int) -> Path | None:
        return None if self.root is None else self.root / self.split / f"{index:06d}.pt"

    def __getitem__(self, index: int) -> dict:
        if not 0 <= index < self.num_samples:
            raise IndexError(f"index {index} out of range for {self.split} split of {self.num_samples} samples")
        path = self.path(index)
        if path is not None and path.exists():
            try:
                return _decode(torch.load(path, weights_only=True))
            except (EOFError, RuntimeError, OSError, KeyError, pickle.UnpicklingError):
                path.unlink(missing_ok=True)  # a damaged cache entry is regenerated
        sample = generate_sample(self.config, self.split, index)
        if path is not None:
            _atomic_save(_encode(sample), path)
        return sample


class SyntheticDataModule(L.LightningDataModule):
    """The synthetic benchmark as a LightningDataModule (DESIGN.md §4).

    Args:
        rig: ``mono`` (one KITTI-like camera, SemanticKITTI classes and grid) or ``surround`` (six
            nuScenes-layout cameras, Occ3D-nuScenes classes and grid, free = 17).
        image_size: ``(H, W)``, multiples of 16.
        voxel_size: label voxel edge in metres.
        num_train, num_val, num_test: split sizes.
        batch_size, num_workers, pin_memory: DataLoader settings.
        seed: dataset seed (independent of the training seed).
        cache_dir: sample cache root (``None``: no cache).
        depth_noise: ``stereo``, ``metric3d`` or ``clean`` (``None``: stereo for mono, metric3d for surround).
        teacher_dim: channels of ``teacher_feat`` (0: none).
        lidar_beams, lidar_azimuths: LiDAR beams and firings per revolution.
        supersample: label supersamples per voxel edge.
        dynamic: whether vehicles and pedestrians move between frames.
        shuffle: shuffle the training split.
        train_fraction: use the first ``round(train_fraction · num_train)`` training samples (semantic
            tuning trains on half of the training set in the thesis).
    """

    def __init__(self, rig: str = "mono", image_size: Sequence[int] = (96, 320), voxel_size: float = 0.8,
                 num_train: int = 32, num_val: int = 8, num_test: int = 8, batch_size: int = 1,
                 num_workers: int = 0, seed: int = 0, cache_dir: str | os.PathLike | None = None,
                 depth_noise: str | None = None, teacher_dim: int = 512, lidar_beams: int = 32,
                 lidar_azimuths: int = 1024, supersample: int = 2, dynamic: bool = True, shuffle: bool = True,
                 pin_memory: bool = False, train_fraction: float = 1.0) -> None:
        super().__init__()
        check_train_fraction(train_fraction)
        self.config = SyntheticConfig(rig=rig, image_size=tuple(image_size), voxel_size=voxel_size, seed=seed,
                                      depth_noise=depth_noise, teacher_dim=teacher_dim, lidar_beams=lidar_beams,
                                      lidar_azimuths=lidar_azimuths, supersample=supersample, dynamic=dynamic)
        self.sizes = {"train": max(1, round(int(num_train) * train_fraction)), "val": int(num_val),
                      "test": int(num_test)}
        self.batch_size = int(batch_size)
        self.num_workers = int(num_workers)
        self.cache_dir = None if cache_dir is None else Path(cache_dir)
        self.shuffle = shuffle
        self.pin_memory = pin_memory
        self._info: DatasetInfo | None = None
        self.datasets = {split: SyntheticDataset(self.config, split, n, self.cache_dir)
                         for split, n in self.sizes.items()}

    @property
    def info(self) -> DatasetInfo:
        """Dataset description; ``class_frequencies`` are voxel counts over the training split (computed
        once from labels alone and cached)."""
        if self._info is None:
            config = self.config
            table = config.table
            rig = config.make_rig()
            prototypes = class_prototypes(table.num_classes, max(config.teacher_dim, 1))[:-1]
            self._info = DatasetInfo(
                name=f"synthetic_{config.rig}",
                grid=rig.grid,
                class_names=list(table.names),
                class_frequencies=self.class_frequencies(),
                metric="ssc" if config.rig == "mono" else "occ3d",
                image_size=rig.image_size,
                num_cameras=rig.num_cameras,
                empty_index=table.empty_index,
                free_index=table.free_index,
                ignore_index=table.ignore_index,
                text_embeddings=prototypes if config.teacher_dim > 0 else None,
                keys=sample_keys(config),
            )
        return self._info

    def class_frequencies(self) -> torch.Tensor:
        """``[C]`` float64 voxel counts per class over the training split (ignored voxels excluded)."""
        num = self.config.table.num_classes
        path = None
        if self.cache_dir is not None:
            path = self.cache_dir / self.config.digest() / f"class_frequencies_{self.sizes['train']}.pt"
            if path.exists():
                return torch.load(path, weights_only=True)
        counts = torch.zeros(num, dtype=torch.float64)
        for index in range(self.sizes["train"]):
            labels = generate_labels(self.config, "train", index)
            counts += torch.bincount(labels[labels < num].flatten(), minlength=num).double()
        if path is not None:
            _atomic_save(counts, path)
        return counts

    def _loader(self, split: str) -> DataLoader:
        return make_loader(self.datasets[split], split == "train", self.batch_size, self.num_workers, collate,
                           shuffle=self.shuffle, pin_memory=self.pin_memory)

    def train_dataloader(self) -> DataLoader:
        return self._loader("train")

    def val_dataloader(self) -> DataLoader:
        return self._loader("val")

    def test_dataloader(self) -> DataLoader:
        return self._loader("test")

    def predict_dataloader(self) -> DataLoader:
        return self._loader("test")
