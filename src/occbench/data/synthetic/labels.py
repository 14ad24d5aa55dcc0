"""Ground truth on the voxel grid: semantic labels (majority of supersamples), visibility classes from
ground-truth depth (VisHall3D rule) and the Occ3D camera mask (ray marching)."""

from __future__ import annotations

import torch

from occbench.data.synthetic.scene import BOX, Scene
from occbench.geometry.grid import GridSpec
from occbench.geometry.visibility import voxel_visibility

_CHUNK = 1 << 22  # supersample points or ray samples processed at once


def _enumerate_boxes(lo: torch.Tensor, hi: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """All (item, voxel index) pairs of half-open index boxes ``lo, hi`` ``[M, 3]`` → ``([P], [P, 3])``."""
    size = (hi - lo).clamp(min=0)
    counts = size.prod(dim=1)
    total = int(counts.sum())
    item = torch.repeat_interleave(torch.arange(lo.shape[0]), counts, output_size=total)
    offset = torch.arange(total) - (torch.cumsum(counts, 0) - counts)[item]
    sz = size[item]
    k = offset % sz[:, 2]
    j = (offset // sz[:, 2]) % sz[:, 1]
    i = offset // (sz[:, 2] * sz[:, 1])
    return item, lo[item] + torch.stack([i, j, k], dim=1)


def primitives_in_ego(scene: Scene, frame: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Primitive centres ``[N, 3]`` and yaws ``[N]`` in the ego frame of ``frame`` (the ego only yaws)."""
    world_from_ego = scene.world_from_ego(frame)
    rot = world_from_ego[:3, :3]
    centers = (scene.centers_at(frame) - world_from_ego[:3, 3]) @ rot
    return centers, scene.yaw - scene.ego_yaw[frame + 1]


def voxel_labels(scene: Scene, grid: GridSpec, kind_to_class: torch.Tensor, empty_index: int, below_index: int,
                 num_classes: int, supersample: int = 2) -> torch.Tensor:
    """Semantic voxel labels of the scene at frame 0 in the ego frame.

    A voxel belongs to an object when at least half of its ``supersample³`` sample points are inside
    objects; its class is the majority class among those points. Objects thinner than a voxel are
    thickened to one voxel first, as LiDAR voxelisation would still mark them. In columns not taken by
    an object, the voxel containing the ground surface gets the ground class (majority over the column's
    samples), voxels entirely below it ``below_index`` and the rest ``empty_index``.

    Args:
        kind_to_class: ``[K]`` int64 class id of each ``Kind``.
        empty_index: label of empty space (0 for SemanticKITTI, 17 = free for Occ3D).
        below_index: label under the ground (255 = ignore for SemanticKITTI: never observable).
        num_classes: size of the class table (class ids of made objects are below it).

    Returns:
        ``[X, Y, Z]`` int64.
    """
    if supersample < 1:
        raise ValueError(f"supersample must be >= 1, got {supersample}")
    nx, ny, nz = grid.shape
    origin = torch.tensor(grid.origin)
    size = torch.tensor(grid.voxel_size)
    s3 = supersample**3
    sub = (torch.stack(torch.meshgrid(*[torch.arange(supersample)] * 3, indexing="ij"), -1).reshape(-1, 3)
           + 0.5) / supersample

    centers, yaws = primitives_in_ego(scene)
    solid = (~scene.ground).nonzero().squeeze(1)
    half = torch.maximum(scene.half[solid], 0.5 * size.max())
    c, yaw = centers[solid], yaws[solid]
    cos, sin = yaw.cos(), yaw.sin()
    extent = torch.stack([cos.abs() * half[:, 0] + sin.abs() * half[:, 1],
                          sin.abs() * half[:, 0] + cos.abs() * half[:, 1], half[:, 2]], 1)
    shape = torch.tensor(grid.shape)
    lo = torch.minimum(torch.floor((c - extent - origin) / size).long().clamp(min=0), shape)
    hi = torch.minimum(torch.floor((c + extent - origin) / size).long() + 1, shape).clamp(min=0)
    item, vox = _enumerate_boxes(lo, hi)

    # Supersample points of every (primitive, voxel) pair, component-major [S, P], in the primitive frame.
    attr = torch.stack([c[:, 0], c[:, 1], c[:, 2], half[:, 0], half[:, 1], half[:, 2], cos, sin,
                        (scene.shape[solid] == BOX).float(), solid.float()])
    owner = torch.full((grid.num_voxels * s3,), -1, dtype=torch.int64)
    sample = torch.arange(s3)[:, None]
    step = max(1, _CHUNK // s3)
    for start in range(0, item.numel(), step):
        a = attr.index_select(1, item[start:start + step])
        v = vox[start:start + step].T
        dx, dy, dz = ((origin[i] + (v[i] + sub[:, i, None]) * size[i]) - a[i] for i in range(3))
        lx, ly = a[6] * dx + a[7] * dy, a[6] * dy - a[7] * dx
        box = (lx.abs() <= a[3]) & (ly.abs() <= a[4]) & (dz.abs() <= a[5])
        ell = (lx / a[3]) ** 2 + (ly / a[4]) ** 2 + (dz / a[5]) ** 2 <= 1
        inside = torch.where(a[8] > 0, box, ell)
        flat = ((v[0] * ny + v[1]) * nz + v[2]) * s3 + sample
        owner.scatter_reduce_(0, flat[inside], a[9].long().expand_as(inside)[inside], "amax")
    owner = owner.view(-1, s3)
    occupied = 2 * (owner >= 0).sum(1) >= s3
    occ_idx = occupied.nonzero().squeeze(1)
    cls = kind_to_class[scene.kind[owner[occ_idx].clamp(min=0)]]
    valid = owner[occ_idx] >= 0
    rows = torch.arange(occ_idx.numel())[:, None].expand_as(cls)
    hist = torch.zeros(occ_idx.numel() * num_classes, dtype=torch.int64)
    hist.scatter_add_(0, (rows * num_classes + cls)[valid], torch.ones(int(valid.sum()), dtype=torch.int64))

    # Ground layer: class by majority over each column's xy samples, height of the column centre's strip.
    world_from_ego = scene.world_from_ego(0)
    ix, iy = torch.meshgrid(torch.arange(nx), torch.arange(ny), indexing="ij")
    sub_xy = sub[: supersample * supersample * supersample: supersample, :2]
    xy = torch.stack([ix, iy], -1).reshape(-1, 1, 2) + torch.cat([sub_xy, torch.full((1, 2), 0.5)])[None]
    xy = origin[:2] + xy * size[:2]
    world_y = world_from_ego[1, 0] * xy[..., 0] + world_from_ego[1, 1] * xy[..., 1] + world_from_ego[1, 3]
    g_kind, g_height = scene.ground_at(world_y)
    g_cls = kind_to_class[g_kind[:, :-1]]
    g_hist = torch.zeros(nx * ny, num_classes, dtype=torch.int64)
    g_hist.scatter_add_(1, g_cls, torch.ones_like(g_cls))
    ground_cls = g_hist.argmax(1)
    surface = g_height[:, -1] - world_from_ego[2, 3]
    k_ground = torch.floor((surface - 1e-4 - origin[2]) / size[2]).long()

    labels = torch.full((nx * ny, nz), empty_index, dtype=torch.int64)
    k = torch.arange(nz)
    labels[k[None] < k_ground[:, None]] = below_index
    on_grid = (k_ground >= 0) & (k_ground < nz)
    cols = on_grid.nonzero().squeeze(1)
    labels[cols, k_ground[cols]] = ground_cls[cols]
    labels = labels.reshape(-1)
    labels[occ_idx] = hist.view(-1, num_classes).argmax(1)
    return labels.reshape(nx, ny, nz)


def visibility_classes(grid: GridSpec, K: torch.Tensor, cam_from_ego: torch.Tensor,
                       depth: torch.Tensor) -> torch.Tensor:
    """Visibility of every voxel centre from ground-truth depth with VisHall3D's rule at θ_a = 0: visible in
    some camera (``d_v < D``), else occluded in some camera, else out of view.

    Args:
        K: ``[V, 3, 3]``; cam_from_ego: ``[V, 4, 4]``; depth: ``[V, H, W]`` ground-truth depth (0 = sky).

    Returns:
        ``[X, Y, Z]`` uint8 (0 visible, 1 occluded, 2 out of view).
    """
    views = K.shape[0]
    points = grid.centers().reshape(1, -1, 3).expand(views, -1, -1)
    per_view = voxel_visibility(points, K, cam_from_ego, depth, theta_a=0.0)
    return per_view.amin(0).reshape(grid.shape)


def camera_mask(grid: GridSpec, K: torch.Tensor, cam_from_ego: torch.Tensor, depth: torch.Tensor,
                max_level: int = 5) -> torch.Tensor:
    """Occ3D-style camera mask: voxels traversed by some camera ray up to half a voxel beyond its first hit.

    Rays are marched in steps of half a voxel inside the grid. Near the camera the pixel rays are far
    denser than the voxels, so a pixel whose coordinates are both multiples of ``2^l`` (and no higher
    power, up to ``max_level``) marches only from the distance at which the lattice of stride ``2^(l+1)``
    becomes sparser than one ray per step: at every distance the coarsest lattice that still has rays
    less than a step apart is marched, which costs about as many samples as there are voxels in view.

    Args:
        K: ``[V, 3, 3]``; cam_from_ego: ``[V, 4, 4]``; depth: ``[V, H, W]`` ground-truth depth (0 = no hit).

    Returns:
        ``[X, Y, Z]`` bool.
    """
    views, height, width = depth.shape
    if K.shape != (views, 3, 3) or cam_from_ego.shape != (views, 4, 4):
        raise ValueError(f"expected K [V,3,3], cam_from_ego [V,4,4] for depth [V,H,W], got {tuple(K.shape)}, "
                         f"{tuple(cam_from_ego.shape)}, {tuple(depth.shape)}")
    origin = torch.tensor(grid.origin)
    size = torch.tensor(grid.voxel_size)
    shape = torch.tensor(grid.shape)
    upper = origin + shape * size
    step = 0.5 * float(size.min())
    ego_from_cam = torch.linalg.inv(cam_from_ego)

    v, u = torch.meshgrid(torch.arange(height), torch.arange(width), indexing="ij")
    level = torch.zeros(height, width, dtype=torch.int64)
    for k in range(1, max_level + 1):
        level += ((u % (1 << k) == 0) & (v % (1 << k) == 0)).long()
    pix = torch.stack([u + 0.5, v + 0.5, torch.ones(height, width)], -1).reshape(-1, 3)
    dirs = (pix @ torch.linalg.inv(K).transpose(1, 2)) @ ego_from_cam[:, :3, :3].transpose(1, 2)  # [V, HW, 3]
    norm = dirs.norm(dim=-1)
    dirs = (dirs / norm[..., None]).reshape(-1, 3)
    starts = ego_from_cam[:, None, :3, 3].expand(-1, height * width, -1).reshape(-1, 3)
    focal = K[:, 0, 0, None].expand(-1, height * width).reshape(-1)
    level = level.reshape(1, -1).expand(views, -1).reshape(-1)
    begin_lattice = torch.where(level < max_level, step * focal / (2.0 ** (level + 1)), torch.zeros_like(focal))

    # Entry and exit of the grid box (slab test), and the end of each ray: half a voxel past its hit.
    safe = torch.where(dirs.abs() < 1e-9, torch.full_like(dirs, 1e-9), dirs)
    t1, t2 = (origin - starts) / safe, (upper - starts) / safe
    t_in = torch.minimum(t1, t2).amax(1).clamp(min=0)
    t_out = torch.maximum(t1, t2).amin(1)
    d = depth.reshape(-1)
    t_hit = torch.where(d > 0, d * norm.reshape(-1) + 0.5 * float(size.min()), torch.full_like(d, float("inf")))
    a = torch.maximum(t_in, begin_lattice)
    b = torch.minimum(t_out, t_hit)
    k0 = torch.ceil(a / step - 0.5)
    k1 = torch.floor(b / step - 0.5)
    counts = (k1 - k0 + 1).clamp(min=0).long()
    k0 = k0.long()

    # March in voxel units: sample j of a ray sits at voxel coordinate first + j * delta (per axis). One
    # repeat_interleave spreads the per-ray values over the samples; a one-voxel margin around the grid
    # absorbs rounding at the box faces without clamping.
    rays = counts.nonzero().squeeze(1)
    counts = counts[rays]
    a_vox = ((starts[rays] - origin) / size).T
    b_vox = (dirs[rays] / size).T
    t0 = (k0[rays].float() + 0.5) * step
    first_sample = (torch.cumsum(counts, 0) - counts).float()
    per_ray = torch.cat([a_vox + t0 * b_vox + 1.0, b_vox * step, first_sample[None]])  # [7, R]
    nx, ny, nz = (s + 2 for s in grid.shape)
    mask = torch.zeros(nx * ny * nz, dtype=torch.bool)
    cum = torch.cumsum(counts, 0)
    first = 0
    while first < rays.numel():
        last = max(first + 1, int(torch.searchsorted(cum, cum[first] - counts[first] + _CHUNK, right=True)))
        c = counts[first:last]
        values = torch.repeat_interleave(per_ray[:, first:last], c, dim=1)
        j = torch.arange(values.shape[1], dtype=torch.float32) + float(cum[first] - counts[first]) - values[6]
        ix, iy, iz = ((values[i] + j * values[3 + i]).floor() for i in range(3))
        mask[((ix * ny + iy) * nz + iz).long()] = True
        first = last
    return mask.reshape(nx, ny, nz)[1:-1, 1:-1, 1:-1].contiguous()
