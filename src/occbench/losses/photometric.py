"""Self-supervised photometric losses in Monodepth2's conventions (re-derived, not copied).

SSIM uses a ``window×window`` box (uniform) kernel on reflection-padded inputs, as Monodepth2's ``SSIM``
layer does with 3×3 windows; here the default window is 7×7, as the thesis states (§2.6.2). The SSIM loss is
the thesis' ``1 − SSIM`` (§2.6.2) or Monodepth2's ``(1 − SSIM) / 2`` (``SSIM_LOSSES``).
"""

from __future__ import annotations

from typing import Literal, get_args

import torch
import torch.nn.functional as F

_C1 = 0.01**2
_C2 = 0.03**2
SsimLoss = Literal["thesis", "monodepth2"]
SSIM_LOSSES = get_args(SsimLoss)
Reduction = Literal["supervised", "all"]
REDUCTIONS = get_args(Reduction)


def _check_images(*images: torch.Tensor) -> None:
    first = images[0]
    if first.dim() != 4:
        raise ValueError(f"expected images [B,C,H,W], got {tuple(first.shape)}")
    for other in images[1:]:
        if other.shape != first.shape:
            raise ValueError(f"image shapes differ: {tuple(first.shape)} vs {tuple(other.shape)}")


def ssim_map(x: torch.Tensor, y: torch.Tensor, window: int = 7) -> torch.Tensor:
    """Per-pixel, per-channel SSIM with a uniform ``window×window`` kernel and reflection padding.

    Means, variances and covariance are box averages (population statistics); ``C1 = 0.01²`` and
    ``C2 = 0.03²`` assume images in ``[0, 1]``.

    Args:
        x: ``[B, C, H, W]``.
        y: ``[B, C, H, W]``.
        window: odd window size, smaller than twice each image side.

    Returns:
        ``[B, C, H, W]`` SSIM (1 for identical images).
    """
    _check_images(x, y)
    if window < 1 or window % 2 == 0:
        raise ValueError(f"window must be odd and positive, got {window}")
    pad = window // 2
    if min(x.shape[-2:]) <= pad:
        raise ValueError(f"images {tuple(x.shape[-2:])} are too small for reflection padding of {pad}")
    x = F.pad(x, [pad] * 4, mode="reflect")
    y = F.pad(y, [pad] * 4, mode="reflect")

    def box(t: torch.Tensor) -> torch.Tensor:
        return F.avg_pool2d(t, window, stride=1)

    mu_x, mu_y = box(x), box(y)
    var_x = box(x * x) - mu_x * mu_x
    var_y = box(y * y) - mu_y * mu_y
    cov = box(x * y) - mu_x * mu_y
    num = (2 * mu_x * mu_y + _C1) * (2 * cov + _C2)
    den = (mu_x * mu_x + mu_y * mu_y + _C1) * (var_x + var_y + _C2)
    return num / den


def photometric_error(pred: torch.Tensor, target: torch.Tensor, alpha: float = 0.85,
                      window: int = 7, ssim: str = "thesis") -> torch.Tensor:
    """Reprojection error ``α·L_SSIM + (1 − α)·|pred − target|``, channel means (the thesis' ``L_warp``, §4.2.2).

    ``ssim="thesis"``: ``L_SSIM = 1 − SSIM`` (§2.6.2), clamped to its range ``[0, 2]``; ``"monodepth2"``:
    ``(1 − SSIM) / 2`` clamped to ``[0, 1]``, as Monodepth2's ``SSIM`` layer returns it. The thesis' form
    weighs the structural term twice as much against the L1 term.

    Args:
        pred: ``[B, 3, H, W]``.
        target: ``[B, 3, H, W]``.
        alpha: the weight λ of the SSIM term (0.85, §4.2.2).
        window: SSIM window (7, §2.6.2).
        ssim: ``thesis`` | ``monodepth2``.

    Returns:
        ``[B, 1, H, W]``.
    """
    _check_images(pred, target)
    if ssim not in SSIM_LOSSES:
        raise ValueError(f"ssim must be one of {SSIM_LOSSES}, got {ssim!r}")
    dissimilarity = 1.0 - ssim_map(pred, target, window)
    dssim = dissimilarity.clamp(0.0, 2.0) if ssim == "thesis" else (dissimilarity / 2.0).clamp(0.0, 1.0)
    l1 = (pred - target).abs().mean(1, keepdim=True)
    return alpha * dssim.mean(1, keepdim=True) + (1.0 - alpha) * l1


def reprojection_loss(target: torch.Tensor, warped: list[torch.Tensor], sources: list[torch.Tensor],
                      valid: list[torch.Tensor], automask: bool = True, noise: float = 1e-5,
                      seed: int | None = 0, window: int = 7, ssim: str = "thesis",
                      reduction: str = "supervised") -> tuple[torch.Tensor, torch.Tensor]:
    """Per-pixel minimum reprojection loss over source frames, with Monodepth2's auto-masking.

    Each source's error is :func:`photometric_error` of its warp against the target; an invalid warp
    (outside the source image or behind its camera) cannot win the minimum. With ``automask`` the
    identity errors of the *un-warped* sources compete too (plus ``noise·N(0,1)`` to break ties, drawn
    from a generator seeded with ``seed`` so runs are repeatable; ``seed=None`` uses the global RNG and
    ``noise=0`` disables it): a pixel is supervised only where some valid warp beats every identity
    error, i.e. it moves relative to the camera.

    ``reduction="supervised"``: the mean of the minimum warp error over the supervised pixels (the thesis,
    §4.2.2: masked pixels' loss "is not counted"); ``"all"``: its sum over the supervised pixels divided by
    every pixel, Monodepth2's normalisation (Monodepth2 averages the minimum over all pixels, where the
    masked ones hold identity errors without gradient: the same gradient, a value lower by those errors).

    Args:
        target: ``[B, 3, H, W]`` target frame.
        warped: list of ``[B, 3, H, W]``, each source warped into the target view.
        sources: list of ``[B, 3, H, W]`` un-warped source frames (same order).
        valid: list of ``[B, 1, H, W]`` bool masks of valid warps.
        ssim: the SSIM loss of :func:`photometric_error`.
        reduction: ``supervised`` | ``all``.

    Returns:
        ``(loss, mask)``: scalar loss and ``[B, 1, H, W]`` bool mask of supervised pixels.
    """
    if reduction not in REDUCTIONS:
        raise ValueError(f"reduction must be one of {REDUCTIONS}, got {reduction!r}")
    if not warped or len(warped) != len(sources) or len(warped) != len(valid):
        raise ValueError(f"warped, sources and valid must be non-empty lists of equal length, got "
                         f"{len(warped)}, {len(sources)}, {len(valid)}")
    _check_images(target, *warped, *sources)
    b, _, h, w = target.shape
    for v in valid:
        if v.shape != (b, 1, h, w):
            raise ValueError(f"valid masks must be [{b},1,{h},{w}], got {tuple(v.shape)}")
    errors = torch.cat([photometric_error(p, target, window=window, ssim=ssim) for p in warped], dim=1)
    errors = torch.where(torch.cat(valid, dim=1).bool(), errors, torch.full_like(errors, float("inf")))
    best, _ = errors.min(dim=1, keepdim=True)
    supervised = torch.isfinite(best)
    if automask:
        with torch.no_grad():
            identity = torch.cat([photometric_error(s, target, window=window, ssim=ssim) for s in sources],
                                 dim=1)
            if noise > 0:
                generator = None
                if seed is not None:
                    generator = torch.Generator(device=identity.device).manual_seed(seed)
                identity = identity + noise * torch.randn(identity.shape, generator=generator,
                                                          device=identity.device, dtype=identity.dtype)
            supervised = supervised & (best < identity.min(dim=1, keepdim=True).values)
    count = supervised.sum().clamp(min=1) if reduction == "supervised" else supervised.numel()
    return torch.where(supervised, best, torch.zeros_like(best)).sum() / count, supervised


def edge_aware_smoothness(depth: torch.Tensor, img: torch.Tensor, min_depth: float = 1e-3) -> torch.Tensor:
    """Edge-aware smoothness of mean-normalised inverse depth (Monodepth2's ``get_smooth_loss``).

    ``d = 1/max(depth, min_depth)`` divided by its per-image mean; the loss is
    ``mean|∂x d|·exp(−mean_c|∂x I|) + mean|∂y d|·exp(−mean_c|∂y I|)`` with forward differences.

    Args:
        depth: ``[B, 1, H, W]`` depth (0 or tiny values are clamped to ``min_depth``).
        img: ``[B, 3, H, W]`` image.

    Returns:
        Scalar.
    """
    if depth.dim() != 4 or depth.shape[1] != 1 or img.dim() != 4 or img.shape[-2:] != depth.shape[-2:] \
            or img.shape[0] != depth.shape[0]:
        raise ValueError(f"expected depth [B,1,H,W] and img [B,C,H,W], got {tuple(depth.shape)}, "
                         f"{tuple(img.shape)}")
    disp = 1.0 / depth.clamp(min=min_depth)
    disp = disp / (disp.mean(dim=(2, 3), keepdim=True) + 1e-7)
    grad_dx = (disp[..., :, :-1] - disp[..., :, 1:]).abs()
    grad_dy = (disp[..., :-1, :] - disp[..., 1:, :]).abs()
    grad_ix = (img[..., :, :-1] - img[..., :, 1:]).abs().mean(1, keepdim=True)
    grad_iy = (img[..., :-1, :] - img[..., 1:, :]).abs().mean(1, keepdim=True)
    return (grad_dx * torch.exp(-grad_ix)).mean() + (grad_dy * torch.exp(-grad_iy)).mean()
