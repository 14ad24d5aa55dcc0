"""Reusable plain-PyTorch building blocks: backbones, necks, deformable attention, AdaBN, 3D U-Net."""

from occbench.nn.adabn import AdaptiveBatchNorm3d
from occbench.nn.backbones import ResNetBackbone
from occbench.nn.blocks import MLP, ConvNormAct3d, sine_positional_encoding_2d, sine_positional_encoding_3d
from occbench.nn.deform_attn import DeformableEncoder3D, DeformAttn3D, MSDeformAttn2D, ms_deform_attn_sample
from occbench.nn.necks import FPN, DeformableEncoder
from occbench.nn.unet3d import UNet3D

__all__ = [
    "FPN",
    "MLP",
    "AdaptiveBatchNorm3d",
    "ConvNormAct3d",
    "DeformAttn3D",
    "DeformableEncoder",
    "DeformableEncoder3D",
    "MSDeformAttn2D",
    "ResNetBackbone",
    "UNet3D",
    "ms_deform_attn_sample",
    "sine_positional_encoding_2d",
    "sine_positional_encoding_3d",
]
