# @package _global_
# Table 6 'Only L': LiDAR is the only depth supervision (no warping).
defaults:
  - /exp_defaults/gaussian_pretrain
  - _self_

exp_name: lidar_only
model:
  feature_input: resnet
  backbone:
    trainable: false   # §4.2.1: "Since we use ResNet features as input and as supervision target, we freeze the backbone"
  feature_sup: resnet
  feature_dim: 64
  gaussian_depth: mlp
  depth_sup: [lidar]
  lidar_loss: l1
