# @package _global_
# Table 6 'Base D+L': warp_lidar with the distilled ResNet (model.distilled_ckpt = a resnet_featup checkpoint).
defaults:
  - /exp_defaults/gaussian_pretrain
  - _self_

exp_name: warp_lidar_distilled
model:
  feature_input: distilled
  distilled_ckpt: ???
  backbone:
    trainable: false   # §4.2.1: "Then, we freeze this modified ResNet instead and train with its features as both input and supervision"
  feature_sup: resnet
  feature_dim: 64
  gaussian_depth: mlp
  depth_sup: [warp, lidar]
  lidar_loss: l1
