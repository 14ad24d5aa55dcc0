# @package _global_
# Table 6 'Base L': warp plus L1 LiDAR depth supervision.
defaults:
  - /exp_defaults/gaussian_pretrain
  - _self_

exp_name: warp_lidar
model:
  feature_input: resnet
  backbone:
    trainable: false   # §4.2.1: "Since we use ResNet features as input and as supervision target, we freeze the backbone"
  feature_sup: resnet
  feature_dim: 64
  gaussian_depth: mlp
  depth_sup: [warp, lidar]
  lidar_loss: l1
