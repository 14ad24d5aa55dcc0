"""Writers of tiny real-dataset trees in the exact official formats (for tests_real_*).

Bits are packed here by hand (byte ``f // 8``, bit ``7 - f % 8`` for flat voxel ``f = (x·256 + y)·32 + z``)
so that the loaders' ``np.unpackbits`` is checked against an independent encoder.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from PIL import Image

SK_SHAPE = (256, 256, 32)
SK_VOXELS = 256 * 256 * 32

# KITTI odometry calibration of sequences 04-10 (VoxFormer preprocess/data_odometry_calib/sequences/08).
P2_08 = np.array([[707.0912, 0.0, 601.8873, 46.88783], [0.0, 707.0912, 183.1104, 0.1178601],
                  [0.0, 0.0, 1.0, 0.006203223]])
TR_08 = np.array([
    [-1.857739385241e-03, -9.999659513510e-01, -8.039975204516e-03, -4.784029760483e-03],
    [-6.481465826011e-03, 8.051860151134e-03, -9.999466081774e-01, -7.337429464231e-02],
    [9.999773098287e-01, -1.805528627661e-03, -6.496203536139e-03, -3.339968064433e-01],
])

# Hand-set voxels: (x, y, z) -> raw SemanticKITTI id.
SK_RAW_VOXELS = {(1, 2, 3): 10, (255, 0, 31): 40, (10, 200, 5): 52, (5, 5, 5): 252, (128, 64, 16): 81, (0, 255, 0): 1}
SK_INVALID_VOXELS = [(0, 0, 1), (7, 9, 11)]


def flat_index(x: int, y: int, z: int, shape: tuple[int, int, int] = SK_SHAPE) -> int:
    return (x * shape[1] + y) * shape[2] + z


def pack_by_hand(voxels: list[tuple[int, int, int]], num_voxels: int = SK_VOXELS) -> bytes:
    buf = bytearray(num_voxels // 8)
    for voxel in voxels:
        f = flat_index(*voxel)
        buf[f // 8] |= 1 << (7 - f % 8)
    return bytes(buf)


def raw_label_bytes(raw: dict[tuple[int, int, int], int]) -> bytes:
    values = np.zeros(SK_VOXELS, dtype="<u2")
    for voxel, raw_id in raw.items():
        values[flat_index(*voxel)] = raw_id
    return values.tobytes()


def image_pattern(height: int, width: int, seed: int) -> np.ndarray:
    """A smooth, seed-dependent RGB image (PNG-friendly) with a known value at every pixel."""
    v, u = np.mgrid[0:height, 0:width]
    return np.stack([(u + seed * 7) % 256, (v * 3 + seed) % 256, (u + v + 50 * seed) % 256], -1).astype(np.uint8)


def poses_line(T: np.ndarray) -> str:
    return " ".join(f"{v:.9e}" for v in T[:3].ravel())


def kitti_pose(t: int) -> np.ndarray:
    """World ← camera-0 at frame ``t``: forward along z 0.8 m per frame with a slow yaw about y."""
    angle = 0.02 * t
    T = np.eye(4)
    T[:3, :3] = [[np.cos(angle), 0, np.sin(angle)], [0, 1, 0], [-np.sin(angle), 0, np.cos(angle)]]
    T[:3, 3] = [0.1 * t, 0.0, 0.8 * t]
    return T


def write_semantickitti(root: Path, image_hw: tuple[int, int] = (376, 1241)) -> dict:
    """``root/sequences/{00,08,11}`` and ``root/depth/sequences/...``: seq 00 frames 000000/000005 labelled
    (images 0..6, poses), seq 08 frame 000000 labelled (images 0, 1), seq 11 frame 000000 unlabelled."""
    height, width = image_hw
    frames = {"00": (["000000", "000005"], range(7), True), "08": (["000000"], range(2), True),
              "11": (["000000"], range(1), False)}
    for seq, (voxel_frames, image_frames, labelled) in frames.items():
        folder = root / "sequences" / seq
        (folder / "image_2").mkdir(parents=True)
        (folder / "voxels").mkdir()
        (folder / "velodyne").mkdir()
        (root / "depth" / "sequences" / seq).mkdir(parents=True)
        calib = [f"P{i}: " + " ".join(f"{v:.12e}" for v in P2_08.ravel()) for i in range(4)]
        calib.append("Tr: " + " ".join(f"{v:.12e}" for v in TR_08.ravel()))
        (folder / "calib.txt").write_text("\n".join(calib) + "\n")
        (folder / "poses.txt").write_text("\n".join(poses_line(kitti_pose(t)) for t in image_frames) + "\n")
        for t in image_frames:
            Image.fromarray(image_pattern(height, width, t)).save(folder / "image_2" / f"{t:06d}.png")
        for frame in voxel_frames:
            (folder / "voxels" / f"{frame}.bin").write_bytes(pack_by_hand(list(SK_RAW_VOXELS)))
            if labelled:
                (folder / "voxels" / f"{frame}.label").write_bytes(raw_label_bytes(SK_RAW_VOXELS))
                (folder / "voxels" / f"{frame}.invalid").write_bytes(pack_by_hand(SK_INVALID_VOXELS))
                (folder / "voxels" / f"{frame}.occluded").write_bytes(pack_by_hand([]))
            depth = np.full((height, width), 10.0, dtype=np.float32)
            depth[0, 0], depth[-1, -1] = 3.0, 7.5
            np.save(root / "depth" / "sequences" / seq / f"{frame}.npy", depth)
            points = np.array([[10.0, 0.0, 0.0, 0.5], [20.0, 2.0, -1.0, 0.1], [10.2, 0.0, 0.0, 0.3],
                               [-5.0, 0.0, 0.0, 0.2]], dtype=np.float32)
            points.tofile(folder / "velodyne" / f"{frame}.bin")
    return {"frames": frames, "image_hw": image_hw}


def sk_overrides(root: Path) -> list[str]:
    """Hydra overrides that point ``data=semantickitti`` at the tiny tree."""
    return [f"data.root={root}", "data.splits.train=[\"00\"]", "data.splits.val=[\"08\"]",
            "data.splits.test=[\"11\"]", "data.num_workers=0"]


def write_kitti360(root: Path) -> dict:
    """SSCBench layout: seq 00 (train, packed .invalid), 06 (val, unpacked .invalid), 09 (test, packed)."""
    packed = {"00": True, "06": False, "09": True}
    for seq, is_packed in packed.items():
        folder = root / "data_2d_raw" / f"2013_05_28_drive_00{seq}_sync"
        (folder / "image_00" / "data_rect").mkdir(parents=True)
        (folder / "voxels").mkdir()
        Image.fromarray(image_pattern(376, 1408, int(seq))).save(folder / "image_00" / "data_rect" / "000000.png")
        (folder / "voxels" / "000000.bin").write_bytes(pack_by_hand(list(SK_RAW_VOXELS)))
        (folder / "voxels" / "000000.label").write_bytes(raw_label_bytes(SK_RAW_VOXELS))
        invalid = SK_INVALID_VOXELS + [(1, 2, 3)]  # (1, 2, 3) is labelled: SSCBench never ignores labelled voxels
        if is_packed:
            (folder / "voxels" / "000000.invalid").write_bytes(pack_by_hand(invalid))
        else:
            mask = np.zeros(SK_VOXELS, dtype=np.uint8)
            for voxel in invalid:
                mask[flat_index(*voxel)] = 1
            mask.tofile(folder / "voxels" / "000000.invalid")
        (root / "depth" / folder.name).mkdir(parents=True)
        np.save(root / "depth" / folder.name / "000000.npy", np.full((376, 1408), 5.0, dtype=np.float32))
    return {"packed": packed}


# ---------------------------------------------------------------------------------------------- nuScenes

NUSC_CAMERAS = ("CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_FRONT_LEFT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_BACK_RIGHT")
NUSC_YAW = {"CAM_FRONT": 0.0, "CAM_FRONT_RIGHT": -55.0, "CAM_FRONT_LEFT": 55.0, "CAM_BACK": 180.0,
            "CAM_BACK_LEFT": 110.0, "CAM_BACK_RIGHT": -110.0}
NUSC_K = [[1266.4, 0.0, 816.3], [0.0, 1266.4, 491.5], [0.0, 0.0, 1.0]]
NUSC_CAM_T = [1.5, 0.0, 1.6]
NUSC_LIDAR_T = [0.9, 0.0, 1.8]
NUSC_LIDAR_YAW = 90.0   # LIDAR_TOP is mounted rotated about z in nuScenes


def yaw_matrix(degrees: float) -> np.ndarray:
    a = np.radians(degrees)
    return np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])


# Ego ← camera of a forward camera: camera z = ego x, camera x = −ego y, camera y = −ego z.
CAM_BASE = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def quaternion(R: np.ndarray) -> list[float]:
    """Rotation matrix → unit quaternion (w, x, y, z), for writing the tables."""
    trace = np.trace(R)
    if trace > 0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = [0.0] * 4
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    return [float(v) for v in q]


def ego_state(sample_index: int, offset_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Global ← ego rotation and translation at keyframe ``sample_index`` + ``offset_s`` seconds."""
    t = sample_index * 0.5 + offset_s
    return yaw_matrix(10.0 * t), np.array([100.0 + 8.0 * t, 50.0 + 1.0 * t, 0.0])


def nusc_scene_samples() -> dict[str, int]:
    return {"scene-0061": 3, "scene-0103": 2}   # mini_train / mini_val scenes of v1.0-mini


def write_nuscenes(root: Path, image_hw: tuple[int, int] = (900, 1600), feat_shape: tuple[int, int, int] = (8, 27, 48),
                   depth_hw: tuple[int, int] = (90, 160)) -> dict:
    """A v1.0-mini style table set nuscenes-devkit loads, samples/, LIDAR_TOP sweeps, Occ3D gts, GaussTR-layout
    teacher features (``root/featup``) and Metric3D depth (``root/metric3d``)."""
    height, width = image_hw
    tables: dict[str, list] = {name: [] for name in ("category", "attribute", "visibility", "instance",
                                                     "sample_annotation", "sensor", "calibrated_sensor", "ego_pose",
                                                     "log", "scene", "sample", "sample_data", "map")}
    tables["log"].append({"token": "log0", "logfile": "fixture", "vehicle": "n015", "date_captured": "2018-07-24",
                          "location": "singapore-onenorth"})
    (root / "maps").mkdir(parents=True)
    Image.fromarray(np.zeros((4, 4), dtype=np.uint8)).save(root / "maps" / "map0.png")
    tables["map"].append({"token": "map0", "log_tokens": ["log0"], "category": "semantic_prior",
                          "filename": "maps/map0.png"})
    channels = (*NUSC_CAMERAS, "LIDAR_TOP")
    for channel in channels:
        tables["sensor"].append({"token": f"sensor_{channel}", "channel": channel,
                                 "modality": "lidar" if channel == "LIDAR_TOP" else "camera"})
        if channel == "LIDAR_TOP":
            rotation, translation, K = yaw_matrix(NUSC_LIDAR_YAW), NUSC_LIDAR_T, []
        else:
            rotation, translation, K = yaw_matrix(NUSC_YAW[channel]) @ CAM_BASE, NUSC_CAM_T, NUSC_K
        tables["calibrated_sensor"].append({"token": f"cs_{channel}", "sensor_token": f"sensor_{channel}",
                                            "translation": list(translation), "rotation": quaternion(rotation),
                                            "camera_intrinsic": K})
    (root / "gts").mkdir()
    (root / "featup").mkdir()
    (root / "metric3d").mkdir()
    written = {"samples": {}, "labels": {}}
    rng = np.random.default_rng(0)
    for scene_index, (scene, count) in enumerate(nusc_scene_samples().items()):
        tokens = [f"{scene}_s{i}" for i in range(count)]
        tables["scene"].append({"token": f"tok_{scene}", "log_token": "log0", "nbr_samples": count,
                                "first_sample_token": tokens[0], "last_sample_token": tokens[-1], "name": scene,
                                "description": "fixture"})
        for i, token in enumerate(tokens):
            stamp = 1_532_402_927_000_000 + scene_index * 100_000_000 + i * 500_000
            tables["sample"].append({"token": token, "timestamp": stamp, "scene_token": f"tok_{scene}",
                                     "prev": tokens[i - 1] if i > 0 else "", "next": tokens[i + 1] if i + 1 < count
                                     else ""})
            written["samples"][token] = {"scene": scene, "index": i + 10 * scene_index}
            for c, channel in enumerate(channels):
                # Each sensor fires at its own time, so each sample_data has its own ego pose.
                offset = 0.0 if channel == "LIDAR_TOP" else 0.01 * (c + 1)
                R, t = ego_state(i + 10 * scene_index, offset)
                sd_token = f"{token}_{channel}"
                tables["ego_pose"].append({"token": f"ep_{sd_token}", "timestamp": stamp, "rotation": quaternion(R),
                                           "translation": t.tolist()})
                if channel == "LIDAR_TOP":
                    filename = f"samples/LIDAR_TOP/n015__LIDAR_TOP__{stamp}.pcd.bin"
                    points = np.array([[0.0, -10.0, 0.0, 1.0, 0.0], [3.0, -20.0, -1.0, 1.0, 1.0]], dtype=np.float32)
                    (root / filename).parent.mkdir(parents=True, exist_ok=True)
                    points.tofile(root / filename)
                    size = (0, 0)
                else:
                    filename = f"samples/{channel}/n015-2018-07-24-11-22-45+0800__{channel}__{stamp + c}.jpg"
                    (root / filename).parent.mkdir(parents=True, exist_ok=True)
                    Image.fromarray(image_pattern(height, width, i + c)).save(root / filename, quality=95)
                    stem = Path(filename).name.split(".")[0]
                    np.save(root / "featup" / f"{stem}.npy", rng.standard_normal(feat_shape).astype(np.float32))
                    np.save(root / "metric3d" / f"{stem}.npy", np.full(depth_hw, 4.0 + c, dtype=np.float32))
                    size = (height, width)
                tables["sample_data"].append({
                    "token": sd_token, "sample_token": token, "ego_pose_token": f"ep_{sd_token}",
                    "calibrated_sensor_token": f"cs_{channel}", "timestamp": stamp, "fileformat":
                    "pcd" if channel == "LIDAR_TOP" else "jpg", "is_key_frame": True, "height": size[0],
                    "width": size[1], "filename": filename, "prev": f"{tokens[i - 1]}_{channel}" if i > 0 else "",
                    "next": f"{tokens[i + 1]}_{channel}" if i + 1 < count else ""})
            semantics = np.full((200, 200, 16), 17, dtype=np.uint8)
            semantics[100, 100, 0] = 11
            semantics[3, 150, 7] = 4
            semantics[199, 0, 15] = 0
            mask_camera = np.zeros((200, 200, 16), dtype=np.uint8)
            mask_camera[90:110, 90:110, :4] = 1
            mask_camera[3, 150, 7] = 1
            mask_lidar = np.zeros((200, 200, 16), dtype=np.uint8)
            mask_lidar[100, 100, 0] = 1
            folder = root / "gts" / scene / token
            folder.mkdir(parents=True)
            np.savez_compressed(folder / "labels.npz", semantics=semantics, mask_lidar=mask_lidar,
                                mask_camera=mask_camera)
            written["labels"][token] = {"semantics": semantics, "mask_camera": mask_camera, "mask_lidar": mask_lidar}
    (root / "v1.0-mini").mkdir()
    for name, rows in tables.items():
        (root / "v1.0-mini" / f"{name}.json").write_text(json.dumps(rows))
    return written


def occ3d_overrides(root: Path) -> list[str]:
    return [f"data.root={root}", "data.version=v1.0-mini", f"data.teacher_feat_root={root / 'featup'}",
            f"data.depth_root={root / 'metric3d'}", "data.num_workers=0"]
