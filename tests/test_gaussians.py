"""occbench.gaussians against independent references: loop renderers, dense voxel sums, closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from occbench.gaussians import (
    covariance,
    gsplat_available,
    quat_to_rotmat,
    rasterize,
    rasterize_dense_reference,
    voxelize,
    voxelize_loop_reference,
)
from occbench.gaussians.voxelize import box_index_ranges
from occbench.geometry.grid import GridSpec

F64 = torch.float64


# ----------------------------------------------------------------------------------------------------------
# Independent references
# ----------------------------------------------------------------------------------------------------------

def rodrigues(q: np.ndarray) -> np.ndarray:
    """Rotation of a (w, x, y, z) quaternion via axis-angle (a different route than the product formula)."""
    q = q / np.linalg.norm(q)
    angle = 2 * math.acos(max(-1.0, min(1.0, q[0])))
    axis = q[1:] / max(np.linalg.norm(q[1:]), 1e-300)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def rotmat_torch(q: torch.Tensor) -> torch.Tensor:
    """Rodrigues in torch scalars, so the brute-force renderer is differentiable w.r.t. quats."""
    q = q / q.norm()
    half = torch.atan2(q[1:].norm(), q[0])
    axis = q[1:] / q[1:].norm()
    zero = torch.zeros((), dtype=q.dtype)
    k = torch.stack([torch.stack([zero, -axis[2], axis[1]]), torch.stack([axis[2], zero, -axis[0]]),
                     torch.stack([-axis[1], axis[0], zero])])
    angle = 2 * half
    return torch.eye(3, dtype=q.dtype) + torch.sin(angle) * k + (1 - torch.cos(angle)) * k @ k


def val(t: torch.Tensor) -> float:
    return float(t.detach())


def brute_force_render(means, quats, scales, opacities, colors, viewmats, Ks, width, height,
                       near=0.01, far=1e10, eps2d=0.3, tile=16, radius_rule="per_axis"):
    """Per camera, per pixel, per Gaussian transcription of gsplat's classic rasterizer (RGB+D): radii per
    axis with the opacity-aware extent of gsplat's CUDA projection (90d7b4b), or gsplat 1.4's 3·sqrt(λmax)."""
    out_c, out_d, out_a = [], [], []
    for cam in range(viewmats.shape[0]):
        rv, tv, K = viewmats[cam, :3, :3], viewmats[cam, :3, 3], Ks[cam]
        fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
        splats = []
        for g in range(means.shape[0]):
            p = rv @ means[g] + tv
            x, y, z = p[0], p[1], p[2]
            if not (near < val(z) < far):
                continue
            r = rotmat_torch(quats[g])
            cov = rv @ (r @ torch.diag(scales[g] ** 2) @ r.T) @ rv.T
            limx_neg, limx_pos = cx / fx + 0.3 * 0.5 * width / fx, (width - cx) / fx + 0.3 * 0.5 * width / fx
            limy_neg, limy_pos = cy / fy + 0.3 * 0.5 * height / fy, (height - cy) / fy + 0.3 * 0.5 * height / fy
            jx = z * torch.clamp(x / z, -limx_neg, limx_pos)
            jy = z * torch.clamp(y / z, -limy_neg, limy_pos)
            zero = torch.zeros((), dtype=z.dtype)
            jac = torch.stack([torch.stack([fx / z, zero, -fx * jx / z**2]),
                               torch.stack([zero, fy / z, -fy * jy / z**2])])
            cov2 = jac @ cov @ jac.T + eps2d * torch.eye(2, dtype=z.dtype)
            det = val(torch.linalg.det(cov2))
            if det <= 0:
                continue
            if radius_rule == "per_axis":
                if val(opacities[g]) < 1 / 255:
                    continue
                extend = min(3.33, math.sqrt(2 * math.log(255 * val(opacities[g]))))
                rx, ry = (math.ceil(extend * math.sqrt(val(cov2[i, i]))) for i in (0, 1))
            else:
                b = 0.5 * val(cov2[0, 0] + cov2[1, 1])
                rx = ry = math.ceil(3 * math.sqrt(b + math.sqrt(max(b * b - det, 0.01))))
            u, v = fx * x / z + cx, fy * y / z + cy
            if val(u) + rx <= 0 or val(u) - rx >= width or val(v) + ry <= 0 or val(v) - ry >= height:
                continue
            nx, ny = -(-width // tile), -(-height // tile)
            tiles = (min(max(math.floor(val(u) / tile - rx / tile), 0), nx),
                     min(max(math.ceil(val(u) / tile + rx / tile), 0), nx),
                     min(max(math.floor(val(v) / tile - ry / tile), 0), ny),
                     min(max(math.ceil(val(v) / tile + ry / tile), 0), ny))
            splats.append((val(z), g, torch.stack([u, v]), torch.linalg.inv(cov2), z, tiles))
        splats.sort(key=lambda s: (s[0], s[1]))
        img_c, img_d, img_a = [], [], []
        for row in range(height):
            for col in range(width):
                trans = torch.ones((), dtype=means.dtype)
                acc = torch.zeros(colors.shape[1], dtype=means.dtype)
                dep = torch.zeros((), dtype=means.dtype)
                for _, g, m2, prec, z, (tx0, tx1, ty0, ty1) in splats:
                    if not (tx0 <= col // tile < tx1 and ty0 <= row // tile < ty1):
                        continue
                    delta = m2 - torch.tensor([col + 0.5, row + 0.5], dtype=means.dtype)
                    sigma = 0.5 * delta @ prec @ delta
                    alpha = torch.clamp(opacities[g] * torch.exp(-sigma), max=0.99)
                    if val(sigma) < 0 or val(alpha) < 1 / 255:
                        continue
                    nxt = trans * (1 - alpha)
                    if val(nxt) <= 1e-4:
                        break
                    acc = acc + alpha * trans * colors[g]
                    dep = dep + alpha * trans * z
                    trans = nxt
                img_c.append(acc)
                img_d.append(dep)
                img_a.append(1 - trans)
        out_c.append(torch.stack(img_c).reshape(height, width, -1))
        out_d.append(torch.stack(img_d).reshape(height, width))
        out_a.append(torch.stack(img_a).reshape(height, width))
    return torch.stack(out_c), torch.stack(out_d), torch.stack(out_a)


def look_at(eye, target) -> torch.Tensor:
    """World → camera (OpenCV) matrix of a camera at ``eye`` looking at ``target`` (world z up)."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    fwd = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(fwd, right)
    rot = np.stack([right, down, fwd])
    view = np.eye(4)
    view[:3, :3], view[:3, 3] = rot, -rot @ eye
    return torch.tensor(view, dtype=F64)


def random_scene(seed: int, n: int = 20, cams: int = 3, width: int = 20, height: int = 16, dim: int = 3):
    gen = torch.Generator().manual_seed(seed)
    means = torch.randn(n, 3, generator=gen, dtype=F64) * torch.tensor([1.5, 1.5, 0.8], dtype=F64)
    quats = torch.randn(n, 4, generator=gen, dtype=F64)
    scales = torch.rand(n, 3, generator=gen, dtype=F64) * 0.5 + 0.05
    opacities = torch.rand(n, generator=gen, dtype=F64) * 0.9 + 0.1
    # Large opaque ones near the centre so that early termination happens.
    opacities[: n // 2] = 0.995
    scales[: n // 2] += 0.3
    means[: n // 2] *= 0.3
    colors = torch.rand(n, dim, generator=gen, dtype=F64)
    eyes = [(-6.0, 0.3, 0.5), (0.2, -5.0, 1.0), (4.0, 4.0, -0.5), (0.5, 0.0, 0.2)][:cams]
    viewmats = torch.stack([look_at(e, (0.0, 0.0, 0.0)) for e in eyes])
    Ks = torch.tensor([[18.0, 0, width / 2 + 0.3], [0, 17.0, height / 2 - 0.4], [0, 0, 1]], dtype=F64)
    return means, quats, scales, opacities, colors, viewmats, Ks.repeat(cams, 1, 1), width, height


# ----------------------------------------------------------------------------------------------------------
# Covariance and rotations
# ----------------------------------------------------------------------------------------------------------

def test_quat_to_rotmat_matches_rodrigues():
    q = torch.randn(16, 4, generator=torch.Generator().manual_seed(0), dtype=F64)
    expected = np.stack([rodrigues(x) for x in q.numpy()])
    np.testing.assert_allclose(quat_to_rotmat(q).numpy(), expected, atol=1e-12)


def test_covariance_closed_form_rotation_about_z():
    theta, s = 0.7, np.array([0.5, 1.5, 2.0])
    quat = torch.tensor([[math.cos(theta / 2), 0, 0, math.sin(theta / 2)]], dtype=F64) * 3.0  # unnormalised
    rz = np.array([[math.cos(theta), -math.sin(theta), 0], [math.sin(theta), math.cos(theta), 0], [0, 0, 1]])
    expected = rz @ np.diag(s**2) @ rz.T
    np.testing.assert_allclose(covariance(torch.tensor(s[None]), quat)[0].numpy(), expected, atol=1e-12)


def test_shape_errors():
    with pytest.raises(ValueError):
        covariance(torch.ones(3, 3), torch.ones(2, 4))
    scene = random_scene(0)
    with pytest.raises(ValueError):
        rasterize(scene[0][:, :2], *scene[1:], backend="torch")
    with pytest.raises(ValueError):
        voxelize(torch.zeros(2, 3), torch.eye(3).repeat(3, 1, 1), torch.ones(2), torch.ones(2, 1),
                 GridSpec((0, 0, 0), 1.0, (2, 2, 2)))


# ----------------------------------------------------------------------------------------------------------
# Renderer
# ----------------------------------------------------------------------------------------------------------

@pytest.mark.parametrize(("seed", "tile", "radius_rule"), [(0, 16, "per_axis"), (1, 4, "per_axis"),
                                                          (2, 8, "max_eigen")])
def test_rasterize_matches_brute_force(seed, tile, radius_rule):
    scene = random_scene(seed)
    with torch.no_grad():
        got = rasterize(*scene, backend="torch", tile_size=tile, max_pairs_per_chunk=3000, radius_rule=radius_rule)
        ref = brute_force_render(*scene, tile=tile, radius_rule=radius_rule)
    for a, b in zip(got, ref, strict=True):
        assert a.shape == b.shape
        torch.testing.assert_close(a, b, atol=1e-10, rtol=1e-9)
    assert ref[2].max() > 0.99 and (ref[2] == 0).any()  # opaque pixels and empty pixels both occur


def test_early_termination_is_exclusive():
    # Three Gaussians straight ahead of the camera; the centre pixel sees their peaks (σ = 0).
    K = torch.tensor([[[20.0, 0, 4.5], [0, 20.0, 3.5], [0, 0, 1]]], dtype=F64)
    view = torch.eye(4, dtype=F64)[None]
    means = torch.tensor([[0, 0, 2.0], [0, 0, 3.0], [0, 0, 4.0]], dtype=F64)
    quats = torch.tensor([[1.0, 0, 0, 0]], dtype=F64).repeat(3, 1)
    scales = torch.full((3, 3), 0.3, dtype=F64)
    colors = torch.eye(3, dtype=F64)
    for opac, expected_color, expected_t in [
        ((0.99, 0.9, 0.99), (0.99, 0.01 * 0.9, 0.0), 0.01 * 0.1),  # 3rd would reach 1e-5: not composited
        ((0.995, 0.98, 0.6), (0.99, 0.0098, 0.0), 2e-4),  # α clamped at 0.99; the 3rd would reach 8e-5
        ((0.9, 0.9, 0.9), (0.9, 0.09, 0.009), 1e-3),  # T = 1e-3 stays above the threshold
    ]:
        color, depth, alpha = rasterize(means, quats, scales, torch.tensor(opac, dtype=F64), colors, view, K,
                                        9, 7, backend="torch")
        np.testing.assert_allclose(color[0, 3, 4].numpy(), expected_color, atol=1e-12)
        np.testing.assert_allclose(float(alpha[0, 3, 4]), 1 - expected_t, atol=1e-12)
        np.testing.assert_allclose(float(depth[0, 3, 4]), float(color[0, 3, 4] @ means[:, 2]), atol=1e-12)


def test_single_isotropic_gaussian_analytic():
    f, d, s, o = 30.0, 5.0, 0.4, 0.8
    K = torch.tensor([[[f, 0, 8.5], [0, f, 6.5], [0, 0, 1]]], dtype=F64)
    args = (torch.tensor([[0, 0, d]], dtype=F64), torch.tensor([[1.0, 0, 0, 0]], dtype=F64),
            torch.full((1, 3), s, dtype=F64), torch.tensor([o], dtype=F64), torch.ones(1, 1, dtype=F64),
            torch.eye(4, dtype=F64)[None], K, 17, 13)
    color, depth, alpha = rasterize(*args, backend="torch")
    var = (f * s / d) ** 2 + 0.3  # EWA at the optical axis plus the 0.3 px² blur
    assert float(alpha[0, 6, 8]) == pytest.approx(o, abs=1e-12)
    assert float(alpha[0, 6, 10]) == pytest.approx(o * math.exp(-0.5 * 4 / var), abs=1e-12)
    assert float(alpha[0, 8, 9]) == pytest.approx(o * math.exp(-0.5 * 5 / var), abs=1e-12)
    assert float(depth[0, 6, 8]) == pytest.approx(o * d, abs=1e-12)
    torch.testing.assert_close(color[..., 0], alpha)
    # Behind the camera or closer than the near plane: culled.
    for z in (-d, 0.005):
        behind = rasterize(torch.tensor([[0, 0, z]], dtype=F64), *args[1:], backend="torch")
        assert behind[2].abs().max() == 0


def test_chunking_does_not_change_values_or_gradients():
    scene = list(random_scene(3, n=30, width=24, height=18))
    outs = []
    for pairs in (1 << 20, 700, 1):
        params = [t.clone().requires_grad_() for t in scene[:5]]
        color, depth, alpha = rasterize(*params, *scene[5:], backend="torch", tile_size=8, max_pairs_per_chunk=pairs)
        (color.square().sum() + 0.1 * depth.sum() + alpha.sum()).backward()
        outs.append([color, depth, alpha] + [p.grad for p in params])
    for other in outs[1:]:
        for a, b in zip(outs[0], other, strict=True):
            torch.testing.assert_close(a, b, atol=1e-12, rtol=1e-10)


@pytest.mark.parametrize("compiled", [False, pytest.param(True, marks=pytest.mark.slow)])
def test_gradients_match_brute_force_autograd(compiled):
    """Values and gradients of the eager and the ``torch.compile`` tile kernels (slow: inductor compiles the
    forward and the backward, ~30 s on an idle 2-core machine) against autograd through the brute force."""
    means, quats, scales, opac, colors, view, K, _, _ = random_scene(4, n=6, cams=1)
    means = means * 0.5
    width, height = 10, 8
    grads, images = [], []
    for fn in (lambda *a: rasterize(*a, backend="torch", tile_size=4, compiled=compiled),
               lambda *a: brute_force_render(*a, tile=4)):
        params = [t.clone().requires_grad_() for t in (means, quats, scales, opac, colors)]
        color, depth, alpha = fn(*params, view, K, width, height)
        weight = torch.linspace(0.5, 1.5, color.numel(), dtype=F64).reshape(color.shape)
        ((color * weight).sum() + 0.2 * depth.sum() + alpha.square().sum()).backward()
        grads.append([p.grad for p in params])
        images.append([color, depth, alpha])
    for a, b in zip(*images, strict=True):
        torch.testing.assert_close(a, b, atol=1e-12, rtol=1e-10)
    for name, a, b in zip(("means", "quats", "scales", "opacities", "colors"), *grads, strict=True):
        assert torch.isfinite(a).all(), name
        assert a.abs().sum() > 0, name
        torch.testing.assert_close(a, b, atol=1e-9, rtol=1e-7, msg=name)


def test_dense_reference_matches_tiled_renderer():
    scene = random_scene(5, n=40, width=37, height=29)
    got = rasterize(*scene, backend="torch", tile_size=8, max_pairs_per_chunk=5000)
    ref = rasterize_dense_reference(*scene, tile_size=8, pixel_chunk=100)
    for a, b in zip(got, ref, strict=True):
        torch.testing.assert_close(a, b, atol=1e-12, rtol=1e-10)


def test_backend_selection():
    scene = random_scene(6, n=4)
    if not (torch.cuda.is_available() and gsplat_available()):
        with pytest.raises(RuntimeError, match="gsplat"):
            rasterize(*scene, backend="gsplat")
    auto = rasterize(*scene, backend="auto")
    torch.testing.assert_close(auto[2], rasterize(*scene, backend="torch")[2])
    with pytest.raises(ValueError):
        rasterize(*scene, backend="cuda")


@pytest.mark.skipif(not (torch.cuda.is_available() and gsplat_available()), reason="needs CUDA and gsplat")
def test_torch_backend_agrees_with_gsplat():
    scene = [t.float().cuda() if torch.is_tensor(t) else t for t in random_scene(7, n=200, width=96, height=64)]
    ref = rasterize(*scene, backend="gsplat")
    got = rasterize(*scene, backend="torch")
    for a, b in zip(got, ref, strict=True):
        torch.testing.assert_close(a, b, atol=2e-4, rtol=1e-3)


# ----------------------------------------------------------------------------------------------------------
# Voxelizer
# ----------------------------------------------------------------------------------------------------------

def dense_voxelize(means, covs, opac, feats, grid: GridSpec, inside: torch.Tensor | None = None):
    """All voxels × all Gaussians (differentiable, float64); ``inside`` ``[V, N]`` says which voxel each
    Gaussian reaches (default: occbench's rule, centre within ±3σ on every axis)."""
    centres = grid.centers(dtype=means.dtype).reshape(-1, 1, 3)
    d = centres - means[None]  # [V, N, 3]
    if inside is None:
        inside = (d.abs() <= 3 * torch.sqrt(torch.diagonal(covs, dim1=-2, dim2=-1))[None]).all(-1)
    maha = torch.einsum("vni,nij,vnj->vn", d, torch.linalg.inv(covs), d)
    w = opac[None] * torch.exp(-0.5 * maha) * inside
    density = w.sum(1)
    out = (w @ feats) / density.clamp_min(1e-6)[:, None]
    return density.reshape(grid.shape), out.reshape(*grid.shape, -1)


def gausstr_index_boxes(means, covs, grid: GridSpec) -> list[tuple[int, int, int, int, int, int] | None]:
    """GaussTR's box of each Gaussian, one at a time with its own arithmetic (``splat_into_3d`` at e94d6f7):
    skipped unless ``mean ± 3σ`` overlaps the volume strictly on every axis, then clamped and mapped to
    indices by ``int((bound − origin) / size)``, inclusive. ``(lo_x, hi_x, lo_y, hi_y, lo_z, hi_z)``."""
    vol_lo = torch.tensor(grid.origin, dtype=means.dtype)
    vol_hi = torch.tensor(grid.upper, dtype=means.dtype)
    size = torch.tensor(grid.voxel_size, dtype=means.dtype)
    boxes = []
    for g in range(means.shape[0]):
        sigma = torch.sqrt(torch.diag(covs[g]))
        bounds = means[g, None] + 3 * torch.tensor([-1, 1], dtype=means.dtype)[:, None] * sigma[None]
        if not (bool((bounds > vol_lo).any(0).all()) and bool((bounds < vol_hi).any(0).all())):
            boxes.append(None)
            continue
        index = ((torch.minimum(torch.maximum(bounds, vol_lo), vol_hi) - vol_lo) / size).int().tolist()
        boxes.append((index[0][0], index[1][0], index[0][1], index[1][1], index[0][2], index[1][2]))
    return boxes


def gausstr_inside(boxes, grid: GridSpec) -> torch.Tensor:
    """``[V, N]``: voxel by voxel, whether its index lies in each Gaussian's inclusive box."""
    inside = torch.zeros(grid.num_voxels, len(boxes), dtype=torch.bool)
    nx, ny, nz = grid.shape
    for v, (i, j, k) in enumerate((i, j, k) for i in range(nx) for j in range(ny) for k in range(nz)):
        for g, box in enumerate(boxes):
            inside[v, g] = box is not None and box[0] <= i <= box[1] and box[2] <= j <= box[3] and box[4] <= k <= box[5]
    return inside


def random_gaussians(seed: int, n: int, grid: GridSpec, dim: int = 4):
    gen = torch.Generator().manual_seed(seed)
    lower, upper = torch.tensor(grid.origin, dtype=F64), torch.tensor(grid.upper, dtype=F64)
    means = lower - 0.5 + torch.rand(n, 3, generator=gen, dtype=F64) * (upper - lower + 1.0)
    scales = torch.rand(n, 3, generator=gen, dtype=F64) * 0.3 + 0.03
    covs = covariance(scales, torch.randn(n, 4, generator=gen, dtype=F64))
    opac = torch.rand(n, generator=gen, dtype=F64)
    feats = torch.randn(n, dim, generator=gen, dtype=F64)
    return means, covs, opac, feats


VOXEL_GRID = GridSpec((-1.0, -1.5, 0.0), (0.25, 0.3, 0.2), (9, 10, 7))


@pytest.mark.parametrize("box_rule", ["center", "gausstr"])
def test_voxelize_matches_dense_computation(box_rule):
    gaussians = random_gaussians(0, 25, VOXEL_GRID)
    inside = gausstr_inside(gausstr_index_boxes(gaussians[0], gaussians[1], VOXEL_GRID), VOXEL_GRID) \
        if box_rule == "gausstr" else None
    ref = dense_voxelize(*gaussians, VOXEL_GRID, inside)
    for block, pairs in ((4, 1 << 22), (3, 50), (1, 1000)):
        got = voxelize(*gaussians, VOXEL_GRID, box_rule=box_rule, block_size=block, max_pairs_per_chunk=pairs)
        for a, b in zip(got, ref, strict=True):
            torch.testing.assert_close(a, b, atol=1e-12, rtol=1e-10)
    assert (ref[0] == 0).any() and (ref[0] > 0).sum() > 50
    for a, b in zip(voxelize_loop_reference(*gaussians, VOXEL_GRID, box_rule=box_rule), ref, strict=True):
        torch.testing.assert_close(a, b, atol=1e-12, rtol=1e-10)


def test_gausstr_box_rule_matches_a_brute_force_index_loop():
    """Float32 as in GaussTR, with Gaussians across every face of the volume, outside it and at its edge."""
    grid = GridSpec((-40.0, -40.0, -1.0), 0.4, (20, 20, 16))
    means, covs, _, _ = random_gaussians(5, 300, grid)
    lower, upper = torch.tensor(grid.origin, dtype=F64), torch.tensor(grid.upper, dtype=F64)
    means = (lower - 2 + (means - lower + 0.5) / (upper - lower + 1) * (upper - lower + 4)).float()
    covs = (covs * 4).float()
    means[:4] = torch.tensor([[-40.9, 0.0, 1.0], [0.0, -30.1, 1.0], [0.0, 0.0, 5.5], [-32.0, -32.0, -2.0]])
    lo, hi = box_index_ranges(means, covs, grid, "gausstr")
    boxes = gausstr_index_boxes(means, covs, grid)
    last = [s - 1 for s in grid.shape]
    for g, box in enumerate(boxes):
        if box is None:
            assert bool((hi[g] < lo[g]).any()), g
            continue
        expected_lo, expected_hi = box[0::2], [min(h, m) for h, m in zip(box[1::2], last, strict=True)]
        assert lo[g].tolist() == list(expected_lo) and hi[g].tolist() == expected_hi, g
    assert sum(b is None for b in boxes) > 5 and sum(b is not None and b[1] > last[0] for b in boxes) > 5


def test_box_rules_differ_where_gausstr_reaches_the_cells_the_box_touches():
    # One Gaussian, σ = 0.1 per axis: its box [0.23, 0.83] touches cells 0, 1, 2 of 0.4 m on every axis, but
    # of their centres 0.2, 0.6, 1.0 only 0.6 lies in it. (Outside a box the weight is floored at e^-80.)
    grid = GridSpec((0.0, 0.0, 0.0), 0.4, (4, 4, 4))
    args = (torch.tensor([[0.53, 0.53, 0.53]], dtype=F64), 0.01 * torch.eye(3, dtype=F64)[None],
            torch.ones(1, dtype=F64), torch.ones(1, 1, dtype=F64))
    center = voxelize(*args, grid)[0] > 1e-30
    gausstr = voxelize(*args, grid, box_rule="gausstr")[0] > 1e-30
    assert center.sum() == 1 and bool(center[1, 1, 1])
    assert gausstr.sum() == 27 and bool(gausstr[:3, :3, :3].all())
    with pytest.raises(ValueError, match="box_rule"):
        voxelize(*args, grid, box_rule="taichi")


def float32_voxelize_bound(means, covs, opac, feats, grid: GridSpec, ref_features: torch.Tensor):
    """First-order bounds (float64) on |float32 voxelize − float64 dense| for density and features.

    With unit roundoff u = 2⁻²⁴ and κ = cond(Σ) per Gaussian: rounding Σ to float32 and inverting it (LU,
    n = 3) perturbs Σ⁻¹ by ≤ (1 + 3n)·κ·u·‖Σ⁻¹‖₂; the quadratic form over its 9 products adds ≤ 9u·S with
    S = Σᵢⱼ |Pᵢⱼ dᵢ dⱼ|; rounding x and μ (and x − μ) moves d by ≤ 2u(|x| + |μ|) per axis, which moves q by
    ≤ 2·|P d|·δd. So in a box |δq| ≤ 10κu‖P‖|d|² + 9uS + 2|Pd|·δd and |δw| ≤ w·expm1(|δq|/2), and anywhere
    the floor adds ≤ o·e⁻⁸⁰.
    Density: Σ|δw| plus the float32 sum's (N + 2)·u·(density + floors). Features, a w-weighted mean: δ(Σwf / max(Σw,
    eps)) ≤ Σ|δw|·(|f| + |f̄|) / max(density, eps) plus (N + 2)·u·|f̄|.
    """
    u = 2.0**-24
    x = grid.centers(dtype=F64).reshape(-1, 1, 3)
    d = x - means[None]
    precision = torch.linalg.inv(covs)
    eig = torch.linalg.eigvalsh(covs)
    kappa, norm_p = eig[:, -1] / eig[:, 0], 1 / eig[:, 0]
    pd = torch.einsum("nij,vnj->vni", precision, d)
    s = torch.einsum("vni,nij,vnj->vn", d.abs(), precision.abs(), d.abs())
    shift = 2 * u * (x.abs() + means.abs())
    dq = 10 * kappa * u * norm_p * (d * d).sum(-1) + 9 * u * s + 2 * (pd.abs() * shift).sum(-1)
    inside = (d.abs() <= 3 * torch.sqrt(torch.diagonal(covs, dim1=-2, dim2=-1))[None]).all(-1)
    w = opac * torch.exp(-0.5 * torch.einsum("vni,vni->vn", d, pd))
    dw = w * torch.expm1(0.5 * dq) * inside + opac * math.exp(-80.0)
    n, density = means.shape[0], (w * inside).sum(1)
    f_bar = ref_features.reshape(-1, 1, feats.shape[1]).abs()
    d_density = dw.sum(1) + (n + 2) * u * (density + opac.sum() * math.exp(-80.0))
    d_feats = (dw[..., None] * (feats.abs()[None] + f_bar)).sum(1) / density.clamp_min(1e-6)[:, None] \
        + (n + 2) * u * f_bar[:, 0]
    return d_density.reshape(grid.shape), d_feats.reshape(*grid.shape, -1)


def test_voxelize_thin_rotated_gaussians_in_float32_match_dense_float64():
    """Needle-like Gaussians make the tails of their boxes reach exp(−½q) far below the float32 range; every
    voxel's error stays within the float32 bound of :func:`float32_voxelize_bound`."""
    grid = GridSpec((-1.0, -1.0, -0.5), 0.1, (20, 20, 10))
    gen = torch.Generator().manual_seed(3)
    means = torch.tensor(grid.origin, dtype=F64) + torch.rand(6, 3, generator=gen, dtype=F64) * torch.tensor(
        [2.0, 2.0, 1.0], dtype=F64)
    covs = covariance(torch.tensor([[0.6, 0.04, 0.04]], dtype=F64).repeat(6, 1),
                      torch.randn(6, 4, generator=gen, dtype=F64))
    opac, feats = torch.rand(6, generator=gen, dtype=F64), torch.randn(6, 3, generator=gen, dtype=F64)
    # The float64 reference of the float32 inputs: the bound covers the computation, not the input rounding.
    means, covs, opac, feats = (t.float().double() for t in (means, covs, opac, feats))
    ref = dense_voxelize(means, covs, opac, feats, grid)
    got = voxelize(*(t.float() for t in (means, covs, opac, feats)), grid)
    tails = (ref[0] > 0) & (ref[0] < 1e-40)  # in a box, below float32's smallest normal number
    assert ref[0].max() > 0.1 and tails.sum() > 100
    for a, b, bound in zip(got, ref, float32_voxelize_bound(means, covs, opac, feats, grid, ref[1]), strict=True):
        assert torch.isfinite(a).all()
        excess = (a.double() - b).abs() - bound
        assert excess.max() <= 0, f"error exceeds the float32 bound by {excess.max():.3g}"


def test_voxelize_gaussian_outside_grid_contributes_nothing():
    grid = GridSpec((0.0, 0.0, 0.0), 1.0, (4, 4, 4))
    for box_rule in ("center", "gausstr"):
        density, feats = voxelize(torch.tensor([[10.0, 2, 2]], dtype=F64), 0.04 * torch.eye(3, dtype=F64)[None],
                                  torch.ones(1, dtype=F64), torch.ones(1, 2, dtype=F64), grid, box_rule=box_rule)
        assert density.abs().max() == 0 and feats.abs().max() == 0


def test_voxelize_writes_into_given_outputs():
    gaussians = random_gaussians(2, 25, GridSpec((-1.0, -1.6, 0.0), 0.3, (8, 8, 6)))
    grid = GridSpec((-1.0, -1.6, 0.0), 0.3, (8, 8, 6))
    out = (torch.full(grid.shape, 7.0, dtype=F64), torch.full((*grid.shape, 4), 7.0, dtype=F64))
    got = voxelize(*gaussians, grid, block_size=4, out=out)
    assert got[0] is out[0] and got[1] is out[1]
    for a, b in zip(out, dense_voxelize(*gaussians, grid), strict=True):
        torch.testing.assert_close(a, b, atol=1e-12, rtol=1e-10)
    with pytest.raises(ValueError, match="multiple of block_size"):
        voxelize(*gaussians, grid, block_size=3, out=out)
    with pytest.raises(ValueError, match="autograd"):
        voxelize(gaussians[0].clone().requires_grad_(), *gaussians[1:], grid, out=out)


def voxelizer_gradients(fn, base, grid):
    params = [t.clone().requires_grad_() for t in base]
    density, feats = fn(*params)
    (density.square().sum() + (feats * torch.linspace(-1, 1, 3, dtype=F64)).sum()).backward()
    return [p.grad for p in params]


@pytest.mark.parametrize(("box_rule", "checkpoint"), [("center", False), ("center", True), ("gausstr", True)])
def test_voxelize_gradients_match_dense(box_rule, checkpoint):
    grid = GridSpec((-1.0, -1.0, 0.0), 0.3, (7, 6, 5))
    base = random_gaussians(1, 12, grid, dim=3)
    inside = gausstr_inside(gausstr_index_boxes(base[0], base[1], grid), grid) if box_rule == "gausstr" else None
    expected = voxelizer_gradients(lambda *a: dense_voxelize(*a, grid, inside), base, grid)
    for fn in (lambda *a: voxelize(*a, grid, box_rule=box_rule, max_pairs_per_chunk=200, checkpoint=checkpoint),
               lambda *a: voxelize_loop_reference(*a, grid, box_rule=box_rule)):
        for a, b in zip(voxelizer_gradients(fn, base, grid), expected, strict=True):
            assert torch.isfinite(a).all() and a.abs().sum() > 0
            torch.testing.assert_close(a, b, atol=1e-9, rtol=1e-7)


@pytest.mark.slow
@pytest.mark.parametrize("box_rule", ["center", "gausstr"])
def test_compiled_voxelize_matches_dense_values_and_gradients(box_rule):
    """The ``torch.compile`` path (slow: inductor compiles a no-grad and a training graph, ~30 s on an idle
    2-core machine, minutes under load)."""
    grid = GridSpec((-1.0, -1.0, 0.0), 0.3, (7, 6, 5))
    base = random_gaussians(1, 12, grid, dim=3)
    inside = gausstr_inside(gausstr_index_boxes(base[0], base[1], grid), grid) if box_rule == "gausstr" else None
    ref = dense_voxelize(*base, grid, inside)
    for a, b in zip(voxelize(*base, grid, box_rule=box_rule, block_size=3, compiled=True), ref, strict=True):
        torch.testing.assert_close(a, b, atol=1e-12, rtol=1e-10)
    expected = voxelizer_gradients(lambda *a: dense_voxelize(*a, grid, inside), base, grid)
    got = voxelizer_gradients(lambda *a: voxelize(*a, grid, box_rule=box_rule, max_pairs_per_chunk=200,
                                                  compiled=True), base, grid)
    for a, b in zip(got, expected, strict=True):
        torch.testing.assert_close(a, b, atol=1e-9, rtol=1e-7)


def test_voxel_box_rule_knob_reaches_the_voxelizer_of_the_gaussian_stages():
    """``model.voxel_box_rule`` (conf/model/gaussian_pretrain.yaml) decides the rule of the evaluation voxelizer."""
    from hydra.utils import instantiate

    from occbench.bench.models import compose, data_overrides, dataset_info_and_rig
    from occbench.models.gaussian_transformer import Gaussians

    densities = {}
    for rule in ("center", "gausstr"):
        cfg = compose("warp_lidar", "smoke", [*data_overrides(), f"model.voxel_box_rule={rule}"])
        info, _ = dataset_info_and_rig(cfg)
        stage = instantiate(cfg.model, _partial_=True, _convert_="all")(info=info)
        grid = info.grid
        means, covs, opac, _ = random_gaussians(4, 40, grid)
        scales = torch.rand(40, 3, generator=torch.Generator().manual_seed(0), dtype=F64) + 0.5
        quats = torch.nn.functional.normalize(torch.randn(40, 4, generator=torch.Generator().manual_seed(1),
                                                          dtype=F64), dim=-1)
        g = Gaussians(means[None].float(), scales[None].float(), quats[None].float(), opac[None].float(),
                      torch.zeros(1, 40, 8), torch.ones(1, 40))
        _, densities[rule] = stage.predict_labels(g)
        expected, _ = voxelize(g.means[0], g.covariances()[0], g.opacities[0], g.opacities[0, :, None], grid,
                               box_rule=rule)
        torch.testing.assert_close(densities[rule][0], expected)
    assert (densities["gausstr"] > 1e-30).sum() > (densities["center"] > 1e-30).sum()
    with pytest.raises(ValueError, match="model.voxel_box_rule='taichi'"):
        instantiate(compose("warp_lidar", "smoke", [*data_overrides(), "model.voxel_box_rule=taichi"]).model,
                    _partial_=True, _convert_="all")(info=info)
