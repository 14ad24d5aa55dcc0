"""SSC and Occ3D metrics against numpy transcriptions of the official evaluators and hand-computed cases."""

from __future__ import annotations

import math
import os
import socket

import numpy as np
import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from occbench.metrics import Occ3DMetrics, SSCMetrics


def official_completion(preds, targets, invalids, n_classes):
    """SemanticKITTI API ``evaluate_completion.py`` + ``np_ioueval.iouEval(n, [])``, on train ids.

    Per frame: mask = (target != 255) & (invalid != 1); conf[pred, target] += 1 (rows = prediction).
    """
    conf = np.zeros((n_classes, n_classes), dtype=np.int64)
    for pred, target, invalid in zip(preds, targets, invalids, strict=True):
        pred, target, invalid = pred.reshape(-1), target.reshape(-1), invalid.reshape(-1)
        masks = np.ones_like(target, dtype=bool)
        masks[target == 255] = False
        masks[invalid == 1] = False
        np.add.at(conf, (pred[masks], target[masks]), 1)
    tp = np.diag(conf)
    fp = conf.sum(axis=1) - tp
    fn = conf.sum(axis=0) - tp
    class_jaccard = tp / (tp + fp + fn + 1e-15)
    epsilon = np.finfo(np.float32).eps
    with np.errstate(invalid="ignore"):
        completion = np.sum(conf[1:, 1:]) / (np.sum(conf) - conf[0, 0])
    return {
        "iou": completion,
        "precision": np.sum(conf[1:, 1:]) / (np.sum(conf[1:, :]) + epsilon),
        "recall": np.sum(conf[1:, 1:]) / (np.sum(conf[:, 1:]) + epsilon),
        "miou": class_jaccard[1:].mean(),
        "iou_per_class": class_jaccard,
    }


def official_occ3d(preds, targets, masks_camera, n_cl):
    """CVPR23-Occ ``Metric_mIoU(num_classes=18, use_image_mask=True)`` + GaussTR ``compute_occ_iou``."""
    hist = np.zeros((n_cl, n_cl))
    for pred, gt, mask in zip(preds, targets, masks_camera, strict=True):
        pred, gt = pred[mask].flatten(), gt[mask].flatten()
        k = (gt >= 0) & (gt < n_cl)
        counts = np.bincount(n_cl * gt[k].astype(int) + pred[k].astype(int), minlength=n_cl**2)
        hist += counts.reshape(n_cl, n_cl)
    with np.errstate(divide="ignore", invalid="ignore"):
        iou = np.diag(hist) / (hist.sum(1) + hist.sum(0) - np.diag(hist))
        free = n_cl - 1
        tp = hist[:free, :free].sum() + hist[free + 1 :, free + 1 :].sum()
        occ_iou = tp / (hist.sum() - hist[free, free])
        miou = np.nanmean(iou[: n_cl - 1])
    return {"miou": miou, "iou": occ_iou, "iou_per_class": iou}


def _assert_matches(ours: dict, ref: dict) -> None:
    assert set(ours) == set(ref)
    for key, value in ref.items():
        got = ours[key]
        assert got.dtype == torch.float32
        if key != "iou_per_class":
            assert got.ndim == 0
        np.testing.assert_allclose(got.numpy(), value, rtol=1e-6, atol=1e-7, err_msg=key)


def _random_ssc(rng, shape, num_classes, present):
    target = rng.choice(present, size=shape).astype(np.int64)
    target[rng.random(shape) < 0.1] = 255
    pred = rng.choice(present, size=shape).astype(np.int64)
    # Bias predictions towards the target so IoUs are not all tiny.
    agree = (rng.random(shape) < 0.5) & (target != 255)
    pred[agree] = target[agree]
    invalid = (rng.random(shape) < 0.2).astype(np.uint8)
    # Invalid voxels may carry any prediction, even 255: the official mask drops them first.
    pred[(invalid == 1) & (rng.random(shape) < 0.3)] = 255
    return pred, target, invalid


def test_ssc_hand_computed():
    # Kept (target, pred): (0,0) (0,1) (1,1) (1,1) (1,2) (2,0); voxel 6 has target 255, voxel 7 is masked.
    target = torch.tensor([0, 0, 1, 1, 1, 2, 255, 0]).view(1, 2, 2, 2)
    pred = torch.tensor([0, 1, 1, 1, 2, 0, 1, 2]).view(1, 2, 2, 2)
    mask = torch.tensor([True] * 7 + [False]).view(1, 2, 2, 2)
    metric = SSCMetrics(num_classes=4)
    metric.update(pred, target, mask)
    out = metric.compute()
    # class 0: TP 1, FP 1, FN 1; class 1: TP 2, FP 1, FN 1; class 2: TP 0, FP 1, FN 1; class 3 absent.
    np.testing.assert_allclose(out["iou_per_class"].numpy(), [1 / 3, 1 / 2, 0.0, 0.0], atol=1e-7)
    assert out["miou"].item() == pytest.approx((0.5 + 0 + 0) / 3, abs=1e-7)
    # Completion: both occupied 3, predicted occupied 4, target occupied 4, kept 6, empty-empty 1.
    assert out["iou"].item() == pytest.approx(3 / 5, abs=1e-7)
    assert out["precision"].item() == pytest.approx(3 / 4, abs=1e-6)
    assert out["recall"].item() == pytest.approx(3 / 4, abs=1e-6)
    expected_conf = torch.zeros(4, 4, dtype=torch.long)
    for t, p, n in [(0, 0, 1), (0, 1, 1), (1, 1, 2), (1, 2, 1), (2, 0, 1)]:
        expected_conf[t, p] = n
    assert torch.equal(metric.confmat, expected_conf)


def test_ssc_empty_prediction_on_objects_is_not_hidden():
    # Every target voxel is empty; predicting objects there must cost precision and class IoU.
    target = torch.zeros(1, 1, 1, 4, dtype=torch.long)
    pred = torch.tensor([0, 1, 1, 0]).view(1, 1, 1, 4)
    metric = SSCMetrics(num_classes=2)
    metric.update(pred, target)
    out = metric.compute()
    assert out["iou"].item() == 0.0
    assert out["precision"].item() == 0.0
    assert out["iou_per_class"][0].item() == pytest.approx(2 / 4)
    assert out["miou"].item() == 0.0


@pytest.mark.parametrize("seed", [0, 1])
def test_ssc_matches_official_random(seed):
    rng = np.random.default_rng(seed)
    num_classes = 20
    # Classes 5, 12 and 17 appear nowhere: they must count as 0 in the mean.
    present = [c for c in range(num_classes) if c not in (5, 12, 17)]
    frames = [_random_ssc(rng, (8, 6, 4), num_classes, present) for _ in range(6)]
    metric = SSCMetrics(num_classes=num_classes)
    for i in range(0, 6, 2):  # batches of 2 frames
        pred = torch.from_numpy(np.stack([f[0] for f in frames[i : i + 2]]))
        target = torch.from_numpy(np.stack([f[1] for f in frames[i : i + 2]]))
        mask = torch.from_numpy(np.stack([f[2] for f in frames[i : i + 2]]) == 0)
        metric.update(pred, target, mask)
    ref = official_completion([f[0] for f in frames], [f[1] for f in frames], [f[2] for f in frames], 20)
    out = metric.compute()
    _assert_matches(out, ref)
    assert out["iou_per_class"][[5, 12, 17]].eq(0).all()


def test_ssc_accumulation_equals_one_batch_and_dtypes():
    rng = np.random.default_rng(3)
    frames = [_random_ssc(rng, (5, 4, 3), 6, list(range(6))) for _ in range(5)]
    preds = np.stack([f[0] for f in frames])
    targets = np.stack([f[1] for f in frames])
    masks = np.stack([f[2] for f in frames]) == 0
    one = SSCMetrics(num_classes=6)
    one.update(torch.from_numpy(preds), torch.from_numpy(targets), torch.from_numpy(masks))
    many = SSCMetrics(num_classes=6)
    for b in range(5):
        # uint8 labels, as stored on disk, must give the same counts as int64.
        p = torch.from_numpy(preds[b : b + 1]).to(torch.uint8)
        t = torch.from_numpy(targets[b : b + 1]).to(torch.uint8)
        many.update(p, t, torch.from_numpy(masks[b : b + 1]))
    assert torch.equal(one.confmat, many.confmat)
    for key, value in one.compute().items():
        torch.testing.assert_close(many.compute()[key], value)
    many.reset()
    assert many.confmat.sum() == 0


def test_ssc_without_mask_and_nonzero_empty_index():
    rng = np.random.default_rng(4)
    pred, target, _ = _random_ssc(rng, (2, 6, 5, 4), 5, list(range(5)))
    pred[pred == 255] = 0
    # Relabel so that the empty class is 4: the metric must equal the official one on the swapped labels.
    swap = np.array([4, 1, 2, 3, 0])
    pred_s = swap[pred]
    target_s = np.where(target == 255, 255, swap[np.minimum(target, 4)])
    metric = SSCMetrics(num_classes=5, empty_index=4)
    metric.update(torch.from_numpy(pred_s), torch.from_numpy(target_s))
    ref = official_completion([pred], [target], [np.zeros_like(pred)], 5)
    out = metric.compute()
    ref["iou_per_class"] = ref["iou_per_class"][swap]
    _assert_matches(out, ref)


def test_ssc_full_grid_counts():
    # Two full SemanticKITTI grids in one update (several bincount chunks).
    gen = torch.Generator().manual_seed(0)
    target = torch.randint(0, 20, (2, 256, 256, 32), generator=gen)
    target[:, :, :, :4] = 255
    pred = torch.randint(0, 20, (2, 256, 256, 32), generator=gen)
    metric = SSCMetrics(num_classes=20)
    metric.update(pred, target)
    assert metric.confmat.sum().item() == 2 * 256 * 256 * 28
    assert torch.equal(metric.confmat.sum(1), torch.bincount(target[target != 255], minlength=20))


def test_ssc_rejects_invalid_inputs():
    metric = SSCMetrics(num_classes=3)
    target = torch.zeros(1, 2, 2, 2, dtype=torch.long)
    pred = torch.zeros(1, 2, 2, 2, dtype=torch.long)
    bad = pred.clone()
    bad[0, 0, 0, 0] = 255
    with pytest.raises(ValueError, match="pred must be class ids"):
        metric.update(bad, target)
    assert metric.confmat.sum() == 0
    # The same prediction on a masked-out voxel is not evaluated, as in the official script.
    mask = torch.ones_like(target, dtype=torch.bool)
    mask[0, 0, 0, 0] = False
    metric.update(bad, target, mask)
    assert metric.confmat.sum() == 7
    with pytest.raises(ValueError, match="target must be class ids"):
        metric.update(pred, torch.full_like(target, 7))
    with pytest.raises(ValueError, match="shape"):
        metric.update(pred, target[..., :1])
    with pytest.raises(ValueError, match="integer"):
        metric.update(pred.float(), target)
    with pytest.raises(ValueError, match="bool"):
        metric.update(pred, target, mask.long())
    with pytest.raises(ValueError, match="ignore_index"):
        SSCMetrics(num_classes=3, ignore_index=0)
    with pytest.raises(ValueError, match="empty_index"):
        SSCMetrics(num_classes=3, empty_index=3)


def test_occ3d_hand_computed():
    # Kept (target, pred): (0,0) (1,1) (1,3) (3,3) (3,1) (1,0); voxel 5 has target 255, voxel 6 is unseen.
    target = torch.tensor([0, 1, 1, 3, 3, 255, 2, 1]).view(1, 2, 2, 2)
    pred = torch.tensor([0, 1, 3, 3, 1, 0, 2, 0]).view(1, 2, 2, 2)
    camera_mask = torch.tensor([True] * 6 + [False, True]).view(1, 2, 2, 2)
    metric = Occ3DMetrics(num_classes=4, free_index=3)
    metric.update(pred, target, camera_mask)
    out = metric.compute()
    # class 0: TP 1 FP 1 FN 0; class 1: TP 1 FP 1 FN 2; class 2: no union -> NaN; free: TP 1 FP 1 FN 1.
    iou = out["iou_per_class"].numpy()
    np.testing.assert_allclose(iou[[0, 1, 3]], [1 / 2, 1 / 4, 1 / 3], atol=1e-7)
    assert math.isnan(iou[2])
    assert out["miou"].item() == pytest.approx((0.5 + 0.25) / 2, abs=1e-7)
    # Occupied = not free: both occupied (0,0) (1,1) (1,0) = 3; kept 6 minus free-free 1.
    assert out["iou"].item() == pytest.approx(3 / 5, abs=1e-7)


@pytest.mark.parametrize("seed", [0, 1])
def test_occ3d_matches_official_random(seed):
    rng = np.random.default_rng(seed)
    n = 18
    present = [c for c in range(n) if c not in (0, 12)]  # "others" and "other_flat" absent -> NaN
    preds, targets, masks = [], [], []
    for _ in range(6):
        target = rng.choice(present, size=(10, 10, 4)).astype(np.int64)
        target[rng.random(target.shape) < 0.05] = 255
        pred = rng.choice(present, size=target.shape).astype(np.int64)
        agree = (rng.random(target.shape) < 0.5) & (target != 255)
        pred[agree] = target[agree]
        preds.append(pred)
        targets.append(target)
        masks.append(rng.random(target.shape) < 0.6)
    metric = Occ3DMetrics()
    for i in range(0, 6, 3):
        metric.update(
            torch.from_numpy(np.stack(preds[i : i + 3])),
            torch.from_numpy(np.stack(targets[i : i + 3])),
            torch.from_numpy(np.stack(masks[i : i + 3])),
        )
    out = metric.compute()
    _assert_matches(out, official_occ3d(preds, targets, masks, n))
    assert torch.isnan(out["iou_per_class"][[0, 12]]).all()
    assert not torch.isnan(out["miou"])


def test_occ3d_accumulation_equals_one_batch():
    gen = torch.Generator().manual_seed(5)
    pred = torch.randint(0, 18, (4, 20, 20, 4), generator=gen).to(torch.uint8)
    target = torch.randint(0, 18, (4, 20, 20, 4), generator=gen).to(torch.uint8)
    mask = torch.rand(4, 20, 20, 4, generator=gen) < 0.3
    one = Occ3DMetrics()
    one.update(pred, target, mask)
    many = Occ3DMetrics()
    for b in range(4):
        many.update(pred[b : b + 1], target[b : b + 1], mask[b : b + 1])
    assert torch.equal(one.confmat, many.confmat)
    torch.testing.assert_close(one.compute(), many.compute(), equal_nan=True)


def test_occ3d_rejects_invalid_inputs():
    metric = Occ3DMetrics()
    target = torch.zeros(1, 2, 2, 2, dtype=torch.long)
    mask = torch.ones(1, 2, 2, 2, dtype=torch.bool)
    with pytest.raises(ValueError, match="pred must be class ids"):
        metric.update(torch.full_like(target, 255), target, mask)
    with pytest.raises(ValueError, match="camera_mask must be bool"):
        metric.update(target, target, mask.to(torch.uint8))
    with pytest.raises(ValueError, match="shape"):
        metric.update(target, target, mask[..., :1])
    with pytest.raises(ValueError, match="free_index"):
        Occ3DMetrics(num_classes=18, free_index=18)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ddp_worker(rank: int, port: int, world: int, results) -> None:
    os.environ["MASTER_ADDR"] = "127.0.0.1"
    os.environ["MASTER_PORT"] = str(port)
    torch.set_num_threads(1)
    dist.init_process_group("gloo", rank=rank, world_size=world)
    gen = torch.Generator().manual_seed(rank)
    ssc, occ = SSCMetrics(num_classes=5), Occ3DMetrics(num_classes=5, free_index=4)
    pred = torch.randint(0, 5, (2, 6, 6, 3), generator=gen)
    target = torch.randint(0, 5, (2, 6, 6, 3), generator=gen)
    mask = torch.rand(2, 6, 6, 3, generator=gen) < 0.7
    ssc.update(pred, target, mask)
    occ.update(pred, target, mask)
    results[rank] = (ssc.compute(), occ.compute())
    dist.destroy_process_group()


def test_ddp_sync_equals_single_process():
    world = 2
    manager = mp.Manager()
    results = manager.dict()
    mp.start_processes(_ddp_worker, args=(_free_port(), world, results), nprocs=world, start_method="fork")
    ssc, occ = SSCMetrics(num_classes=5), Occ3DMetrics(num_classes=5, free_index=4)
    for rank in range(world):
        gen = torch.Generator().manual_seed(rank)
        pred = torch.randint(0, 5, (2, 6, 6, 3), generator=gen)
        target = torch.randint(0, 5, (2, 6, 6, 3), generator=gen)
        mask = torch.rand(2, 6, 6, 3, generator=gen) < 0.7
        ssc.update(pred, target, mask)
        occ.update(pred, target, mask)
    for rank in range(world):
        got_ssc, got_occ = results[rank]
        torch.testing.assert_close(got_ssc, ssc.compute())
        torch.testing.assert_close(got_occ, occ.compute(), equal_nan=True)
