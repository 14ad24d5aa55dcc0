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


def _render_blocks(gid: torch.Tensor, slot_valid: torch.Tensor, cx: torch.Tensor, cy: torch.Tensor,
                   cz: torch.Tensor, means: torch.Tensor, precision: torch.Tensor, half: torch.Tensor,
                   opacities: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
    """Dense evaluation of ``B`` blocks of ``t³`` voxels against their ``K`` listed Gaussians.

    Args:
        gid: ``[B, K]`` Gaussian ids, ``slot_valid`` ``[B, K]`` false on padding slots.
        cx, cy, cz: ``[B, t]`` voxel-centre coordinates of each block along each axis.
        means ``[N, 3]``, precision ``[N, 6]`` (``P00, P11, P22, P01, P02, P12`` of ``Σ⁻¹``), half ``[N, 3]``
        (``3σ`` per axis), opacities ``[N]``, features ``[N, F]``.

    Returns:
        ``[B, t³, F]``: ``Σ_k w_k f_k`` per voxel, voxels in ``(x, y, z)`` row-major order.
    """
    b, k = gid.shape
    flat = gid.reshape(-1)
    mu = means.index_select(0, flat).reshape(b, k, 3, 1)
    p = precision.index_select(0, flat).reshape(b, k, 6, 1)
    lim = half.index_select(0, flat).reshape(b, k, 3, 1)
    dx, dy, dz = cx[:, None] - mu[:, :, 0], cy[:, None] - mu[:, :, 1], cz[:, None] - mu[:, :, 2]  # [B, K, t]
    # The quadratic form of a voxel box is separable into three 2-D tables; voxels outside the ±3σ box get
    # +inf there, so their weight exp(−½·inf) is exactly 0.
    q_xy = (p[:, :, 0, :, None] * (dx * dx)[..., :, None] + p[:, :, 1, :, None] * (dy * dy)[..., None, :]
            + 2 * p[:, :, 3, :, None] * dx[..., :, None] * dy[..., None, :])
    q_xz = p[:, :, 2, :, None] * (dz * dz)[..., None, :] + 2 * p[:, :, 4, :, None] * dx[..., :, None] * dz[..., None, :]
    q_yz = 2 * p[:, :, 5, :, None] * dy[..., :, None] * dz[..., None, :]
    with torch.no_grad():
        in_x, in_y, in_z = dx.abs() <= lim[:, :, 0], dy.abs() <= lim[:, :, 1], dz.abs() <= lim[:, :, 2]
        in_xy = in_x[..., :, None] & in_y[..., None, :] & slot_valid[:, :, None, None]
    q_xy = torch.where(in_xy, q_xy, torch.inf)
    q_xz = torch.where(in_z[..., None, :], q_xz, torch.inf)
    q = q_xy[..., None] + q_xz[..., :, None, :] + q_yz[..., None, :, :]  # [B, K, t, t, t]
    o = opacities.index_select(0, flat).reshape(b, k, 1)
    w = torch.exp(-0.5 * q.reshape(b, k, -1)) * o
    return torch.bmm(w.transpose(1, 2), features.index_select(0, flat).reshape(b, k, -1))


def voxelize(means: torch.Tensor, covariances: torch.Tensor, opacities: torch.Tensor, features: torch.Tensor,
             grid: GridSpec, block_size: int = 4, max_pairs_per_chunk: int = 1 << 18, eps: float = 1e-6,
             checkpoint: bool | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Splat Gaussians into a voxel grid (GaussTR's aggregation).

    Every voxel centre ``x`` inside a Gaussian's axis-aligned box ``mean ± 3·sqrt(diag Σ)`` receives the
    weight ``w = o·exp(−½ (x−μ)ᵀ Σ⁻¹ (x−μ))``; ``density = Σ w`` and ``features = Σ w·f / max(density, eps)``.

    Like the renderer, the grid is cut into ``block_size³`` blocks; each block lists the Gaussians whose
    (clipped) box overlaps it, evaluates the weights densely from separable per-axis tables and
    accumulates ``[density, features]`` with one batched matrix product, so there is no scatter. Blocks are
    processed longest list first in chunks of at most ``max_pairs_per_chunk`` voxel–Gaussian evaluations
    (one block is never split). Peak memory: the padded output ``b·V'·(D+1)`` (``V'`` = grid rounded up to
    whole blocks, ``b`` bytes per float; twice that with autograd), ``~60·I`` bytes for ``I``
    block–Gaussian intersections, and ``~4·b·E`` for the ``E`` evaluations of one chunk. With
    ``checkpoint`` (default: whenever autograd records) chunk intermediates are recomputed in backward
    instead of being stored.

    Args:
        means: ``[N, 3]`` in the grid's (ego) frame.
        covariances: ``[N, 3, 3]`` symmetric positive definite.
        opacities: ``[N]``.
        features: ``[N, D]``.
        grid: target :class:`~occbench.geometry.grid.GridSpec`.
        block_size: block edge in voxels (a speed knob; results do not depend on it).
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
    dim, device, dtype = features.shape[1], means.device, means.dtype
    blocks = [-(-s // t) for s in grid.shape]
    n_blocks, vox = blocks[0] * blocks[1] * blocks[2], t**3
    # Column 0 accumulates the density, columns 1.. the weighted features.
    out = torch.zeros(blocks[0], t, blocks[1], t, blocks[2], t, 1 + dim, device=device, dtype=dtype)
    lo, hi = box_index_ranges(means, covariances, grid)
    with torch.no_grad():
        b_lo, b_hi = torch.div(lo, t, rounding_mode="floor"), torch.div(hi, t, rounding_mode="floor")
        span = (b_hi - b_lo + 1).clamp_min(0) * (hi >= lo).all(-1, keepdim=True)
        counts = span.prod(-1)
        total = int(counts.sum())
    if total > 0:
        origin = torch.tensor(grid.origin, dtype=dtype, device=device)
        size = torch.tensor(grid.voxel_size, dtype=dtype, device=device)
        inv = torch.linalg.inv(covariances)
        precision = torch.stack([inv[:, 0, 0], inv[:, 1, 1], inv[:, 2, 2], 0.5 * (inv[:, 0, 1] + inv[:, 1, 0]),
                                 0.5 * (inv[:, 0, 2] + inv[:, 2, 0]), 0.5 * (inv[:, 1, 2] + inv[:, 2, 1])], dim=-1)
        ones_features = torch.cat([torch.ones_like(features[:, :1]), features], dim=-1)
        with torch.no_grad():
            half = 3 * torch.diagonal(covariances, dim1=-2, dim2=-1).clamp_min(0).sqrt()
            # One entry per (Gaussian, block) intersection, grouped by block.
            owner = torch.repeat_interleave(torch.arange(means.shape[0], device=device), counts)
            local = torch.arange(total, device=device) - (torch.cumsum(counts, 0) - counts)[owner]
            ext = span[owner]
            bz = b_lo[owner, 2] + local % ext[:, 2]
            rest = local // ext[:, 2]
            by, bx = b_lo[owner, 1] + rest % ext[:, 1], b_lo[owner, 0] + rest // ext[:, 1]
            block_id = (bx * blocks[1] + by) * blocks[2] + bz
            order = torch.argsort(block_id, stable=True)
            sorted_gid = owner[order]
            block_count = torch.bincount(block_id, minlength=n_blocks)
            block_start = torch.cumsum(block_count, 0) - block_count
            busy = torch.nonzero(block_count, as_tuple=True)[0]
            busy = busy[torch.argsort(block_count[busy], descending=True, stable=True)]
            busy_count = block_count[busy].tolist()
            offset = torch.arange(t, device=device, dtype=dtype) + 0.5
        done = 0
        while done < len(busy_count):
            k = busy_count[done]
            chunk = busy[done:done + max(1, max_pairs_per_chunk // (vox * k))]
            done += chunk.numel()
            with torch.no_grad():
                slot = torch.arange(k, device=device)
                slot_valid = slot[None] < block_count[chunk, None]
                gid = sorted_gid[(block_start[chunk, None] + slot[None]).clamp_max(total - 1)]
                cbx = torch.div(chunk, blocks[1] * blocks[2], rounding_mode="floor")
                cby = torch.div(chunk, blocks[2], rounding_mode="floor") % blocks[1]
                cbz = chunk % blocks[2]
                centres = [origin[a] + ((c * t).to(dtype)[:, None] + offset) * size[a]
                           for a, c in enumerate((cbx, cby, cbz))]
            args = (gid, slot_valid, *centres, means, precision, half, opacities, ones_features)
            values = _checkpoint(_render_blocks, *args, use_reentrant=False) if checkpoint else _render_blocks(*args)
            out.permute(0, 2, 4, 1, 3, 5, 6)[cbx, cby, cbz] = values.reshape(-1, t, t, t, 1 + dim)
    out = out.reshape(blocks[0] * t, blocks[1] * t, blocks[2] * t, 1 + dim)
    out = out[: grid.shape[0], : grid.shape[1], : grid.shape[2]]
    density = out[..., 0]
    if out.requires_grad:
        return density, out[..., 1:] / density.clamp_min(eps)[..., None]
    density = density.clone()
    return density, out[..., 1:].div_(density.clamp_min(eps)[..., None])  # in place: the largest tensor


def voxelize_loop_reference(means: torch.Tensor, covariances: torch.Tensor, opacities: torch.Tensor,
                            features: torch.Tensor, grid: GridSpec,
                            eps: float = 1e-6) -> tuple[torch.Tensor, torch.Tensor]:
    """GaussTR's approach, the naive baseline for :func:`voxelize` (same rule, outputs and shapes).

    A Python loop over Gaussians: each computes its ±3σ box, skips it if it misses the volume, clips it
    to the grid, inverts its covariance and adds its weights to the box's slice of the volume.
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
        lo = torch.ceil((means[g] - half - origin) / size - 0.5).long().clamp_min(0)
        hi = torch.minimum(torch.floor((means[g] + half - origin) / size - 0.5).long(), last)
        if bool((hi < lo).any()):
            continue
        (x0, y0, z0), (x1, y1, z1) = lo.tolist(), hi.tolist()
        box = (slice(x0, x1 + 1), slice(y0, y1 + 1), slice(z0, z1 + 1))
        d = centres[box] - means[g]
        maha = (d[..., None, :] @ torch.linalg.inv(covariances[g]) @ d[..., None])[..., 0, 0]  # as GaussTR
        w = opacities[g] * torch.exp(-0.5 * maha) * (d.abs() <= half).all(-1)
        density[box] += w
        accum[box] += w[..., None] * features[g]
    return density, accum / density.clamp_min(eps)[..., None]
