"""Stand-ins for what foundation models give the real pipelines: an input depth map with stereo-like or
Metric3D-like error, FeatUp-like teacher features from fixed class prototypes, and the prototypes as
text embeddings (zero-shot classification by dot product works as with CLIP)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from kornia.filters import gaussian_blur2d

STEREO_BASELINE = 0.54  # KITTI stereo baseline (m)
TEACHER_STRIDE = 16


def _smooth_noise(shape: tuple[int, int, int], cell: int, generator: torch.Generator) -> torch.Tensor:
    """Unit-variance-ish noise ``[V, H, W]`` correlated over about ``cell`` pixels."""
    v, h, w = shape
    coarse = torch.randn(v, 1, max(1, -(-h // cell)) + 1, max(1, -(-w // cell)) + 1, generator=generator)
    return F.interpolate(coarse, size=(h, w), mode="bilinear", align_corners=False)[:, 0]


def stereo_depth(depth: torch.Tensor, focal: float, generator: torch.Generator, disparity_sigma: float = 0.3,
                 baseline: float = STEREO_BASELINE) -> torch.Tensor:
    """Stereo-network-like depth: Gaussian disparity error (so depth error grows with z²) that is partly
    spatially correlated, and foreground fattening at depth edges.

    Args:
        depth: ``[V, H, W]`` ground truth (0 = none).
        focal: full-resolution focal length (px) of the stereo rig, so errors do not depend on image size.

    Returns:
        ``[V, H, W]`` (0 where ``depth`` is 0).
    """
    if depth.dim() != 3:
        raise ValueError(f"depth must be [V,H,W], got {tuple(depth.shape)}")
    valid = depth > 0
    disparity = focal * baseline / depth.clamp(min=1e-3)
    noise = 0.6 * _smooth_noise(tuple(depth.shape), 8, generator) + 0.8 * torch.randn(depth.shape, generator=generator)
    noisy = focal * baseline / (disparity + disparity_sigma * noise).clamp(min=0.5)
    far = torch.where(valid, noisy, torch.zeros_like(noisy))
    near = -F.max_pool2d(-torch.where(valid, noisy, torch.full_like(noisy, 1e4))[:, None], 3, 1, 1)[:, 0]
    high = F.max_pool2d(far[:, None], 3, 1, 1)[:, 0]
    edge = valid & (high > 1.15 * near)
    return torch.where(edge, near, far)


def metric3d_depth(depth: torch.Tensor, generator: torch.Generator, scale_sigma: float = 0.06,
                   relative_sigma: float = 0.04) -> torch.Tensor:
    """Monocular-metric-depth-like error: one scale error per image, a smooth relative error field and a
    blur (σ ≈ W/400 px) that mixes depths across edges.

    Args:
        depth: ``[V, H, W]`` ground truth (0 = none).

    Returns:
        ``[V, H, W]`` (0 where ``depth`` is 0).
    """
    if depth.dim() != 3:
        raise ValueError(f"depth must be [V,H,W], got {tuple(depth.shape)}")
    views, height, width = depth.shape
    valid = (depth > 0).float()[:, None]
    sigma = max(0.5, width / 400)
    ksize = 2 * int(3 * sigma) + 1
    blur = gaussian_blur2d(depth[:, None] * valid, (ksize, ksize), (sigma, sigma))
    weight = gaussian_blur2d(valid, (ksize, ksize), (sigma, sigma))
    blurred = (blur / weight.clamp(min=1e-6))[:, 0]
    scale = torch.exp(scale_sigma * torch.randn(views, 1, 1, generator=generator))
    field = torch.exp(relative_sigma * _smooth_noise((views, height, width), max(4, height // 4), generator))
    return torch.where(depth > 0, blurred * scale * field, torch.zeros_like(depth))


def class_prototypes(num_classes: int, dim: int, seed: int = 0) -> torch.Tensor:
    """Fixed unit prototype vectors of the classes plus one for the sky (last row), with a shared component
    so that classes are correlated (cosine ≈ 0.17) like CLIP text embeddings.

    Returns:
        ``[C + 1, D]``.
    """
    if num_classes < 1 or dim < 1:
        raise ValueError(f"need num_classes >= 1 and dim >= 1, got {num_classes}, {dim}")
    generator = torch.Generator().manual_seed(10_007 * dim + num_classes + seed)
    shared = F.normalize(torch.randn(dim, generator=generator), dim=0)
    own = F.normalize(torch.randn(num_classes + 1, dim, generator=generator), dim=1)
    return F.normalize(own + 0.45 * shared, dim=1)


def teacher_features(classes: torch.Tensor, prototypes: torch.Tensor, generator: torch.Generator,
                     noise: float = 0.3, stride: int = TEACHER_STRIDE) -> torch.Tensor:
    """FeatUp-like low-resolution features: per cell the area-weighted mix of the prototypes of the classes
    it covers, blurred over neighbouring cells, plus Gaussian noise of total norm ≈ ``noise``.

    Args:
        classes: ``[V, H, W]`` int64 class ids in ``[0, C)``, or ``C`` (or any negative value) for the sky.
        prototypes: ``[C + 1, D]`` (last row = sky).

    Returns:
        ``[V, D, H / stride, W / stride]``, rounded to float16 precision (the cache stores it so).
    """
    views, height, width = classes.shape
    num, dim = prototypes.shape
    if height % stride or width % stride:
        raise ValueError(f"image size {height}x{width} is not a multiple of the feature stride {stride}")
    h, w = height // stride, width // stride
    cls = torch.where((classes < 0) | (classes >= num - 1), num - 1, classes)
    rows = torch.arange(height)[:, None] // stride * w + torch.arange(width)[None] // stride
    cell = torch.arange(views)[:, None, None] * (h * w) + rows
    hist = torch.zeros(views * h * w * num)
    hist.scatter_add_(0, (cell * num + cls).reshape(-1), torch.ones(classes.numel()))
    frac = hist.view(views, h, w, num).permute(0, 3, 1, 2) / (stride * stride)
    frac = gaussian_blur2d(frac, (3, 3), (0.6, 0.6), border_type="replicate")
    feat = torch.einsum("vchw,cd->vdhw", frac, prototypes)
    feat = feat + noise / dim**0.5 * torch.randn(feat.shape, generator=generator)
    return feat.half().float()
