"""3-D Gaussian parameterisation: quaternions (w, x, y, z), rotation matrices and covariances."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def quat_to_rotmat(quats: torch.Tensor) -> torch.Tensor:
    """Rotation matrices of (not necessarily unit) quaternions.

    Args:
        quats: ``[..., 4]`` quaternions ``(w, x, y, z)``; normalised here, as gsplat does.

    Returns:
        ``[..., 3, 3]`` rotation matrices.
    """
    if quats.shape[-1] != 4:
        raise ValueError(f"quats must be [..., 4] (w, x, y, z), got {tuple(quats.shape)}")
    w, x, y, z = F.normalize(quats, dim=-1).unbind(-1)
    rows = [
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ]
    return torch.stack(rows, dim=-1).reshape(*quats.shape[:-1], 3, 3)


def rotmat_to_quat(rotmats: torch.Tensor) -> torch.Tensor:
    """Unit quaternions of rotation matrices (Shepperd's method, stable for every rotation).

    Args:
        rotmats: ``[..., 3, 3]`` rotation matrices.

    Returns:
        ``[..., 4]`` unit quaternions ``(w, x, y, z)`` with ``w >= 0``.
    """
    if rotmats.shape[-2:] != (3, 3):
        raise ValueError(f"rotmats must be [..., 3, 3], got {tuple(rotmats.shape)}")
    m = rotmats
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    # Four candidate solutions, each dividing by 4·(its pivot component); the largest pivot is stable.
    pivots = torch.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22,
                          1 - m00 - m11 + m22], dim=-1).clamp_min(1e-12).sqrt()
    d21, d02, d10 = m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]
    s10, s02, s21 = m[..., 1, 0] + m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0], m[..., 2, 1] + m[..., 1, 2]
    p0, p1, p2, p3 = pivots.unbind(-1)
    candidates = torch.stack([
        torch.stack([p0 * p0, d21, d02, d10], dim=-1) / (2 * p0[..., None]),
        torch.stack([d21, p1 * p1, s10, s02], dim=-1) / (2 * p1[..., None]),
        torch.stack([d02, s10, p2 * p2, s21], dim=-1) / (2 * p2[..., None]),
        torch.stack([d10, s02, s21, p3 * p3], dim=-1) / (2 * p3[..., None]),
    ], dim=-2)  # [..., 4 candidates, 4]
    best = pivots.argmax(dim=-1)
    index = best[..., None, None].expand(*best.shape, 1, 4)
    quat = torch.take_along_dim(candidates, index, dim=-2)[..., 0, :]
    quat = F.normalize(quat, dim=-1)
    return torch.where(quat[..., :1] < 0, -quat, quat)


def covariance(scales: torch.Tensor, quats: torch.Tensor) -> torch.Tensor:
    """Covariances ``R S Sᵀ Rᵀ`` of Gaussians given per-axis scales (standard deviations) and rotations.

    Args:
        scales: ``[N, 3]`` standard deviations along the Gaussian's local axes.
        quats: ``[N, 4]`` quaternions ``(w, x, y, z)`` (normalised here).

    Returns:
        ``[N, 3, 3]`` symmetric positive semi-definite covariances.
    """
    if scales.ndim != 2 or scales.shape[-1] != 3 or quats.shape != (scales.shape[0], 4):
        raise ValueError(f"expected scales [N,3] and quats [N,4], got {tuple(scales.shape)}, "
                         f"{tuple(quats.shape)}")
    m = quat_to_rotmat(quats) * scales[:, None, :]
    return m @ m.transpose(-1, -2)
