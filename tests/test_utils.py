import json
import os

import pytest
import torch
from omegaconf import OmegaConf

from occbench.stages.common import build_optimizer
from occbench.utils import atomic_write_json, config_hash


def test_atomic_write_json_replaces_whole_file_and_leaves_no_temp(tmp_path):
    path = tmp_path / "metrics.json"
    atomic_write_json(path, {"iou": torch.tensor(0.5), "nan": float("nan"), "per_class": torch.tensor([1.0, 2.0])})
    assert json.loads(path.read_text()) == {"iou": 0.5, "nan": None, "per_class": [1.0, 2.0]}
    atomic_write_json(path, {"iou": 0.25})
    assert json.loads(path.read_text()) == {"iou": 0.25}
    assert os.listdir(tmp_path) == ["metrics.json"]


def test_config_hash_ignores_run_only_keys_and_sees_the_rest():
    base = OmegaConf.create({"model": {"theta_a": 3.5}, "paths": {"output_dir": "/a"}, "seed": 0})
    moved = OmegaConf.create({"model": {"theta_a": 3.5}, "paths": {"output_dir": "/b"}, "seed": 0})
    changed = OmegaConf.create({"model": {"theta_a": 3.0}, "paths": {"output_dir": "/a"}, "seed": 0})
    assert config_hash(base) == config_hash(moved)
    assert config_hash(base) != config_hash(changed)


def test_schedule_warms_up_linearly_then_decays_at_milestones():
    param = torch.nn.Parameter(torch.zeros(1))
    optim = {"lr": 1.0, "weight_decay": 0.0, "warmup_iters": 4, "milestones": [2], "gamma": 0.1}
    config = build_optimizer([param], optim, steps_per_epoch=5)
    optimizer, scheduler = config["optimizer"], config["lr_scheduler"]["scheduler"]
    lrs = []
    for _ in range(12):
        lrs.append(optimizer.param_groups[0]["lr"])
        optimizer.step()
        scheduler.step()
    assert lrs[:4] == pytest.approx([0.25, 0.5, 0.75, 1.0])
    assert lrs[9] == pytest.approx(1.0) and lrs[10] == pytest.approx(0.1)


def test_schedule_refuses_a_fully_frozen_model():
    frozen = torch.nn.Parameter(torch.zeros(1), requires_grad=False)
    with pytest.raises(ValueError, match="no trainable parameters"):
        build_optimizer([frozen], {"lr": 1.0, "weight_decay": 0.0}, 1)
