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
