"""Lifting image features and depth into voxel volumes: hard assignment (by projection or by depth), UDF,
RoI pooling, Lift-Splat.

All pixel coordinates are full-image continuous coordinates with pixel centres at +0.5; a feature map of
stride ``s`` has its pixel ``j`` covering image coordinates ``[j·s, (j+1)·s)``.
"""

from __future__ import annotations

import itertools

import torch
import torch.nn.functional as F
from torchvision.ops import roi_align, roi_pool

from occbench.geometry.camera import in_image, pixel_rays, project_points, transform_points
from occbench.geometry.grid import GridSpec
from occbench.geometry.visibility import lookup_depth


def sample_image(values: torch.Tensor, uv: torch.Tensor, image_size: tuple[int, int],
                 mode: str = "nearest") -> torch.Tensor:
    """Sample a (possibly downsampled) map at full-image pixel coordinates.

    ``nearest`` takes map pixel ``floor(uv · (w/W, h/H))`` and gives 0 outside the map; ``bilinear``
    interpolates between map pixel centres (``grid_sample``, ``align_corners=False``, zero padding).

    Args:
        values: ``[B, C, h, w]``.
        uv: ``[B, N, 2]`` continuous (u, v) coordinates in an image of size ``image_size``.
        image_size: ``(H, W)`` of the image the coordinates refer to.
        mode: ``nearest`` or ``bilinear``.

    Returns:
        ``[B, C, N]``.
    """
    if values.dim() != 4 or uv.dim() != 3 or uv.shape[-1] != 2 or uv.shape[0] != values.shape[0]:
        raise ValueError(f"expected values [B,C,h,w] and uv [B,N,2], got {tuple(values.shape)}, "
                         f"{tuple(uv.shape)}")
    if mode not in ("nearest", "bilinear"):
        raise ValueError(f"mode must be 'nearest' or 'bilinear', got {mode!r}")
    height, width = image_size
    b, c, h, w = values.shape
    if mode == "bilinear":
        grid = torch.stack([uv[..., 0] / width, uv[..., 1] / height], dim=-1) * 2 - 1
        out = F.grid_sample(values, grid[:, :, None].to(values.dtype), mode="bilinear", padding_mode="zeros",
                            align_corners=False)
        return out[..., 0]
    col = torch.floor(uv[..., 0] * (w / width)).long()
    row = torch.floor(uv[..., 1] * (h / height)).long()
    inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
    index = (row.clamp(0, h - 1) * w + col.clamp(0, w - 1))[:, None].expand(b, c, -1)
    out = values.flatten(2).gather(2, index)
    return out * inside[:, None].to(out.dtype)


def udf_encoding(u: torch.Tensor, beta: float = 10.0, radius: float = 1.0) -> torch.Tensor:
    """Truncated unsigned-distance encoding ``2 − 2·sigmoid(β·u)`` for ``u ≤ radius``, else 0.

    Args:
        u: ``[...]`` non-negative distances in metres.

    Returns:
        ``[...]`` in ``(0, 1]`` (1 at ``u = 0``) or 0 beyond the radius.
    """
    if beta <= 0 or radius < 0:
        raise ValueError(f"need beta > 0 and radius >= 0, got beta={beta}, radius={radius}")
    code = 2.0 - 2.0 * torch.sigmoid(beta * u)
    return torch.where(u <= radius, code, torch.zeros_like(code))


# The VisHall3D code's relative cut-off (``models/modules/vfnet.py`` L235): u > 0.2 m and u / D > 0.1 → 0.
RELATIVE_CUTOFF_MIN_M, RELATIVE_CUTOFF_RATIO = 0.2, 0.1


def voxel_udf(points: torch.Tensor, K: torch.Tensor, cam_from_ego: torch.Tensor, depth: torch.Tensor,
              beta: float = 10.0, radius: float = 1.0, relative_cutoff: bool = False) -> torch.Tensor:
    """UDF encoding of ``u = |d_v − D(x_v, y_v)|`` for every point (VisHall3D's visible-frontier cue).

    Args:
        points: ``[B, N, 3]`` ego-frame voxel centres.
        K: ``[B, 3, 3]`` intrinsics of the ``H×W`` image.
        cam_from_ego: ``[B, 4, 4]``.
        depth: ``[B, H, W]`` depth map (0 = none).
        beta, radius: see :func:`udf_encoding` (the paper's truncation ``u > r → 0``).
        relative_cutoff: also zero the code where ``u > 0.2 m`` and ``u / D > 0.1`` (the public code's
            relative band, which is thinner than ``radius`` closer than 10 m).

    Returns:
        ``[B, N]``; 0 for points out of view or on pixels without depth.
    """
    z, map_depth, in_view = lookup_depth(points, K, cam_from_ego, depth)
    u = (z - map_depth).abs()
    keep = in_view & (map_depth > 0)
    if relative_cutoff:
        keep = keep & ~((u > RELATIVE_CUTOFF_MIN_M) & (u > RELATIVE_CUTOFF_RATIO * map_depth))
    code = udf_encoding(u, beta, radius)
    return torch.where(keep, code, torch.zeros_like(code))


def pixel_hits(depth: torch.Tensor, K: torch.Tensor, cam_from_ego: torch.Tensor, grid: GridSpec) -> torch.Tensor:
    """Voxels containing a back-projected pixel of ``depth`` (hard assignment: one voxel per pixel).

    Pixel ``(v, u)``'s centre at camera depth ``D(v, u)`` is unprojected to the ego frame and marks the voxel
    holding it; pixels without depth mark nothing.

    Args:
        depth: ``[B, H, W]`` depth map (0 = none).
        K: ``[B, 3, 3]`` intrinsics of the ``H×W`` image.
        cam_from_ego: ``[B, 4, 4]``.
        grid: the voxel grid (ego frame).

    Returns:
        ``[B, X, Y, Z]`` float, 1 in every hit voxel and 0 elsewhere.
    """
    if depth.dim() != 3 or K.shape != (depth.shape[0], 3, 3) or cam_from_ego.shape != (depth.shape[0], 4, 4):
        raise ValueError(f"expected depth [B,H,W], K [B,3,3], cam_from_ego [B,4,4], got {tuple(depth.shape)}, "
                         f"{tuple(K.shape)}, {tuple(cam_from_ego.shape)}")
    b, height, width = depth.shape
    rays = pixel_rays(K, height, width).reshape(b, -1, 3)
    d = depth.reshape(b, -1, 1)
    idx = grid.world_to_index(transform_points(torch.linalg.inv(cam_from_ego), rays * d))
    keep = grid.contains(idx) & (d[..., 0] > 0)
    nx, ny, nz = grid.shape
    flat = (idx[..., 0] * ny + idx[..., 1]) * nz + idx[..., 2]
    flat = flat + torch.arange(b, device=depth.device)[:, None] * grid.num_voxels
    hits = depth.new_zeros(b * grid.num_voxels)
    hits[flat[keep]] = 1.0
    return hits.view(b, nx, ny, nz)


def _check_feat(feat: torch.Tensor, K: torch.Tensor, cam_from_ego: torch.Tensor, stride: int) -> None:
    b = feat.shape[0]
    if feat.dim() != 4 or K.shape != (b, 3, 3) or cam_from_ego.shape != (b, 4, 4):
        raise ValueError(f"expected feat [B,C,h,w], K [B,3,3], cam_from_ego [B,4,4], got "
                         f"{tuple(feat.shape)}, {tuple(K.shape)}, {tuple(cam_from_ego.shape)}")
    if stride < 1:
        raise ValueError(f"stride must be a positive integer, got {stride}")


def hard_lift(feat: torch.Tensor, stride: int, grid: GridSpec, K: torch.Tensor, cam_from_ego: torch.Tensor,
              image_size: tuple[int, int]) -> torch.Tensor:
    """Hard-assignment lifting: each voxel takes the feature of the map pixel its centre projects into.

    Args:
        feat: ``[B, C, h, w]`` feature map of stride ``stride`` (map pixel ``floor(uv / stride)``).
        grid: the voxel grid (ego frame).
        K: ``[B, 3, 3]`` intrinsics of the full image.
        cam_from_ego: ``[B, 4, 4]``.
        image_size: ``(H, W)`` of the full image; voxels projecting outside it (or behind) get 0.

    Returns:
        ``[B, C, X, Y, Z]``.
    """
    _check_feat(feat, K, cam_from_ego, stride)
    b, c, h, w = feat.shape
    centers = grid.centers(device=feat.device, dtype=K.dtype).reshape(1, -1, 3).expand(b, -1, -1)
    uv, z = project_points(centers, K, cam_from_ego)
    in_view = in_image(uv, z, *image_size)
    out = sample_image(feat, uv, (h * stride, w * stride), mode="nearest")
    out = out * in_view[:, None].to(out.dtype)
    return out.reshape(b, c, *grid.shape)


_CORNERS = torch.tensor(list(itertools.product((-0.5, 0.5), repeat=3)))


def roi_voxel_features(feat: torch.Tensor, stride: int, grid: GridSpec, K: torch.Tensor,
                       cam_from_ego: torch.Tensor, image_size: tuple[int, int], output_size: int = 2,
                       sampling_ratio: int = 2, chunk_size: int = 65536, mode: str = "align") -> torch.Tensor:
    """Per-voxel image features pooled over each voxel's projected box (VisHall3D).

    The box is the bounding box of the voxel's 8 projected corners (corners behind the camera left out),
    clipped to the image. ``mode="align"``: ``torchvision.ops.roi_align`` (``aligned=True``, so box
    coordinates follow the +0.5 pixel-centre convention) pools ``output_size×output_size`` bins that are then
    averaged; ``mode="max"``: ``torchvision.ops.roi_pool`` (max over the box's quantised feature cells; the
    VisHall3D code's ``ops.roi_pool`` with ``output_size=1``), bins averaged likewise. Voxels whose centre is
    behind the camera or projects outside the image get 0. Voxels are processed in chunks of ``chunk_size``
    to bound memory.

    Args:
        feat: ``[B, C, h, w]`` feature map of stride ``stride``.
        grid: the voxel grid (ego frame).
        K: ``[B, 3, 3]`` intrinsics of the full image.
        cam_from_ego: ``[B, 4, 4]``.
        image_size: ``(H, W)`` of the full image.

    Returns:
        ``[B, C, X, Y, Z]``.
    """
    _check_feat(feat, K, cam_from_ego, stride)
    if output_size < 1 or chunk_size < 1:
        raise ValueError(f"output_size and chunk_size must be positive, got {output_size}, {chunk_size}")
    if mode not in ("align", "max"):
        raise ValueError(f"mode must be 'align' or 'max', got {mode!r}")
    b, c = feat.shape[:2]
    height, width = image_size
    centers = grid.centers(device=feat.device, dtype=K.dtype).reshape(-1, 3)
    offsets = _CORNERS.to(device=feat.device, dtype=K.dtype) * torch.tensor(grid.voxel_size).to(K)
    size = torch.tensor([width, height]).to(K)
    out = feat.new_zeros(b, c, centers.shape[0])
    for start in range(0, centers.shape[0], chunk_size):
        chunk = centers[start:start + chunk_size]
        uv, z = project_points(chunk.expand(b, -1, -1), K, cam_from_ego)
        batch_idx, voxel_idx = torch.nonzero(in_image(uv, z, height, width), as_tuple=True)
        if batch_idx.numel() == 0:
            continue
        # Each in-view (batch, voxel) pair's corners, projected with that batch element's camera.
        corners = chunk[voxel_idx, None, :] + offsets  # [M, 8, 3]
        cuv, cz = project_points(corners, K[batch_idx], cam_from_ego[batch_idx])
        front = (cz > 1e-6)[..., None]
        lo = torch.where(front, cuv, torch.full_like(cuv, float("inf"))).amin(1)
        hi = torch.where(front, cuv, torch.full_like(cuv, float("-inf"))).amax(1)
        lo = torch.minimum(lo.clamp(min=0), size)
        hi = torch.minimum(hi.clamp(min=0), size)
        boxes = torch.cat([batch_idx[:, None].to(K.dtype), lo, hi], dim=1).to(feat.dtype)
        if mode == "align":
            pooled = roi_align(feat, boxes, output_size=output_size, spatial_scale=1.0 / stride,
                               sampling_ratio=sampling_ratio, aligned=True)
        else:
            pooled = roi_pool(feat, boxes, output_size=output_size, spatial_scale=1.0 / stride)
        out[batch_idx, :, start + voxel_idx] = pooled.mean(dim=(2, 3))
    return out.reshape(b, c, *grid.shape)


def lift_splat(feat: torch.Tensor, depth_prob: torch.Tensor, bin_centers: torch.Tensor, K: torch.Tensor,
               cam_from_ego: torch.Tensor, stride: int, grid: GridSpec, reduction: str = "sum",
               bins_per_chunk: int = 16) -> torch.Tensor:
    """Lift-Splat: splat ``feature ⊗ depth probability`` of every pixel-bin frustum point into voxels.

    Frustum point ``(k, i, j)`` is map pixel ``(i, j)``'s centre (image coordinates ``((j+0.5)·s,
    (i+0.5)·s)``) at depth ``bin_centers[k]``; it is unprojected to the ego frame and its weighted feature
    ``depth_prob[k,i,j]·feat[:,i,j]`` is added (``index_add``) to the voxel containing it. ``reduction="sum"``
    keeps LSS's sum pooling; ``"mean"`` divides each voxel by the number of frustum points that landed in
    it. Bins are processed ``bins_per_chunk`` at a time to bound memory.

    Args:
        feat: ``[B, C, h, w]`` feature map of stride ``stride``.
        depth_prob: ``[B, D, h, w]`` depth distribution (e.g. softmax over bins).
        bin_centers: ``[D]`` depth of each bin in metres.
        K: ``[B, 3, 3]`` intrinsics of the full image.
        cam_from_ego: ``[B, 4, 4]``.
        grid: the voxel grid (ego frame).

    Returns:
        ``[B, C, X, Y, Z]``.
    """
    _check_feat(feat, K, cam_from_ego, stride)
    b, c, h, w = feat.shape
    num_bins = bin_centers.shape[0]
    if bin_centers.dim() != 1 or depth_prob.shape != (b, num_bins, h, w):
        raise ValueError(f"expected bin_centers [D] and depth_prob [B,D,h,w]={(b, num_bins, h, w)}, got "
                         f"{tuple(bin_centers.shape)}, {tuple(depth_prob.shape)}")
    if reduction not in ("sum", "mean"):
        raise ValueError(f"reduction must be 'sum' or 'mean', got {reduction!r}")
    # Rays through map-pixel centres: scaling K by 1/stride maps image coordinates to map coordinates.
    K_map = K.clone()
    K_map[:, :2] = K_map[:, :2] / stride
    rays = pixel_rays(K_map, h, w).reshape(b, 1, h * w, 3)
    ego_from_cam = torch.linalg.inv(cam_from_ego)
    nx, ny, nz = grid.shape
    out = feat.new_zeros(b * grid.num_voxels, c)
    count = feat.new_zeros(b * grid.num_voxels)
    feat_flat = feat.flatten(2).transpose(1, 2)  # [B, hw, C]
    for start in range(0, num_bins, bins_per_chunk):
        depths = bin_centers[start:start + bins_per_chunk].to(rays.dtype)
        points_cam = (rays * depths[None, :, None, None]).reshape(b, -1, 3)
        points = transform_points(ego_from_cam, points_cam)
        idx = grid.world_to_index(points)
        inside = grid.contains(idx)
        flat = (idx[..., 0] * ny + idx[..., 1]) * nz + idx[..., 2]
        flat = flat + torch.arange(b, device=feat.device)[:, None] * grid.num_voxels
        weights = depth_prob[:, start:start + bins_per_chunk].flatten(2)  # [B, d, hw]
        values = (weights[..., None] * feat_flat[:, None]).reshape(b, -1, c)
        out.index_add_(0, flat[inside], values[inside])
        if reduction == "mean":
            count.index_add_(0, flat[inside], torch.ones_like(flat[inside], dtype=count.dtype))
    if reduction == "mean":
        out = out / count.clamp(min=1)[:, None]
    return out.reshape(b, nx, ny, nz, c).permute(0, 4, 1, 2, 3)
