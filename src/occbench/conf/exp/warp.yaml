# @package _global_
# Table 6 'Base': fully self-supervised: frozen ResNet input and supervision, depth MLP, photometric warping.
defaults:
  - /exp_defaults/gaussian_pretrain
  - _self_

exp_name: warp
model:
  feature_input: resnet
  backbone:
    trainable: false   # §4.2.1: "Since we use ResNet features as input and as supervision target, we freeze the backbone"
  feature_sup: resnet
  feature_dim: 64
  gaussian_depth: mlp
  depth_sup: [warp]
