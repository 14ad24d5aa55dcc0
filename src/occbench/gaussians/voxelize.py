"""Gaussian → voxel aggregation (GaussTR's evaluation voxelizer), vectorised and differentiable."""

from __future__ import annotations

import torch
from torch.utils.checkpoint import checkpoint as _checkpoint

from occbench.geometry.grid import GridSpec


def _check_inputs(means, covariances, opacities, features) -> None:
    n = means.shape[0] if means.ndim == 2 else -1
    if means.ndim != 2 or means.shape[1] != 3 or covariances.shape != (n, 3, 3) or opacities.shape != (n,):
        raise ValueError(f"expected means [N,3], covariances [N,3,3], opacities [N], got "
                         f"{tuple(means.shape)}, {tuple(covariances.shape)}, {tuple(opacities.shape)}")
    if features.ndim != 2 or features.shape[0] != n:
        raise ValueError(f"features must be [N,D] with N={n}, got {tuple(features.shape)}")


def box_index_ranges(means: torch.Tensor, covariances: torch.Tensor,
                     grid: GridSpec) -> tuple[torch.Tensor, torch.Tensor]:
    """Inclusive voxel index ranges whose centres lie in ``mean ± 3·sqrt(diag Σ)``, clipped to the grid.

    Args:
        means: ``[N, 3]``; covariances: ``[N, 3, 3]``; grid: the target grid.

    Returns:
        ``lo`` and ``hi`` ``[N, 3]`` int64; a Gaussian whose box misses the grid has ``hi < lo`` on some axis.
    """
    with torch.no_grad():
        origin = torch.tensor(grid.origin, dtype=means.dtype, device=means.device)
        size = torch.tensor(grid.voxel_size, dtype=means.dtype, device=means.device)
        upper = torch.tensor(grid.shape, device=means.device) - 1
        half = 3 * torch.diagonal(covariances, dim1=-2, dim2=-1).clamp_min(0).sqrt()
        # Centre of voxel i is origin + (i + 0.5)·size.
        lo = torch.ceil((means - half - origin) / size - 0.5).long().clamp_min(0)
        hi = torch.minimum(torch.floor((means + half - origin) / size - 0.5).long(), upper)
    return lo, hi


# Weights below e^FLOOR (≈ 2e-35) are raised to it: exp of smaller arguments yields denormals or zero, which
# x86 computes ~30× slower, and the padded and out-of-box evaluations would all take that path.
_FLOOR = -80.0
_MASKED = 1.0e4  # subtracted from −½q outside a Gaussian's box: exp then gives exactly e^FLOOR


def _render_slabs(gid: torch.Tensor, slot_valid: torch.Tensor, cx: torch.Tensor, cy: torch.Tensor,
                  cz: torch.Tensor, params: torch.Tensor, weighted: torch.Tensor,
                  eps: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Dense evaluation of ``B`` slabs of ``1 × t × Z`` voxels against their ``K`` listed Gaussians.

    Args:
        gid: ``[B, K]`` Gaussian ids, ``slot_valid`` ``[B, K]`` false on padding slots.
        cx ``[B]``, cy ``[B, t]``, cz ``[Z]``: voxel-centre coordinates of each slab.
        params: ``[N, 12]`` per Gaussian: mean (3), ``P00, P11, P22, P01, P02, P12`` of ``Σ⁻¹`` (6), ``3σ`` per
            axis (3).
        weighted: ``[N, 1 + D]`` opacity × ``[1, features]``.

    Returns:
        ``density`` ``[B, t·Z]`` and ``features`` ``[B, t·Z, D]`` (normalised), voxels in ``(y, z)`` order.
    """
    b, k = gid.shape
    flat = gid.reshape(-1)
    g = params.index_select(0, flat).view(b, k, 12, 1)
    dx = cx[:, None, None] - g[:, :, 0]  # [B, K, 1]
    dy = cy[:, None] - g[:, :, 1]        # [B, K, t]
    dz = cz - g[:, :, 2]                 # [B, K, Z]
    p00, p11, p22, p01, p02, p12 = g[:, :, 3:9].unbind(2)
    # −½q = row(y) + col(z) + cross(y)·dz: the slab's single x folds into the y and z tables.
    row = -0.5 * (p00 * dx * dx + p11 * dy * dy) - p01 * dx * dy
    col = -0.5 * p22 * dz * dz - p02 * dx * dz
    cross = -p12 * dy
    with torch.no_grad():
        row_out = (dx.abs() > g[:, :, 9]) | (dy.abs() > g[:, :, 10]) | ~slot_valid[..., None]
        col_out = dz.abs() > g[:, :, 11]
    # Subtracting (not replacing) keeps every masked argument below −_MASKED, since −½q ≤ 0 everywhere.
    row = torch.where(row_out, row - _MASKED, row)
    col = torch.where(col_out, col - _MASKED, col)
    arg = (row[..., :, None] + col[..., None, :]).addcmul_(cross[..., :, None], dz[..., None, :])
    w = arg.clamp_min(_FLOOR).exp_().view(b, k, -1)
    acc = torch.bmm(w.transpose(1, 2), weighted.index_select(0, flat).view(b, k, -1))
    # A slab's list holds all of its Gaussians, so it can be normalised here, while it is in cache.
    density = acc[..., 0]
    return density, acc[..., 1:] / density.clamp_min(eps)[..., None]


def voxelize(means: torch.Tensor, covariances: torch.Tensor, opacities: torch.Tensor, features: torch.Tensor,
             grid: GridSpec, block_size: int = 8, max_pairs_per_chunk: int = 1 << 18, eps: float = 1e-6,
             checkpoint: bool | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Splat Gaussians into a voxel grid (GaussTR's aggregation).

    Every voxel centre ``x`` inside a Gaussian's axis-aligned box ``mean ± 3·sqrt(diag Σ)`` receives the
    weight ``w = o·exp(−½ (x−μ)ᵀ Σ⁻¹ (x−μ))`` (floored at ``o·e⁻⁸⁰``); ``density = Σ w`` and
    ``features = Σ w·f / max(density, eps)``.

    The grid is cut into slabs of ``1 × block_size × Z`` voxels (one x, ``block_size`` consecutive y, the
    whole column), each a contiguous run of the outputs. Each slab lists the Gaussians whose (clipped) box
    overlaps it, evaluates their weights densely from per-row and per-column tables and accumulates
    ``[density, features]`` with one batched matrix product, so there is no scatter. Slabs are processed
    longest list first in chunks of at most ``max_pairs_per_chunk`` voxel–Gaussian evaluations (one slab
    is never split). Peak memory: the outputs ``b·V'·(D+1)`` (``V'`` = grid with Y rounded up to whole
    slabs, ``b`` bytes per float; three times that with autograd, which keeps the chunk results until one
    copy), ``~60·I`` bytes for ``I`` slab–Gaussian
    intersections, and ``~4·b·E`` for the ``E`` evaluations of one chunk. With ``checkpoint`` (default:
    whenever autograd records) chunk intermediates are recomputed in backward instead of being stored.

    Args:
        means: ``[N, 3]`` in the grid's (ego) frame.
        covariances: ``[N, 3, 3]`` symmetric positive definite.
        opacities: ``[N]``.
        features: ``[N, D]``.
        grid: target :class:`~occbench.geometry.grid.GridSpec`.
        block_size: slab width along y in voxels (a speed knob; results do not depend on it).
        max_pairs_per_chunk: voxel–Gaussian evaluations per chunk (memory knob).
        checkpoint: recompute chunks in backward (``None``: when gradients are recorded).

    Returns:
        ``density`` ``[X, Y, Z]`` and ``features`` ``[X, Y, Z, D]``.
    """
    _check_inputs(means, covariances, opacities, features)
    if max_pairs_per_chunk <= 0 or block_size <= 0:
        raise ValueError(f"block_size and max_pairs_per_chunk must be positive, got {block_size}, "
                         f"{max_pairs_per_chunk}")
    if checkpoint is None:
        checkpoint = torch.is_grad_enabled() and any(
            t.requires_grad for t in (means, covariances, opacities, features))
    t = block_size
    (nx, ny, nz), dim, device, dtype = grid.shape, features.shape[1], means.device, means.dtype
    n_by = -(-ny // t)
    lo, hi = box_index_ranges(means, covariances, grid)
    with torch.no_grad():
        by_lo, by_hi = torch.div(lo[:, 1], t, rounding_mode="floor"), torch.div(hi[:, 1], t, rounding_mode="floor")
        span_x, span_y = (hi[:, 0] - lo[:, 0] + 1).clamp_min(0), (by_hi - by_lo + 1).clamp_min(0)
        counts = span_x * span_y * (hi[:, 2] >= lo[:, 2])
        total = int(counts.sum())
        # One entry per (Gaussian, slab) intersection, grouped by slab; slab x·n_by + by is one output row.
        owner = torch.repeat_interleave(torch.arange(means.shape[0], device=device), counts)
        local = torch.arange(total, device=device) - (torch.cumsum(counts, 0) - counts)[owner]
        ext = span_y[owner]
        slab_id = (lo[owner, 0] + local // ext) * n_by + by_lo[owner] + local % ext
        sorted_gid = owner[torch.argsort(slab_id, stable=True)]
        slab_count = torch.bincount(slab_id, minlength=nx * n_by)
        slab_start = torch.cumsum(slab_count, 0) - slab_count
        busy = torch.nonzero(slab_count, as_tuple=True)[0]
        busy = busy[torch.argsort(slab_count[busy], descending=True, stable=True)]
        busy_count = slab_count[busy].tolist()
    # Rows no Gaussian touches are zeroed alone: every other row is written exactly once.
    density = torch.empty(nx * n_by, t * nz, device=device, dtype=dtype)
    feats = torch.empty(nx * n_by, t * nz, dim, device=device, dtype=dtype)
    idle = (slab_count == 0).nonzero(as_tuple=True)[0]
    density.index_fill_(0, idle, 0)
    feats.index_fill_(0, idle, 0)
    if total > 0:
        origin = torch.tensor(grid.origin, dtype=dtype, device=device)
        size = torch.tensor(grid.voxel_size, dtype=dtype, device=device)
        inv = torch.linalg.inv(covariances)
        precision = torch.stack([inv[:, 0, 0], inv[:, 1, 1], inv[:, 2, 2], 0.5 * (inv[:, 0, 1] + inv[:, 1, 0]),
                                 0.5 * (inv[:, 0, 2] + inv[:, 2, 0]), 0.5 * (inv[:, 1, 2] + inv[:, 2, 1])], dim=-1)
        half = 3 * torch.diagonal(covariances, dim1=-2, dim2=-1).detach().clamp_min(0).sqrt()
        params = torch.cat([means, precision, half], dim=-1)
        weighted = opacities[:, None] * torch.cat([torch.ones_like(features[:, :1]), features], dim=-1)
        with torch.no_grad():
            cz = origin[2] + (torch.arange(nz, device=device, dtype=dtype) + 0.5) * size[2]
            offset = torch.arange(t, device=device, dtype=dtype) + 0.5
        record = torch.is_grad_enabled() and (params.requires_grad or weighted.requires_grad)
        done, per_slab, pieces = 0, t * nz, []
        while done < len(busy_count):
            k = busy_count[done]
            chunk = busy[done:done + max(1, max_pairs_per_chunk // (per_slab * k))]
            done += chunk.numel()
            with torch.no_grad():
                slot = torch.arange(k, device=device)
                slot_valid = slot[None] < slab_count[chunk, None]
                gid = sorted_gid[(slab_start[chunk, None] + slot[None]).clamp_max(total - 1)]
                cx = origin[0] + (torch.div(chunk, n_by, rounding_mode="floor").to(dtype) + 0.5) * size[0]
                cy = origin[1] + ((chunk % n_by * t).to(dtype)[:, None] + offset) * size[1]
            args = (gid, slot_valid, cx, cy, cz, params, weighted, eps)
            slab_density, slab_feats = (_checkpoint(_render_slabs, *args, use_reentrant=False) if checkpoint
                                        else _render_slabs(*args))
            if record:
                pieces.append((chunk, slab_density, slab_feats))
            else:
                density.index_copy_(0, chunk, slab_density)
                feats.index_copy_(0, chunk, slab_feats)
        if pieces:
            # One copy per output: in backward, every in-place copy into a tensor that already carries a
            # gradient clones that whole gradient, so copying chunk by chunk would cost O(chunks × grid).
            rows, slab_density, slab_feats = (torch.cat(p) for p in zip(*pieces, strict=True))
            density.index_copy_(0, rows, slab_density)
            feats.index_copy_(0, rows, slab_feats)
    return density.view(nx, n_by * t, nz)[:, :ny], feats.view(nx, n_by * t, nz, dim)[:, :ny]


def voxelize_loop_reference(means: torch.Tensor, covariances: torch.Tensor, opacities: torch.Tensor,
                            features: torch.Tensor, grid: GridSpec, eps: float = 1e-6,
                            whole_grid: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
    """A Python loop over Gaussians, the naive baseline for :func:`voxelize` (same rule, outputs and shapes).

    ``whole_grid=True`` is the structure of GaussTR's PyTorch voxelizer (``splat_into_3d``): every Gaussian
    is evaluated at every voxel of the grid and masked to its ±3σ box. ``whole_grid=False`` first clips each
    Gaussian to its box (skipping it if the box misses the volume), which is the per-Gaussian work of
    GaussTR's taichi kernel written as a Python loop: a much faster baseline.
    """
    _check_inputs(means, covariances, opacities, features)
    centres = grid.centers(device=means.device, dtype=means.dtype)
    origin = torch.tensor(grid.origin, dtype=means.dtype, device=means.device)
    size = torch.tensor(grid.voxel_size, dtype=means.dtype, device=means.device)
    last = torch.tensor(grid.shape, device=means.device) - 1
    density = torch.zeros(grid.shape, device=means.device, dtype=means.dtype)
    accum = torch.zeros(*grid.shape, features.shape[1], device=means.device, dtype=means.dtype)
    for g in range(means.shape[0]):
        half = 3 * torch.diagonal(covariances[g]).sqrt()
        box = (slice(None),) * 3
        if not whole_grid:
            lo = torch.ceil((means[g] - half - origin) / size - 0.5).long().clamp_min(0)
            hi = torch.minimum(torch.floor((means[g] + half - origin) / size - 0.5).long(), last)
            if bool((hi < lo).any()):
                continue
            box = tuple(slice(a, b + 1) for a, b in zip(lo.tolist(), hi.tolist(), strict=True))
        d = centres[box] - means[g]
        maha = (d[..., None, :] @ torch.linalg.inv(covariances[g]) @ d[..., None])[..., 0, 0]  # as GaussTR
        w = opacities[g] * torch.exp(-0.5 * maha) * (d.abs() <= half).all(-1)
        density[box] += w
        accum[box] += w[..., None] * features[g]
    return density, accum / density.clamp_min(eps)[..., None]
