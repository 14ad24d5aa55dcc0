"""Camera and LiDAR rigs of the synthetic benchmark: a KITTI-like forward camera and the nuScenes layout.

Frames: ego/LiDAR/voxel frame x forward, y left, z up; camera frame OpenCV (x right, y down, z forward).
The world frame of a scene has its ground plane at ``z = 0``; ``ego_height`` is the ego origin above it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from occbench.geometry.grid import GridSpec

# KITTI odometry P2 of sequences 04-10 on the 1220x370 crop the SSC methods use.
_KITTI_K = (707.0912, 707.0912, 601.8873, 183.1104)
_KITTI_SIZE = (370, 1220)
# nuScenes calibration (1600x900 images): name, yaw of the optical axis (deg, +left), position in ego (m), f.
_NUSCENES_SIZE = (900, 1600)
_NUSCENES_CAMERAS = (
    ("CAM_FRONT", 0.0, (1.70, 0.00, 1.51), 1266.4),
    ("CAM_FRONT_RIGHT", -55.0, (1.55, -0.49, 1.49), 1260.8),
    ("CAM_FRONT_LEFT", 55.0, (1.52, 0.49, 1.51), 1272.6),
    ("CAM_BACK", 180.0, (0.03, 0.00, 1.58), 809.2),
    ("CAM_BACK_LEFT", 110.0, (1.04, 0.48, 1.59), 1256.7),
    ("CAM_BACK_RIGHT", -110.0, (1.05, -0.48, 1.56), 1259.5),
)


@dataclass(frozen=True)
class Rig:
    """Sensors and label grid of one synthetic rig.

    Attributes:
        name: ``mono`` or ``surround``.
        camera_names: ``V`` camera names.
        K: ``[V, 3, 3]`` intrinsics of ``image_size`` images (pixel centres at +0.5).
        cam_from_ego: ``[V, 4, 4]``.
        image_size: ``(H, W)``.
        grid: the voxel label grid in the ego frame.
        ego_height: height of the ego origin above the ground (m).
        lidar_origin: LiDAR position in the ego frame (its axes are the ego axes).
        lidar_elevations: ``(min, max)`` beam elevation in degrees.
        stereo_focal: full-resolution focal length (px) of the stereo pair the mono depth stand-in imitates.
    """

    name: str
    camera_names: tuple[str, ...]
    K: torch.Tensor
    cam_from_ego: torch.Tensor
    image_size: tuple[int, int]
    grid: GridSpec
    ego_height: float
    lidar_origin: tuple[float, float, float]
    lidar_elevations: tuple[float, float]
    stereo_focal: float

    @property
    def num_cameras(self) -> int:
        return len(self.camera_names)


def camera_from_ego(yaw_deg: float, position: tuple[float, float, float]) -> torch.Tensor:
    """Ego → camera transform of a level camera whose optical axis points at ``yaw_deg`` (about +z).

    Returns:
        ``[4, 4]`` float32.
    """
    yaw = math.radians(yaw_deg)
    forward = torch.tensor([math.cos(yaw), math.sin(yaw), 0.0], dtype=torch.float64)
    right = torch.tensor([math.sin(yaw), -math.cos(yaw), 0.0], dtype=torch.float64)
    down = torch.tensor([0.0, 0.0, -1.0], dtype=torch.float64)
    rot = torch.stack([right, down, forward])  # rows: camera axes in ego coordinates
    out = torch.eye(4, dtype=torch.float64)
    out[:3, :3] = rot
    out[:3, 3] = -rot @ torch.tensor(position, dtype=torch.float64)
    return out.float()


def _scaled_K(fx: float, fy: float, cx: float, cy: float, native: tuple[int, int],
              image_size: tuple[int, int]) -> torch.Tensor:
    sy, sx = image_size[0] / native[0], image_size[1] / native[1]
    return torch.tensor([[fx * sx, 0.0, cx * sx], [0.0, fy * sy, cy * sy], [0.0, 0.0, 1.0]])


def _check_size(image_size: tuple[int, int]) -> tuple[int, int]:
    h, w = (int(s) for s in image_size)
    if h <= 0 or w <= 0 or h % 16 or w % 16:
        raise ValueError(f"image_size must be two positive multiples of 16 (1/16 teacher features), "
                         f"got {tuple(image_size)}")
    return h, w


def mono_rig(image_size: tuple[int, int], voxel_size: float) -> Rig:
    """One forward camera 1.65 m above the ground (KITTI intrinsics scaled to ``image_size``) over the
    SemanticKITTI extent x 0..51.2, y −25.6..25.6, z −2..4.4 m; the ego origin is the LiDAR, 1.73 m up."""
    size = _check_size(image_size)
    fx, fy, cx, cy = _KITTI_K
    return Rig(
        name="mono",
        camera_names=("CAM_2",),
        K=_scaled_K(fx, fy, cx, cy, _KITTI_SIZE, size)[None],
        cam_from_ego=camera_from_ego(0.0, (0.27, 0.0, -0.08))[None],
        image_size=size,
        grid=GridSpec.from_extent((0.0, -25.6, -2.0), (51.2, 25.6, 4.4), voxel_size),
        ego_height=1.73,
        lidar_origin=(0.0, 0.0, 0.0),
        lidar_elevations=(-25.0, 3.0),
        stereo_focal=fx,
    )


def surround_rig(image_size: tuple[int, int], voxel_size: float) -> Rig:
    """Six cameras in the nuScenes layout (CAM_FRONT, FRONT_RIGHT, FRONT_LEFT, BACK, BACK_LEFT, BACK_RIGHT)
    over the Occ3D extent [−40, 40]² × [−1, 5.4] m; the ego origin is on the ground (nuScenes ego frame)."""
    size = _check_size(image_size)
    native_h, native_w = _NUSCENES_SIZE
    Ks, poses = [], []
    for _, yaw, position, focal in _NUSCENES_CAMERAS:
        Ks.append(_scaled_K(focal, focal, native_w / 2, native_h / 2, _NUSCENES_SIZE, size))
        poses.append(camera_from_ego(yaw, position))
    return Rig(
        name="surround",
        camera_names=tuple(c[0] for c in _NUSCENES_CAMERAS),
        K=torch.stack(Ks),
        cam_from_ego=torch.stack(poses),
        image_size=size,
        grid=GridSpec.from_extent((-40.0, -40.0, -1.0), (40.0, 40.0, 5.4), voxel_size),
        ego_height=0.0,
        lidar_origin=(0.94, 0.0, 1.84),
        lidar_elevations=(-30.0, 10.0),
        stereo_focal=_KITTI_K[0],
    )


def make_rig(name: str, image_size: tuple[int, int], voxel_size: float) -> Rig:
    """``mono`` or ``surround``."""
    if name == "mono":
        return mono_rig(image_size, voxel_size)
    if name == "surround":
        return surround_rig(image_size, voxel_size)
    raise ValueError(f"rig must be 'mono' or 'surround', got {name!r}")
