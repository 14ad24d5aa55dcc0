"""Visibility, lifting and warping against hand-placed cases and brute-force numpy references."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from occbench.geometry.grid import GridSpec
from occbench.geometry.lifting import hard_lift, lift_splat, roi_voxel_features, sample_image, udf_encoding, voxel_udf
from occbench.geometry.visibility import OCCLUDED, OUT_OF_VIEW, VISIBLE, voxel_visibility
from occbench.geometry.warping import inverse_warp

H = W = 8
F_PX = 4.0
# Ego x forward, y left, z up → OpenCV camera x right (−y), y down (−z), z forward (x).
R_CAM = [[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]]


def camera(batch: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
    K = torch.tensor([[F_PX, 0.0, W / 2], [0.0, F_PX, H / 2], [0.0, 0.0, 1.0]])
    T = torch.eye(4)
    T[:3, :3] = torch.tensor(R_CAM)
    return K.expand(batch, 3, 3).clone(), T.expand(batch, 4, 4).clone()


def np_project(p: np.ndarray, shift: float = 0.0) -> tuple[float, float, float]:
    """Hand projection of an ego point with the camera above (its x moved by ``shift``) → (u, v, depth)."""
    xc, yc, zc = -p[1] + shift, -p[2], p[0]
    return F_PX * xc / zc + W / 2, F_PX * yc / zc + H / 2, zc


def test_visibility_of_hand_placed_voxels():
    K, T = camera()
    depth = torch.full((1, H, W), 10.0)
    depth[0, 1, 6] = 0.0  # a pixel without depth
    # Pixel (row 1, col 6) centre (6.5, 1.5): ego point at depth 20 along it.
    no_depth = [20.0, -(6.5 - 4) / F_PX * 20, -(1.5 - 4) / F_PX * 20]
    points = torch.tensor([[
        [5.0, 0.0, 0.0],     # in front of the wall → visible
        [10.5, 0.0, 0.0],    # behind the wall but within θ_a = 1 → visible
        [11.0, 0.0, 0.0],    # exactly D + θ_a → occluded (strict inequality)
        [12.0, 0.3, 0.2],    # behind beyond θ_a → occluded
        [5.0, 10.0, 0.0],    # far to the left, outside the image → out of view
        [-5.0, 0.0, 0.0],    # behind the camera → out of view
        no_depth,            # lands on a pixel without depth → visible
    ]])
    vis = voxel_visibility(points, K, T, depth, theta_a=1.0)
    assert vis.dtype == torch.uint8
    assert vis[0].tolist() == [VISIBLE, VISIBLE, OCCLUDED, OCCLUDED, OUT_OF_VIEW, OUT_OF_VIEW, VISIBLE]
    vis = voxel_visibility(points, K, T, depth, theta_a=1.0, mode="oov_only")
    assert vis[0].tolist() == [VISIBLE] * 4 + [OUT_OF_VIEW] * 2 + [VISIBLE]
    with pytest.raises(ValueError, match="theta_a"):
        voxel_visibility(points, K, T, depth, theta_a=-0.5)


def test_udf_encoding_hand_computed():
    sig = lambda x: 1 / (1 + math.exp(-x))  # noqa: E731
    u = torch.tensor([0.0, 0.1, 0.5, 1.0, 1.0 + 1e-4, 3.0])
    got = udf_encoding(u, beta=10.0, radius=1.0)
    expected = [1.0, 2 - 2 * sig(1.0), 2 - 2 * sig(5.0), 2 - 2 * sig(10.0), 0.0, 0.0]
    np.testing.assert_allclose(got.numpy(), expected, rtol=1e-6, atol=1e-7)


def test_voxel_udf():
    K, T = camera()
    depth = torch.full((1, H, W), 10.0)
    depth[0, 4, 4] = 0.0
    points = torch.tensor([[[9.5, 0.2, 0.2], [12.0, 0.0, 0.3], [5.0, 10.0, 0.0], [7.0, 0.0, 0.0]]])
    # (7, 0, 0) projects to (4, 4): the pixel without depth.
    got = voxel_udf(points, K, T, depth, beta=10.0, radius=1.0)
    np.testing.assert_allclose(got[0].numpy(), [2 - 2 / (1 + math.exp(-5.0)), 0.0, 0.0, 0.0], rtol=1e-5)


def test_sample_image_nearest_and_bilinear():
    values = torch.arange(16.0).reshape(1, 1, 4, 4)  # a stride-2 map of the 8×8 image
    uv = torch.tensor([[[0.1, 0.1], [3.9, 1.0], [7.99, 7.99], [8.5, 2.0], [3.0, 3.0]]])
    near = sample_image(values, uv, (8, 8), mode="nearest")[0, 0]
    assert near.tolist() == [0.0, 1.0, 15.0, 0.0, 5.0]
    # Map pixel centres sit at image coordinates 1, 3, 5, 7: (3, 3) is exactly map pixel (1, 1).
    bil = sample_image(values, uv[:, 4:], (8, 8), mode="bilinear")[0, 0]
    assert bil.item() == pytest.approx(5.0)
    between = sample_image(values, torch.tensor([[[4.0, 3.0]]]), (8, 8), mode="bilinear")
    assert between.item() == pytest.approx(5.5)


GRID = GridSpec(origin=(2.0, -4.0, -2.0), voxel_size=1.0, shape=(6, 8, 4))
SHIFT = 1.5


def test_hard_lift_picks_the_projected_pixel():
    K, T = camera(batch=2)
    T[1, 0, 3] = SHIFT
    stride = 2
    feat = torch.arange(2 * 2 * 16, dtype=torch.float32).reshape(2, 2, 4, 4)
    out = hard_lift(feat, stride, GRID, K, T, (H, W))
    assert out.shape == (2, 2, *GRID.shape)
    hits = 0
    for bi, shift in enumerate((0.0, SHIFT)):
        for i, j, k in np.ndindex(*GRID.shape):
            p = np.array(GRID.origin) + (np.array([i, j, k]) + 0.5) * 1.0
            u, v, z = np_project(p, shift)
            if z > 0 and 0 <= u < W and 0 <= v < H:
                hits += 1
                expected = feat[bi, :, int(v // stride), int(u // stride)]
            else:
                expected = torch.zeros(2)
            torch.testing.assert_close(out[bi, :, i, j, k], expected)
    assert 0 < hits < 2 * GRID.num_voxels


def np_voxel_box(i: int, j: int, k: int, shift: float = 0.0) -> tuple[float, float, float, float, bool]:
    c = np.array(GRID.origin) + (np.array([i, j, k]) + 0.5)
    u, v, z = np_project(c, shift)
    in_view = z > 0 and 0 <= u < W and 0 <= v < H
    us, vs = [], []
    for dx in (-0.5, 0.5):
        for dy in (-0.5, 0.5):
            for dz in (-0.5, 0.5):
                cu, cv, cz = np_project(c + [dx, dy, dz], shift)
                if cz > 0:
                    us.append(cu)
                    vs.append(cv)
    return (min(max(min(us), 0), W), min(max(min(vs), 0), H), min(max(max(us), 0), W), min(max(max(vs), 0), H),
            in_view)


def test_roi_voxel_features_constant_and_ramp():
    K, T = camera(batch=2)
    T[1, 0, 3] = SHIFT  # the second camera sits elsewhere: its voxels must use its own projection
    stride = 2
    const = torch.full((2, 3, 4, 4), 3.0)
    out = roi_voxel_features(const, stride, GRID, K, T, (H, W), chunk_size=50)
    # A linear ramp equal to each map pixel's image u: pooling averages it to the box centre.
    ramp = ((torch.arange(4.0) + 0.5) * stride).expand(2, 1, 4, 4).contiguous()
    ramp_out = roi_voxel_features(ramp, stride, GRID, K, T, (H, W))
    checked = 0
    for bi, shift in enumerate((0.0, SHIFT)):
        for i, j, k in np.ndindex(*GRID.shape):
            u0, v0, u1, v1, in_view = np_voxel_box(i, j, k, shift)
            if not in_view:
                assert out[bi, :, i, j, k].abs().max() == 0
                continue
            torch.testing.assert_close(out[bi, :, i, j, k], torch.full((3,), 3.0))
            # Boxes whose samples stay between the outermost map-pixel centres see an exact ramp.
            if u0 >= 1.0 and u1 <= 7.0:
                checked += 1
                assert ramp_out[bi, 0, i, j, k].item() == pytest.approx((u0 + u1) / 2, abs=1e-4)
    assert checked > 0
    assert not torch.equal(out[0] > 0, out[1] > 0)


def test_lift_splat_one_hot_depth():
    K, T = camera()
    stride, h, w = 2, 4, 4
    centers = torch.tensor([1.0, 4.5, 7.5])
    feat = torch.zeros(1, 2, h, w)
    feat[0, :, 1, 3] = torch.tensor([2.0, -1.0])
    prob = torch.zeros(1, 3, h, w)
    prob[0, 1] = 1.0  # every pixel at 4.5 m
    out = lift_splat(feat, prob, centers, K, T, stride, GRID)
    # Map pixel (row 1, col 3) → image centre (7, 3); at 4.5 m: cam (3·4.5/4, −1·4.5/4, 4.5).
    xc, yc, zc = (7 - 4) * 4.5 / F_PX, (3 - 4) * 4.5 / F_PX, 4.5
    ego = np.array([zc, -xc, -yc])
    idx = tuple(np.floor(ego - np.array(GRID.origin)).astype(int))
    expected = torch.zeros_like(out)
    expected[0, :, idx[0], idx[1], idx[2]] = torch.tensor([2.0, -1.0])
    torch.testing.assert_close(out, expected)
    # Mean reduction: unit features everywhere average to exactly 1 in every voxel that was hit.
    ones = lift_splat(torch.ones(1, 1, h, w), prob, centers, K, T, stride, GRID, reduction="mean")
    hit = ones[0, 0] > 0
    assert hit.sum() > 1 and torch.allclose(ones[0, 0][hit], torch.ones(int(hit.sum())))
    # Sum reduction: the total is the number of frustum points at 4.5 m that fall inside the grid.
    inside = 0
    for r, c in np.ndindex(h, w):
        p = np.array([4.5, -((c + 0.5) * stride - 4) * 4.5 / F_PX, -((r + 0.5) * stride - 4) * 4.5 / F_PX])
        inside += bool(np.all((p >= np.array(GRID.origin)) & (p < np.array(GRID.upper))))
    total = lift_splat(torch.ones(1, 1, h, w), prob, centers, K, T, stride, GRID, bins_per_chunk=1).sum()
    assert 0 < inside < h * w and total.item() == pytest.approx(inside)


def test_inverse_warp_identity_and_translation():
    g = torch.Generator().manual_seed(0)
    K, _ = camera()
    src = torch.rand(1, 3, H, W, generator=g)
    depth = torch.full((1, H, W), 4.0)
    warped, valid = inverse_warp(src, depth, K, torch.eye(4)[None])
    torch.testing.assert_close(warped, src)
    assert valid.all()
    # Fronto-parallel plane at Z = 4 m, source camera 2 m to the left: x_src = x_tgt + 2 → a shift of
    # f·t/Z = 2 pixels, so target pixel u reads source pixel u + 2, valid while u + 2.5 < W.
    pose = torch.eye(4)[None]
    pose[0, 0, 3] = 2.0
    warped, valid = inverse_warp(src, depth, K, pose)
    torch.testing.assert_close(warped[..., : W - 2], src[..., 2:])
    assert valid[..., : W - 2].all() and not valid[..., W - 2:].any()
    # No depth and points behind the source camera are invalid.
    depth[0, 0, 0] = 0.0
    behind = torch.eye(4)[None]
    behind[0, 2, 3] = -5.0
    _, valid = inverse_warp(src, depth, K, torch.eye(4)[None])
    assert not valid[0, 0, 0, 0] and valid.sum() == H * W - 1
    _, valid = inverse_warp(src, depth, K, behind)
    assert not valid.any()


def test_lifting_and_warping_are_differentiable():
    K, T = camera()
    feat = torch.rand(1, 2, 4, 4, requires_grad=True)
    logits = torch.rand(1, 3, 4, 4, requires_grad=True)
    roi = roi_voxel_features(feat, 2, GRID, K, T, (H, W)).sum()
    splat = lift_splat(feat, logits.softmax(1), torch.tensor([3.0, 4.5, 6.0]), K, T, 2, GRID).sum()
    (roi + splat).backward()
    assert feat.grad.abs().sum() > 0 and logits.grad.abs().sum() > 0
    depth = torch.full((1, H, W), 4.0, requires_grad=True)
    pose = torch.eye(4)[None]
    pose[0, 0, 3] = 0.7
    src = torch.rand(1, 3, H, W, generator=torch.Generator().manual_seed(1))
    warped, valid = inverse_warp(src, depth, K, pose)
    (warped * valid).sum().backward()
    assert depth.grad.abs().sum() > 0
