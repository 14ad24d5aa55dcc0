# @package _global_
# Table 7 'LiDAR supervision + original ResNet': warp_lidar with 4/3 as many Gaussians (2400 for six views) and a 37.5% smaller maximum scale.
defaults:
  - /exp_defaults/gaussian_pretrain
  - _self_

exp_name: warp_lidar_dense
model:
  feature_input: resnet
  backbone:
    trainable: false   # §4.2.1: "Since we use ResNet features as input and as supervision target, we freeze the backbone"
  feature_sup: resnet
  feature_dim: 64
  gaussian_depth: mlp
  depth_sup: [warp, lidar]
  lidar_loss: l1
  gaussians_per_view: ${scale.gauss.gaussians_per_view_dense}
  max_scale_factor: 0.625
