# @package _global_
# Table 7 'LiDAR supervision + distilled ResNet': warp_lidar_distilled with 4/3 as many Gaussians (2400 for six views) and a 37.5% smaller maximum scale.
defaults:
  - override /data: synthetic_surround
  - override /model: gaussian_pretrain
  - override /callbacks: with_early_stopping

exp_name: warp_lidar_distilled_dense
monitor: val/iou
monitor_mode: max
trainer:
  max_epochs: ${scale.gauss.max_epochs}
  min_epochs: ${scale.gauss.min_epochs}      # paper scale: the whole schedule, the best-IoU epoch kept (§4.4)
  accumulate_grad_batches: ${scale.gauss.accumulate_grad_batches}   # paper scale: the effective batch 8 (§4.4)
  gradient_clip_val: 35        # GaussTR clips the gradient norm at 35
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
