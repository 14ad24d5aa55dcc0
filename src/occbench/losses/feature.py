"""Feature-rendering losses: cosine similarity to target features, after a shared PCA reduction (GaussTR)."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def cosine_feature_loss(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None,
                        eps: float = 1e-8) -> torch.Tensor:
    """Mean over pixels of ``1 − cos(pred, target)`` along the channel axis.

    Args:
        pred: ``[B, C, H, W]`` rendered features.
        target: ``[B, C, H, W]`` target features.
        mask: optional ``[B, H, W]`` bool of pixels to supervise.

    Returns:
        Scalar; 0 when the mask is empty.
    """
    if pred.dim() != 4 or pred.shape != target.shape:
        raise ValueError(f"expected pred and target [B,C,H,W] of one shape, got {tuple(pred.shape)}, "
                         f"{tuple(target.shape)}")
    dissimilarity = 1.0 - F.cosine_similarity(pred, target, dim=1, eps=eps)
    if mask is None:
        return dissimilarity.mean()
    if mask.shape != dissimilarity.shape:
        raise ValueError(f"mask must be [B,H,W]={tuple(dissimilarity.shape)}, got {tuple(mask.shape)}")
    mask = mask.bool()
    return (dissimilarity * mask).sum() / mask.sum().clamp(min=1)


def pca_reduce(render: torch.Tensor, target: torch.Tensor, q: int = 128,
               niter: int = 4) -> tuple[torch.Tensor, torch.Tensor]:
    """Project rendered and target features onto the top-``q`` principal axes of the target.

    As GaussTR: the basis ``V`` ``[C, q]`` comes from ``torch.pca_lowrank`` (float64, ``niter=4``) over all
    target vectors, with no gradient; both tensors are multiplied by it without mean subtraction.

    Args:
        render: ``[..., C]`` rendered features.
        target: ``[..., C]`` target features (any leading shape).
        q: number of components, at most ``min(C, number of target vectors)``.

    Returns:
        ``(render_q [..., q], target_q [..., q])``.
    """
    if render.shape[-1] != target.shape[-1]:
        raise ValueError(f"feature sizes differ: render {tuple(render.shape)}, target {tuple(target.shape)}")
    flat = target.detach().reshape(-1, target.shape[-1])
    if not 0 < q <= min(flat.shape):
        raise ValueError(f"q must be in [1, min(N={flat.shape[0]}, C={flat.shape[1]})], got {q}")
    with torch.no_grad():
        _, _, basis = torch.pca_lowrank(flat.double(), q=q, niter=niter)
    return render @ basis.to(render.dtype), target @ basis.to(target.dtype)
