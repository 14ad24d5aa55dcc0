"""The data-contract check and the batch collate."""

from __future__ import annotations

import pytest
import torch

from occbench.data.collate import collate
from occbench.data.contract import check_sample
from occbench.data.info import DatasetInfo
from occbench.geometry.grid import GridSpec

GRID = GridSpec((0.0, 0.0, 0.0), 1.0, (4, 3, 2))


def make_info(keys=frozenset()) -> DatasetInfo:
    return DatasetInfo(name="toy", grid=GRID, class_names=["empty", "a", "b"], class_frequencies=torch.ones(3),
                       metric="ssc", image_size=(8, 16), num_cameras=2, keys=frozenset(keys))


def make_sample() -> dict:
    eye = torch.eye(4).expand(2, 4, 4).clone()
    K = torch.tensor([[10.0, 0, 8], [0, 10.0, 4], [0, 0, 1]]).expand(2, 3, 3).clone()
    return {
        "img": torch.rand(2, 3, 8, 16), "img_prev": torch.rand(2, 3, 8, 16), "img_next": torch.rand(2, 3, 8, 16),
        "K": K, "cam_from_ego": eye.clone(), "prev_from_cur": eye.clone(), "next_from_cur": eye.clone(),
        "depth": torch.rand(2, 8, 16) * 10, "lidar_depth": torch.zeros(2, 8, 16),
        "teacher_feat": torch.rand(2, 5, 1, 1),
        "voxel_label": torch.tensor([0, 1, 2, 255]).repeat(6).reshape(4, 3, 2),
        "camera_mask": torch.ones(4, 3, 2, dtype=torch.bool),
        "visibility": torch.tensor([0, 1, 2]).repeat(8).reshape(4, 3, 2).to(torch.uint8),
        "meta": {"dataset": "toy", "sequence": "00", "frame_id": "000000", "grid": GRID.to_dict()},
    }


def test_valid_sample_passes():
    check_sample(make_sample(), make_info())
    sample = make_sample()
    check_sample(sample, make_info(sample.keys()))
    minimal = {k: sample[k] for k in ("img", "K", "cam_from_ego", "meta")}
    check_sample(minimal, make_info())


def _rotation_z(angle: float) -> torch.Tensor:
    c, s = torch.cos(torch.tensor(angle)), torch.sin(torch.tensor(angle))
    out = torch.eye(4)
    out[:2, :2] = torch.tensor([[c, -s], [s, c]])
    return out


@pytest.mark.parametrize(("key", "value", "message"), [
    ("img", torch.rand(1, 3, 8, 16), "shape"),
    ("img", torch.rand(2, 3, 8, 16).double(), "dtype"),
    ("img", torch.rand(2, 3, 8, 16) * 2, "[0, 1]"),
    ("img_next", torch.rand(2, 3, 16, 8), "shape"),
    ("K", torch.zeros(2, 3, 3), "intrinsics"),
    ("cam_from_ego", torch.diag(torch.tensor([2.0, 2.0, 2.0, 1.0])).expand(2, 4, 4), "rotation"),
    ("prev_from_cur", torch.zeros(2, 4, 4), "last row"),
    ("depth", -torch.ones(2, 8, 16), ">= 0"),
    ("lidar_depth", torch.full((2, 8, 16), float("nan")), "non-finite"),
    ("teacher_feat", torch.rand(2, 5, 32, 32), "larger"),
    ("voxel_label", torch.full((4, 3, 2), 3, dtype=torch.int64), "class ids"),
    ("voxel_label", torch.zeros(4, 3, 2, dtype=torch.int32), "dtype"),
    ("voxel_label", torch.zeros(4, 3, 3, dtype=torch.int64), "shape"),
    ("camera_mask", torch.ones(4, 3, 2), "dtype"),
    ("visibility", torch.full((4, 3, 2), 3, dtype=torch.uint8), "visible"),
    ("meta", {"dataset": "toy", "sequence": "00", "frame_id": "0"}, "grid"),
    ("meta", {"dataset": "toy", "sequence": "00", "frame_id": "0",
              "grid": GridSpec((0.0, 0.0, 0.0), 2.0, (4, 3, 2)).to_dict()}, "does not match"),
])
def test_bad_values_name_the_key(key, value, message):
    sample = make_sample()
    sample[key] = value
    with pytest.raises(ValueError, match=message) as error:
        check_sample(sample, make_info())
    assert repr(key) in str(error.value)


def test_valid_rotation_passes_and_key_set_is_checked():
    sample = make_sample()
    sample["cam_from_ego"] = torch.stack([_rotation_z(0.3), _rotation_z(-1.2)])
    check_sample(sample, make_info())
    for key, match in (("lidar_points", "not a data-contract key"), ("img", None)):
        broken = make_sample()
        if match:
            broken[key] = torch.zeros(1)
        else:
            del broken[key]
        with pytest.raises(ValueError, match=repr(key)):
            check_sample(broken, make_info())
    declared = make_info(set(make_sample()) - {"teacher_feat"})
    with pytest.raises(ValueError, match="'teacher_feat'.*does not declare"):
        check_sample(make_sample(), declared)
    with pytest.raises(ValueError, match="'teacher_feat'.*declares"):
        check_sample({k: v for k, v in make_sample().items() if k != "teacher_feat"}, make_info(make_sample().keys()))


def test_collate_stacks_and_lists_meta():
    a, b = make_sample(), make_sample()
    batch = collate([a, b])
    assert batch["img"].shape == (2, 2, 3, 8, 16)
    assert torch.equal(batch["voxel_label"][1], b["voxel_label"])
    assert batch["meta"] == [a["meta"], b["meta"]]
    with pytest.raises(ValueError, match="'img'"):
        collate([a, {**b, "img": torch.rand(2, 3, 4, 4)}])
    with pytest.raises(ValueError, match="depth"):
        collate([a, {k: v for k, v in b.items() if k != "depth"}])
    with pytest.raises(ValueError, match="empty"):
        collate([])
