"""OcclusionMAE's spatial noise of a label volume, never vertical: structured local shifts (the paper) or
per-voxel jitter (the public code)."""

from __future__ import annotations

from collections.abc import Sequence

import torch


def _local_shift_index(num_lines: int, length: int, level: torch.Tensor,
                       generator: torch.Generator | None) -> torch.Tensor:
    """Random bijections of ``length`` positions on each of ``num_lines`` lines, each moving by ≤ ``level``.

    A line is tiled, from a random phase, into windows of ``w`` positions (``w`` drawn per line in
    ``[2, 2·level]``); every window lying wholly inside the line is rolled by ``r`` with
    ``w − level ≤ r ≤ level``, i.e. its two runs of ``r`` and ``w − r`` positions swap places. So contiguous
    structures move together (a shift), every position moves by at most ``level`` and nothing is duplicated
    or lost.

    Args:
        num_lines: number of independent lines ``L``.
        length: positions per line ``n``.
        level: ``[L]`` int64 maximal displacement per line (0 = identity).

    Returns:
        ``[L, n]`` int64 ``src`` such that ``out[i] = in[src[i]]``.
    """
    device = level.device
    pos = torch.arange(length, device=device).expand(num_lines, length)
    lvl = level.clamp(min=0)[:, None]
    active = lvl >= 1
    # Window length uniform in [2, 2·level]; lines at level 0 keep w = 1 and stay put.
    u = torch.rand(num_lines, 1, generator=generator, device=device)
    width = torch.where(active, 2 + (u * (2 * lvl - 1)).long().clamp(max=2 * lvl - 2), torch.ones_like(lvl))
    phase = (torch.rand(num_lines, 1, generator=generator, device=device) * width).long()
    shifted = pos + phase
    window, offset = shifted // width, shifted % width
    lo = (width - lvl).clamp(min=0)
    hi = torch.minimum(lvl, width)
    # One roll per (line, window); length + 1 windows cover any phase.
    draw = torch.rand(num_lines, length + 1, generator=generator, device=device)
    roll = lo + (draw * (hi - lo + 1)).long().clamp(max=(hi - lo).expand(-1, length + 1))
    roll = roll.gather(1, window)
    start = window * width - phase
    inside = (start >= 0) & (start + width <= length)
    dest = torch.where(inside, start + (offset + roll) % width, pos)
    src = torch.empty_like(dest)
    src.scatter_(1, dest, pos.clone())
    return src


def structured_noise(labels: torch.Tensor, max_shift: int, level: torch.Tensor | None = None,
                     axes: Sequence[int] = (0, 1), coherent_columns: bool = True,
                     generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Perturb a label volume by local horizontal shifts (VisHall3D's structured noise).

    The volume is first permuted along X (lines at fixed ``y``), then along Y (lines at fixed ``x``), each
    pass by the bijection of :func:`_local_shift_index`, so every voxel ends up at most ``level`` voxels
    away along each horizontal axis, at the same height, with its label unchanged; the class histogram is
    kept exactly. With ``coherent_columns`` every vertical column moves as a whole; otherwise each height
    has its own shifts (closer to the per-voxel jitter of the public code).

    Args:
        labels: ``[B, X, Y, Z]`` integer volume (any values: classes, mask tokens).
        max_shift: largest level in voxels; the level of each sample is drawn uniformly in
            ``{0, ..., max_shift}`` unless ``level`` is given.
        level: optional ``[B]`` integer levels in ``[0, max_shift]``.
        axes: horizontal axes to shift along, a subset of ``(0, 1)`` (0 = X forward, the depth direction;
            1 = Y left). The public code shifts along X only: ``axes=(0,)``.
        coherent_columns: share the shifts across all heights of a column.
        generator: random generator for reproducibility.

    Returns:
        ``(noised [B, X, Y, Z], level [B] float)`` with the level in voxels.
    """
    if labels.dim() != 4:
        raise ValueError(f"expected labels [B,X,Y,Z], got {tuple(labels.shape)}")
    if max_shift < 0:
        raise ValueError(f"max_shift must be >= 0, got {max_shift}")
    if not set(axes) <= {0, 1}:
        raise ValueError(f"axes must be horizontal (a subset of (0, 1)), got {tuple(axes)}")
    batch, size_x, size_y, size_z = labels.shape
    device = labels.device
    if level is None:
        level = (torch.rand(batch, generator=generator, device=device) * (max_shift + 1)).long().clamp(max=max_shift)
    else:
        if level.shape != (batch,):
            raise ValueError(f"expected level [{batch}], got {tuple(level.shape)}")
        level = level.to(device).round().long()
        if bool((level < 0).any()) or bool((level > max_shift).any()):
            raise ValueError(f"level must be in [0, {max_shift}], got {level.tolist()}")
    out = labels
    heights = 1 if coherent_columns else size_z
    for axis in sorted(set(axes)):
        # Move the shifted axis last: [B, other, Z, n]; lines are (b, other[, z]).
        moved = out.movedim(axis + 1, -1)
        other = moved.shape[1]
        length = moved.shape[-1]
        lines = batch * other * heights
        src = _local_shift_index(lines, length, level.repeat_interleave(other * heights), generator)
        src = src.view(batch, other, heights, length).expand(batch, other, size_z, length)
        out = moved.gather(-1, src).movedim(-1, axis + 1)
    return out.contiguous(), level.float()


def jitter_noise(labels: torch.Tensor, max_shift: float, axis: int = 0,
                 generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-voxel jitter along one horizontal axis, as the VisHall3D code (``models/modules/Hmae.py`` L124-148).

    Every voxel draws its own displacement ``δ ~ U(−max_shift, max_shift)`` and takes the label found at
    ``floor(clamp(i + δ, 0, n − 1))`` along ``axis``; unlike :func:`structured_noise` this is no bijection
    (labels can be duplicated or lost) and neighbours move independently. Heights never mix.

    Args:
        labels: ``[B, X, Y, Z]`` integer volume.
        max_shift: largest displacement in voxels (the code's ``max_v`` = 3).
        axis: 0 (X, the depth direction, the code's choice) or 1 (Y).
        generator: random generator for reproducibility.

    Returns:
        ``(noised [B, X, Y, Z], displacement [B, X, Y, Z] float)`` with the displacement in voxels.
    """
    if labels.dim() != 4:
        raise ValueError(f"expected labels [B,X,Y,Z], got {tuple(labels.shape)}")
    if max_shift < 0:
        raise ValueError(f"max_shift must be >= 0, got {max_shift}")
    if axis not in (0, 1):
        raise ValueError(f"axis must be horizontal (0 or 1), got {axis}")
    length = labels.shape[axis + 1]
    displacement = (torch.rand(labels.shape, generator=generator, device=labels.device) * 2 - 1) * max_shift
    shape = [1, 1, 1, 1]
    shape[axis + 1] = length
    pos = torch.arange(length, device=labels.device, dtype=displacement.dtype).view(shape)
    src = (pos + displacement).clamp(0, length - 1).long()
    return labels.gather(axis + 1, src), displacement
