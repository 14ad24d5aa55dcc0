# @package _global_
# Table 5 'ResNet + M3D sup': frozen ResNet input and supervision, depth MLP, teacher depth supervision.
defaults:
  - /exp_defaults/gaussian_pretrain
  - _self_

exp_name: resnet_depth_mlp
model:
  feature_input: resnet
  backbone:
    trainable: false   # §4.2.1: "Since we use ResNet features as input and as supervision target, we freeze the backbone"
  feature_sup: resnet
  feature_dim: 64
  gaussian_depth: mlp
