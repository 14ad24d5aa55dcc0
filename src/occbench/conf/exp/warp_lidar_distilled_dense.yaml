# @package _global_
# Table 7 'LiDAR supervision + distilled ResNet': warp_lidar_distilled with 4/3 as many Gaussians (2400 for six views) and a 37.5% smaller maximum scale.
defaults:
  - /exp_defaults/gaussian_pretrain
  - _self_

exp_name: warp_lidar_distilled_dense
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
  gaussians_per_view: ${scale.gauss.gaussians_per_view_dense}
  max_scale_factor: 0.625
