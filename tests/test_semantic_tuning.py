"""Semantic tuning: checkpoint checks, what trains, binary occupancy unchanged, reload without the source."""

from __future__ import annotations

import lightning as L
import pytest
import torch

from occbench.errors import CheckpointError
from occbench.stages.semantic_tuning import SemanticTuningStage
from test_gaussian_stage import RESNET, FakeDataModule, make_batch, make_info, make_stage

OPTIM = {"lr": 1e-2, "weight_decay": 0.0, "warmup_iters": 0, "milestones": [], "gamma": 0.1}


@pytest.fixture()
def pretrained(tmp_path):
    """A pre-training checkpoint (ResNet input and supervision, 8-d features) saved the Lightning way.

    Depths of 1–6 m keep the Gaussians inside the fake 16 m grid."""
    stage = make_stage(**RESNET, depth_sup=["lidar"], depth_range=[1.0, 6.0])
    trainer = L.Trainer(max_steps=1, accelerator="cpu", logger=False, enable_checkpointing=False,
                        enable_progress_bar=False, enable_model_summary=False, limit_val_batches=0)
    trainer.fit(stage, datamodule=FakeDataModule())
    path = tmp_path / "pretrain.ckpt"
    trainer.save_checkpoint(path)
    return path


def density_and_labels(stage: SemanticTuningStage, batch: dict) -> tuple[torch.Tensor, torch.Tensor]:
    stage.eval()  # evaluation seeds each sample's reference points: the same points every call
    with torch.no_grad():
        density, _ = stage.voxelize(batch)
        labels = stage.predict_labels(batch)
    return density, labels


def test_checkpoint_of_another_stage_is_rejected(tmp_path):
    with pytest.raises(CheckpointError, match="model.pretrained_ckpt"):
        SemanticTuningStage(make_info(), str(tmp_path / "none.ckpt"), optim=OPTIM)
    other = tmp_path / "other.ckpt"
    torch.save({"state_dict": {"model.head.weight": torch.zeros(1)}, "hyper_parameters": {"lr": 1}}, other)
    with pytest.raises(ValueError, match="not a gaussian_pretrain checkpoint"):
        SemanticTuningStage(make_info(), str(other), optim=OPTIM)


@pytest.mark.parametrize("unfreeze", [False, True])
def test_only_the_head_and_optionally_the_last_feature_head_train(pretrained, unfreeze):
    stage = SemanticTuningStage(make_info(), str(pretrained), unfreeze_feature_head=unfreeze, optim=OPTIM)
    trainable = {n for n, p in stage.named_parameters() if p.requires_grad}
    expected = {n for n, _ in stage.head.named_parameters(prefix="head")}
    if unfreeze:
        expected |= {n for n, _ in stage.model.decoder.heads[-1].feature.named_parameters(
            prefix="model.decoder.heads.2.feature")}
    assert trainable == expected
    stage.train()
    assert not stage.model.training and stage.head.training


@pytest.mark.filterwarnings(r"ignore:You are trying to `self.log\(\)`")
def test_tuning_changes_semantics_but_not_binary_occupancy(pretrained):
    stage = SemanticTuningStage(make_info(), str(pretrained), unfreeze_feature_head=True, optim=OPTIM)
    batch = make_batch()
    density_before, labels_before = density_and_labels(stage, batch)
    feature_head = stage.model.decoder.heads[-1].feature.layers[-1].weight.detach().clone()
    optimizer = torch.optim.AdamW([p for p in stage.parameters() if p.requires_grad], lr=1e-2)
    stage.train()
    for step in range(3):
        train_batch = make_batch(seed=step)
        # Every voxel labelled (two classes): whichever voxels the Gaussians reach are supervised.
        train_batch["voxel_label"] = torch.full_like(train_batch["voxel_label"], 11)
        train_batch["voxel_label"][:, :8] = 4
        optimizer.zero_grad()
        loss = stage.training_step(train_batch, step)
        loss.backward()
        optimizer.step()
    stage.eval()
    density_after, labels_after = density_and_labels(stage, batch)
    assert not torch.equal(stage.model.decoder.heads[-1].feature.layers[-1].weight, feature_head)
    assert torch.equal(density_before, density_after)
    free = stage.info.free_index
    assert torch.equal(labels_before == free, labels_after == free)
    assert bool((labels_after != free).any())


def test_lightning_run_reports_miou_and_reloads_without_the_pretraining_file(pretrained, tmp_path):
    stage = SemanticTuningStage(make_info(), str(pretrained), optim=OPTIM)
    trainer = L.Trainer(max_epochs=1, accelerator="cpu", logger=False, enable_checkpointing=False,
                        enable_progress_bar=False, enable_model_summary=False)
    trainer.fit(stage, datamodule=FakeDataModule())
    assert {"train/loss", "train/ce", "train/lovasz", "val/iou", "val/miou"} <= set(trainer.callback_metrics)
    path = tmp_path / "tuning.ckpt"
    trainer.save_checkpoint(path)
    pretrained.unlink()
    reloaded = SemanticTuningStage.load_from_checkpoint(path, info=make_info())
    for (name, a), (_, b) in zip(stage.state_dict().items(), reloaded.state_dict().items(), strict=True):
        assert torch.equal(a, b), name
