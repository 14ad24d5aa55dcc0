# @package _global_
# Table 7 'No LiDAR supervision + original ResNet': warp with 4/3 as many Gaussians (2400 for six views) and a 37.5% smaller maximum scale.
defaults:
  - /exp_defaults/gaussian_pretrain
  - _self_

exp_name: warp_dense
model:
  feature_input: resnet
  backbone:
    trainable: false   # §4.2.1: "Since we use ResNet features as input and as supervision target, we freeze the backbone"
  feature_sup: resnet
  feature_dim: 64
  gaussian_depth: mlp
  depth_sup: [warp]
  gaussians_per_view: ${scale.gauss.gaussians_per_view_dense}
  max_scale_factor: 0.625
