"""One synthetic sample from ``(config, split, index)``: the scene, three rendered frames, LiDAR, voxel
ground truth and the foundation-model stand-ins, in the data contract of ``docs/data_contract.md``."""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import torch

from occbench.data.classes import OCC3D_NUSCENES, SEMANTIC_KITTI, ClassTable
from occbench.data.synthetic.labels import camera_mask, visibility_classes, voxel_labels
from occbench.data.synthetic.lidar import RANGE_SIGMA, lidar_depth_maps, lidar_scan
from occbench.data.synthetic.render import render_cameras
from occbench.data.synthetic.rigs import Rig, make_rig
from occbench.data.synthetic.scene import KIND_TO_CLASS, Scene, generate_scene
from occbench.data.synthetic.standins import class_prototypes, metric3d_depth, stereo_depth, teacher_features

GENERATOR_VERSION = 2  # bump when the generator's output changes, to invalidate caches
SPLITS = ("train", "val", "test")
DEPTH_NOISE = ("stereo", "metric3d", "clean")
_DEFAULTS = {
    "mono": {"frame_dt": 0.1, "depth_noise": "stereo", "lidar_range": 80.0},
    "surround": {"frame_dt": 0.5, "depth_noise": "metric3d", "lidar_range": 70.0},
}


@dataclass(frozen=True)
class SyntheticConfig:
    """Everything a generated sample depends on, besides ``(split, index)``.

    Attributes:
        rig: ``mono`` (SemanticKITTI classes and grid) or ``surround`` (Occ3D-nuScenes).
        image_size: ``(H, W)``, multiples of 16.
        voxel_size: label voxel edge (m); must divide the rig's extent.
        seed: dataset seed.
        depth_noise: ``stereo``, ``metric3d`` or ``clean`` (``None``: stereo for mono, metric3d for surround).
        teacher_dim: channels of ``teacher_feat`` (0: no teacher features).
        lidar_beams, lidar_azimuths: beams and firings per revolution of the spinning LiDAR.
        supersample: sample points per voxel edge for the majority vote of the labels.
        max_depth: farthest rendered camera depth (m).
        frame_dt: seconds between frames t−1, t, t+1 (``None``: 0.1 mono, 0.5 surround).
        dynamic: whether vehicles and pedestrians move between frames.
    """

    rig: str = "mono"
    image_size: tuple[int, int] = (96, 320)
    voxel_size: float = 0.8
    seed: int = 0
    depth_noise: str | None = None
    teacher_dim: int = 512
    lidar_beams: int = 32
    lidar_azimuths: int = 1024
    supersample: int = 2
    max_depth: float = 120.0
    frame_dt: float | None = None
    dynamic: bool = True

    def __post_init__(self) -> None:
        if self.rig not in _DEFAULTS:
            raise ValueError(f"rig must be 'mono' or 'surround', got {self.rig!r}")
        object.__setattr__(self, "image_size", tuple(int(s) for s in self.image_size))
        object.__setattr__(self, "voxel_size", float(self.voxel_size))
        if self.depth_noise is None:
            object.__setattr__(self, "depth_noise", _DEFAULTS[self.rig]["depth_noise"])
        if self.frame_dt is None:
            object.__setattr__(self, "frame_dt", _DEFAULTS[self.rig]["frame_dt"])
        if self.depth_noise not in DEPTH_NOISE:
            raise ValueError(f"depth_noise must be one of {DEPTH_NOISE}, got {self.depth_noise!r}")
        if self.teacher_dim < 0:
            raise ValueError(f"teacher_dim must be >= 0, got {self.teacher_dim}")
        make_rig(self.rig, self.image_size, self.voxel_size)  # validates image and voxel sizes

    def digest(self) -> str:
        """Hash of the config and generator version: the cache key."""
        text = json.dumps({"version": GENERATOR_VERSION, **dataclasses.asdict(self)}, sort_keys=True)
        return hashlib.sha1(text.encode()).hexdigest()[:16]

    @property
    def table(self) -> ClassTable:
        return SEMANTIC_KITTI if self.rig == "mono" else OCC3D_NUSCENES

    def make_rig(self) -> Rig:
        return make_rig(self.rig, self.image_size, self.voxel_size)

    @property
    def lidar_range(self) -> float:
        """Maximum LiDAR range (m): 80 m mono (KITTI), 70 m surround (nuScenes' HDL-32E)."""
        return _DEFAULTS[self.rig]["lidar_range"]


@contextlib.contextmanager
def single_thread() -> Iterator[None]:
    """Run torch on one thread so that results do not depend on the thread count (BLAS reductions)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def sample_rng(config: SyntheticConfig, split: str, index: int) -> np.random.Generator:
    """The random stream of one sample: a function of ``(seed, split, index)`` only."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    if index < 0:
        raise ValueError(f"index must be >= 0, got {index}")
    return np.random.default_rng([config.seed, SPLITS.index(split), index])


def label_conventions(config: SyntheticConfig) -> tuple[int, int]:
    """``(empty label, label under the ground)``: 0 / 255 for SemanticKITTI, free 17 / 17 for Occ3D."""
    table = config.table
    if table.free_index is not None:
        return table.free_index, table.free_index
    return table.empty_index, table.ignore_index


def scene_labels(config: SyntheticConfig, scene: Scene, rig: Rig) -> torch.Tensor:
    """``voxel_label`` ``[X, Y, Z]`` int64 of a scene."""
    empty, below = label_conventions(config)
    kind_to_class = torch.tensor(KIND_TO_CLASS[config.rig])
    return voxel_labels(scene, rig.grid, kind_to_class, empty, below, config.table.num_classes, config.supersample)


def generate_labels(config: SyntheticConfig, split: str, index: int) -> torch.Tensor:
    """Only the ``voxel_label`` of a sample (for class statistics), without rendering."""
    with single_thread():
        rng = sample_rng(config, split, index)
        rig = config.make_rig()
        scene = generate_scene(config.rig, rng, config.frame_dt, rig.ego_height, config.dynamic)
        return scene_labels(config, scene, rig)


def relative_poses(scene: Scene, cam_from_ego: torch.Tensor, frame: int) -> torch.Tensor:
    """``[V, 4, 4]`` camera(t) → camera(t + frame) of each camera."""
    ego_from_cam = torch.linalg.inv(cam_from_ego.double())
    ego_f_from_ego_0 = torch.linalg.inv(scene.world_from_ego(frame).double()) @ scene.world_from_ego(0).double()
    return (cam_from_ego.double() @ ego_f_from_ego_0 @ ego_from_cam).float()


def generate_sample(config: SyntheticConfig, split: str, index: int,
                    extras: bool = False) -> dict | tuple[dict, dict]:
    """Generate sample ``index`` of ``split``.

    Returns:
        The sample dict (the keys of ``docs/data_contract.md``; ``visibility`` included, ``teacher_feat`` when
        ``teacher_dim > 0``); with ``extras``, also a dict of internals for previews and tests:
        ``scene``, ``rig``, ``gt_depth`` / ``kind`` ``[3, V, H, W]`` for frames −1, 0, 1 (``kind`` −1 = sky),
        ``lidar_points`` ``[P, 3]`` (ego frame) and ``lidar_class`` ``[P]``.
    """
    with single_thread():
        return _generate(config, split, index, extras)


def _generate(config: SyntheticConfig, split: str, index: int, extras: bool) -> dict | tuple[dict, dict]:
    rng = sample_rng(config, split, index)
    rig = config.make_rig()
    scene = generate_scene(config.rig, rng, config.frame_dt, rig.ego_height, config.dynamic)
    generator = torch.Generator().manual_seed(int(rng.integers(1 << 62)))
    height, width = rig.image_size
    ego_from_cam = torch.linalg.inv(rig.cam_from_ego)
    frames = {f: render_cameras(scene, f, rig.K, scene.world_from_ego(f) @ ego_from_cam, height, width,
                                config.max_depth) for f in (-1, 0, 1)}
    current = frames[0]
    kind_to_class = torch.tensor(KIND_TO_CLASS[config.rig])

    points, point_kind = lidar_scan(scene, rig.lidar_origin, config.lidar_beams, config.lidar_azimuths,
                                    rig.lidar_elevations, config.lidar_range, generator, RANGE_SIGMA)
    gt_depth = current["depth"]
    if config.depth_noise == "stereo":
        # Disparity in the first camera's pixels; the error is that of the rig's full-resolution stereo pair.
        depth = stereo_depth(gt_depth, float(rig.K[0, 0, 0]), rig.stereo_focal, generator)
    elif config.depth_noise == "metric3d":
        depth = metric3d_depth(gt_depth, generator)
    else:
        depth = gt_depth.clone()

    sample = {
        "img": current["rgb"],
        "img_prev": frames[-1]["rgb"],
        "img_next": frames[1]["rgb"],
        "K": rig.K.clone(),
        "cam_from_ego": rig.cam_from_ego.clone(),
        "prev_from_cur": relative_poses(scene, rig.cam_from_ego, -1),
        "next_from_cur": relative_poses(scene, rig.cam_from_ego, 1),
        "depth": depth,
        "lidar_depth": lidar_depth_maps(points, rig.K, rig.cam_from_ego, height, width),
        "voxel_label": scene_labels(config, scene, rig),
        "camera_mask": camera_mask(rig.grid, rig.K, rig.cam_from_ego, gt_depth),
        "visibility": visibility_classes(rig.grid, rig.K, rig.cam_from_ego, gt_depth),
        "meta": {"dataset": f"synthetic_{config.rig}", "sequence": split, "frame_id": f"{index:06d}",
                 "grid": rig.grid.to_dict()},
    }
    pixel_class = torch.where(current["kind"] >= 0, kind_to_class[current["kind"].clamp(min=0)], -1)
    if config.teacher_dim > 0:
        prototypes = class_prototypes(config.table.num_classes, config.teacher_dim)
        sample["teacher_feat"] = teacher_features(pixel_class, prototypes, generator)
    if not extras:
        return sample
    point_class = kind_to_class[point_kind]
    internals = {
        "scene": scene,
        "rig": rig,
        "gt_depth": torch.stack([frames[f]["depth"] for f in (-1, 0, 1)]),
        "kind": torch.stack([frames[f]["kind"] for f in (-1, 0, 1)]),
        "pixel_class": pixel_class,
        "lidar_points": points,
        "lidar_class": point_class,
    }
    return sample, internals
