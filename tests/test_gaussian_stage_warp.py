"""Acceptance of the warping loss on synthetic surround frames: ground-truth depth explains the motion.

The stage warps t−1 and t+1 into t with the rendered depth (``inverse_warp``) and scores them with the
Monodepth2 reprojection loss (per-pixel minimum, auto-masking). With the renderer's exact depth of a static
scene, unmasked pixels must be photometrically consistent; a depth off by ±20–25 % must not be.
"""

from __future__ import annotations

import pytest
import torch

from occbench.data.synthetic.generator import SyntheticConfig, generate_sample
from occbench.geometry.warping import inverse_warp
from occbench.losses.photometric import photometric_error, reprojection_loss


@pytest.fixture(scope="module")
def frames():
    config = SyntheticConfig(rig="surround", image_size=(96, 192), voxel_size=1.6, depth_noise="clean",
                             teacher_dim=0, dynamic=False, lidar_azimuths=256)
    sample, internals = generate_sample(config, "train", 1, extras=True)
    return sample, internals["gt_depth"][1]  # exact depth of frame t


def warp_losses(sample: dict, depth: torch.Tensor) -> tuple[float, float]:
    """Reprojection loss and the median per-pixel minimum error over the supervised pixels."""
    warped, valid = [], []
    for key, pose in (("img_prev", "prev_from_cur"), ("img_next", "next_from_cur")):
        img, ok = inverse_warp(sample[key], depth, sample["K"], sample[pose])
        warped.append(img)
        valid.append(ok)
    loss, mask = reprojection_loss(sample["img"], warped, [sample["img_prev"], sample["img_next"]], valid)
    errors = torch.cat([torch.where(ok, photometric_error(w, sample["img"]), torch.full_like(ok, 9.0, dtype=w.dtype))
                        for w, ok in zip(warped, valid, strict=True)], dim=1).min(dim=1, keepdim=True).values
    assert mask.float().mean() > 0.3  # most of the image is supervised
    return float(loss), float(errors[mask].median())


def test_ground_truth_depth_gives_near_zero_photometric_error_and_wrong_depth_a_larger_one(frames):
    sample, depth = frames
    loss, median = warp_losses(sample, depth)
    assert median < 0.01
    for factor in (0.8, 1.25):
        wrong_loss, wrong_median = warp_losses(sample, depth * factor)
        assert wrong_loss > 2 * loss
        assert wrong_median > 5 * median
