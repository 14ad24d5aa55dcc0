"""Tests for occbench.nn against independent references (brute-force loops, hand formulas)."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F
import torchvision

from occbench.nn import (
    FPN,
    AdaptiveBatchNorm3d,
    DeformableEncoder,
    DeformableEncoder3D,
    DeformAttn3D,
    MSDeformAttn2D,
    ResNetBackbone,
    UNet3D,
    ms_deform_attn_sample,
)


def _torchvision_features(net: torchvision.models.ResNet, img: torch.Tensor) -> list[torch.Tensor]:
    """C2..C5 of a plain torchvision ResNet with ImageNet normalisation done here."""
    mean = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
    std = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)
    x = net.maxpool(net.relu(net.bn1(net.conv1((img - mean) / std))))
    outs = []
    for layer in (net.layer1, net.layer2, net.layer3, net.layer4):
        x = layer(x)
        outs.append(x)
    return outs


def test_resnet18_fpn_shapes_and_strides():
    torch.manual_seed(0)
    backbone = ResNetBackbone(depth=18, weights=None)
    assert backbone.out_channels == [64, 128, 256, 512]
    img = torch.rand(2, 3, 64, 96)
    feats = backbone(img)
    expected = [(2, c, 64 // s, 96 // s) for c, s in zip([64, 128, 256, 512], [4, 8, 16, 32], strict=True)]
    assert [tuple(f.shape) for f in feats] == expected
    fpn = FPN(backbone.out_channels, 32)
    outs = fpn(feats)
    assert [tuple(o.shape) for o in outs] == [(2, 32, 64 // s, 96 // s) for s in (4, 8, 16, 32)]
    outs5 = FPN(backbone.out_channels, 32, num_outs=5)(feats)
    assert tuple(outs5[-1].shape) == (2, 32, 1, 2)
    # Odd sizes: stage sizes are ceil(H / stride); the FPN upsamples to the exact finer size.
    sub = ResNetBackbone(depth=18, out_indices=(2, 3))
    assert sub.out_channels == [128, 256]
    odd = sub(torch.rand(1, 3, 50, 70))
    assert [tuple(f.shape[-2:]) for f in odd] == [(7, 9), (4, 5)]
    assert [tuple(o.shape) for o in FPN(sub.out_channels, 16)(odd)] == [(1, 16, 7, 9), (1, 16, 4, 5)]


def test_deformable_pixel_decoder_shapes():
    torch.manual_seed(0)
    feats = [torch.randn(2, 32, h, w) for h, w in ((8, 12), (4, 6), (2, 3))]
    enc = DeformableEncoder(32, num_levels=3, num_layers=2, num_heads=4, num_points=2, ffn_dim=64)
    outs = enc(feats)
    assert [o.shape for o in outs] == [f.shape for f in feats]
    sum(o.sum() for o in outs).backward()
    assert enc.layers[0].attn.sampling_offsets.weight.grad is not None


def test_resnet_loads_state_dict_from_path(tmp_path):
    torch.manual_seed(0)
    reference = torchvision.models.resnet18().eval()
    with torch.no_grad():  # non-trivial BN statistics so a missed load would show
        for m in reference.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.2, 0.2)
                m.running_var.uniform_(0.5, 1.5)
    img = torch.rand(1, 3, 64, 64)
    with torch.no_grad():
        expected = _torchvision_features(reference, img)

    plain = tmp_path / "resnet18.pth"
    torch.save(reference.state_dict(), plain)
    backbone = ResNetBackbone(depth=18, weights=plain).eval()
    with torch.no_grad():
        for out, exp in zip(backbone(img), expected, strict=True):
            torch.testing.assert_close(out, exp)

    ckpt = tmp_path / "stage.ckpt"
    state = {f"model.backbone.{k}": v for k, v in reference.state_dict().items()}
    state["model.head.weight"] = torch.zeros(3)
    torch.save({"state_dict": state, "epoch": 3}, ckpt)
    backbone = ResNetBackbone(depth=18, weights=ckpt, prefix="model.backbone.", out_indices=(1, 2)).eval()
    with torch.no_grad():
        for out, exp in zip(backbone(img), expected[:2], strict=True):
            torch.testing.assert_close(out, exp)


def test_resnet_bad_state_dict_names_keys(tmp_path):
    state = torchvision.models.resnet18().state_dict()
    state["layer1.0.convX.weight"] = state.pop("layer1.0.conv1.weight")
    bad = tmp_path / "bad.pth"
    torch.save(state, bad)
    with pytest.raises(ValueError) as err:
        ResNetBackbone(depth=18, weights=bad)
    assert "layer1.0.conv1.weight" in str(err.value) and "layer1.0.convX.weight" in str(err.value)
    # A ResNet-50 state dict into a ResNet-18 names the mismatching keys too.
    r50 = tmp_path / "r50.pth"
    torch.save(torchvision.models.resnet50().state_dict(), r50)
    with pytest.raises(ValueError, match="layer1.0.conv3.weight"):
        ResNetBackbone(depth=18, weights=r50)
    with pytest.raises(ValueError, match="prefix"):
        ResNetBackbone(depth=18, weights=bad, prefix="model.backbone.")


def test_resnet_frozen_stays_eval():
    backbone = ResNetBackbone(depth=18, trainable=False)
    backbone.train()
    assert not any(p.requires_grad for p in backbone.parameters())
    assert not any(m.training for m in backbone.modules())
    before = backbone.bn1.running_mean.clone()
    backbone(torch.rand(2, 3, 32, 32))
    torch.testing.assert_close(backbone.bn1.running_mean, before)


def _bilinear_zero_pad(img: torch.Tensor, x: float, y: float) -> torch.Tensor:
    """Bilinear sample of ``img`` ``[C,H,W]`` at normalised ``(x, y)``; pixel centres at ``(i+0.5)/n``."""
    _, h, w = img.shape
    px, py = x * w - 0.5, y * h - 0.5
    x0, y0 = math.floor(px), math.floor(py)
    out = torch.zeros(img.shape[0], dtype=img.dtype)
    for dx in (0, 1):
        for dy in (0, 1):
            xi, yi = x0 + dx, y0 + dy
            wgt = (1 - abs(px - xi)) * (1 - abs(py - yi))
            if 0 <= xi < w and 0 <= yi < h:
                out += wgt * img[:, yi, xi]
    return out


def test_ms_deform_attn_sample_matches_bruteforce():
    g = torch.Generator().manual_seed(0)
    shapes = [(5, 7), (3, 4)]
    batch, heads, dim, queries, points = 2, 2, 3, 4, 3
    num_values = sum(h * w for h, w in shapes)
    value = torch.randn(batch, num_values, heads, dim, generator=g, dtype=torch.float64)
    # Locations slightly outside [0, 1] too, to exercise the zero padding.
    loc = torch.rand(batch, queries, heads, len(shapes), points, 2, generator=g, dtype=torch.float64)
    loc = loc * 1.2 - 0.1
    weights = torch.rand(batch, queries, heads, len(shapes), points, generator=g, dtype=torch.float64)
    out = ms_deform_attn_sample(value, torch.tensor(shapes), torch.tensor([0, 35]), loc, weights)
    expected = torch.zeros(batch, queries, heads, dim, dtype=torch.float64)
    starts = [0, 35]
    for b in range(batch):
        for q in range(queries):
            for m in range(heads):
                for lvl, (h, w) in enumerate(shapes):
                    img = value[b, starts[lvl]:starts[lvl] + h * w, m].T.reshape(dim, h, w)
                    for p in range(points):
                        x, y = loc[b, q, m, lvl, p].tolist()
                        expected[b, q, m] += weights[b, q, m, lvl, p] * _bilinear_zero_pad(img, x, y)
    torch.testing.assert_close(out, expected.reshape(batch, queries, heads * dim))
    with pytest.raises(ValueError):
        ms_deform_attn_sample(value, torch.tensor(shapes), torch.tensor([0, 30]), loc, weights)


def test_msdeformattn2d_zero_offsets_reads_reference_point():
    """Zero offsets, uniform weights and identity projections: output = bilinear value at the reference."""
    torch.manual_seed(0)
    attn = MSDeformAttn2D(4, num_heads=2, num_levels=1, num_points=2).double()
    with torch.no_grad():
        attn.sampling_offsets.bias.zero_()
        for proj in (attn.value_proj, attn.output_proj):
            proj.weight.copy_(torch.eye(4))
            proj.bias.zero_()
    img = torch.randn(4, 3, 5, dtype=torch.float64)
    value = img.flatten(1).T[None]
    ref = torch.tensor([[[[0.3, 0.6]], [[0.95, 0.1]]]], dtype=torch.float64)
    query = torch.randn(1, 2, 4, dtype=torch.float64)
    out = attn(query, ref, value, torch.tensor([[3, 5]]), torch.tensor([0]))
    expected = torch.stack([_bilinear_zero_pad(img, *ref[0, i, 0].tolist()) for i in range(2)])
    torch.testing.assert_close(out[0], expected)


def test_msdeformattn2d_offsets_are_in_pixels_of_each_level():
    """+1 pixel along x on level 0 and +1 pixel along y on level 1, uniform weights over the two samples."""
    attn = MSDeformAttn2D(2, num_heads=1, num_levels=2, num_points=1).double()
    with torch.no_grad():
        attn.sampling_offsets.bias.copy_(torch.tensor([1.0, 0.0, 0.0, 1.0]))
        for proj in (attn.value_proj, attn.output_proj):
            proj.weight.copy_(torch.eye(2))
            proj.bias.zero_()
    level0, level1 = torch.randn(2, 3, 5, dtype=torch.float64), torch.randn(2, 4, 2, dtype=torch.float64)
    value = torch.cat([level0.flatten(1), level1.flatten(1)], dim=1).T[None]
    # Pixel (row 1, col 2) of level 0 and (row 1, col 0) of level 1.
    ref = torch.tensor([[[[2.5 / 5, 1.5 / 3], [0.5 / 2, 1.5 / 4]]]], dtype=torch.float64)
    out = attn(torch.zeros(1, 1, 2, dtype=torch.float64), ref, value, torch.tensor([[3, 5], [4, 2]]),
               torch.tensor([0, 15]))
    torch.testing.assert_close(out[0, 0], 0.5 * (level0[:, 1, 3] + level1[:, 2, 0]))


def _trilinear_zero_pad(vol: torch.Tensor, x: float, y: float, z: float) -> torch.Tensor:
    """Trilinear sample of ``vol`` ``[C,X,Y,Z]`` at normalised ``(x, y, z)``; centres at ``(i+0.5)/n``."""
    _, nx, ny, nz = vol.shape
    p = (x * nx - 0.5, y * ny - 0.5, z * nz - 0.5)
    base = [math.floor(c) for c in p]
    out = torch.zeros(vol.shape[0], dtype=vol.dtype)
    for di in (0, 1):
        for dj in (0, 1):
            for dk in (0, 1):
                i, j, k = base[0] + di, base[1] + dj, base[2] + dk
                wgt = (1 - abs(p[0] - i)) * (1 - abs(p[1] - j)) * (1 - abs(p[2] - k))
                if 0 <= i < nx and 0 <= j < ny and 0 <= k < nz:
                    out += wgt * vol[:, i, j, k]
    return out


def test_deform_attn3d_zero_offsets_is_trilinear():
    g = torch.Generator().manual_seed(0)
    channels, size = 6, (5, 4, 3)  # distinct sizes catch an axis mix-up
    attn = DeformAttn3D(channels, num_heads=3, num_points=4).double()
    with torch.no_grad():
        attn.sampling_offsets.weight.zero_()
        attn.sampling_offsets.bias.zero_()
        attn.attention_weights.weight.zero_()
        attn.attention_weights.bias.zero_()
        for proj in (attn.value_proj, attn.output_proj):
            proj.weight.copy_(torch.eye(channels))
            proj.bias.zero_()
    volume = torch.randn(2, channels, *size, generator=g, dtype=torch.float64)
    ref = torch.rand(2, 7, 3, generator=g, dtype=torch.float64) * 1.1 - 0.05
    ref[0, 0] = torch.tensor([0.5 / 5, 2.5 / 4, 1.5 / 3], dtype=torch.float64)  # exactly voxel (0, 2, 1)
    query = torch.randn(2, 7, channels, generator=g, dtype=torch.float64)
    out = attn(query, ref, volume)
    expected = torch.stack([torch.stack([_trilinear_zero_pad(volume[b], *ref[b, n].tolist())
                                         for n in range(7)]) for b in range(2)])
    torch.testing.assert_close(out, expected)
    torch.testing.assert_close(out[0, 0], volume[0, :, 0, 2, 1])
    torch.testing.assert_close(attn(query, ref, volume, chunk_size=3), out)


def test_deform_attn3d_offsets_are_in_voxels_along_xyz():
    """A single point offset of +1 voxel along X reads the next voxel along X, not along Z."""
    channels, size = 2, (4, 3, 2)
    attn = DeformAttn3D(channels, num_heads=1, num_points=1).double()
    with torch.no_grad():
        attn.sampling_offsets.weight.zero_()
        attn.sampling_offsets.bias.copy_(torch.tensor([1.0, 0.0, 0.0]))
        for proj in (attn.value_proj, attn.output_proj):
            proj.weight.copy_(torch.eye(channels))
            proj.bias.zero_()
    volume = torch.randn(1, channels, *size, dtype=torch.float64)
    ref = torch.tensor([[[1.5 / 4, 0.5 / 3, 1.5 / 2]]], dtype=torch.float64)  # voxel (1, 0, 1)
    out = attn(torch.zeros(1, 1, channels, dtype=torch.float64), ref, volume)
    torch.testing.assert_close(out[0, 0], volume[0, :, 2, 0, 1])


def test_adabn_level_zero_is_batchnorm_plus_mlp_affine():
    torch.manual_seed(0)
    norm = AdaptiveBatchNorm3d(5, hidden=8)
    with torch.no_grad():
        for p in norm.mlp.parameters():
            p.normal_()
    x = torch.randn(3, 5, 4, 3, 2) * 2 + 1
    out = norm(x, torch.zeros(3))
    # MLP at level 0 by hand: SiLU(b1) through the second layer.
    hidden = F.silu(norm.mlp[0].bias)
    gamma_beta = norm.mlp[2].weight @ hidden + norm.mlp[2].bias
    gamma, beta = gamma_beta[:5], gamma_beta[5:]
    plain = F.batch_norm(x, None, None, training=True, eps=1e-5)
    expected = plain * (1 + gamma.view(1, 5, 1, 1, 1)) + beta.view(1, 5, 1, 1, 1)
    torch.testing.assert_close(out, expected, rtol=1e-5, atol=1e-5)
    # Different levels in one batch give different affines per sample.
    mixed = norm(x, torch.tensor([0.0, 1.0, 2.0]))
    torch.testing.assert_close(mixed[0], expected[0], rtol=1e-5, atol=1e-5)
    assert not torch.allclose(mixed[1], expected[1])
    # Freshly initialised, AdaBN is plain normalisation.
    torch.testing.assert_close(AdaptiveBatchNorm3d(5)(x, torch.rand(3)), plain, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("cond", [False, True])
def test_unet3d_odd_sizes_and_gradients(cond):
    torch.manual_seed(0)
    net = UNet3D(3, 4, num_levels=3, cond=cond)
    x = torch.randn(2, 3, 7, 5, 3, requires_grad=True)
    level = torch.tensor([0.0, 2.0]) if cond else None
    out = net(x, level)
    assert out.shape == (2, 4, 7, 5, 3)
    out.square().mean().backward()
    assert x.grad is not None and x.grad.abs().sum() > 0
    assert all(p.grad is not None for p in net.parameters())
    if cond:
        with pytest.raises(ValueError):
            net(x)


def test_deformable_encoder3d_runs_on_small_volume():
    torch.manual_seed(0)
    enc = DeformableEncoder3D(16, num_layers=2, num_heads=2, num_points=2, ffn_dim=32)
    volume = torch.randn(2, 16, 8, 8, 2, requires_grad=True)
    out = enc(volume)
    assert out.shape == volume.shape and torch.isfinite(out).all()
    out.sum().backward()
    assert volume.grad is not None
    enc.chunk_size = 20
    torch.testing.assert_close(enc(volume), out)
    with pytest.raises(ValueError):
        enc(torch.randn(1, 8, 4, 4, 2))
