# @package _global_
# Table 6 'Only L': LiDAR is the only depth supervision (no warping).
defaults:
  - override /data: synthetic_surround
  - override /model: gaussian_pretrain
  - override /callbacks: with_early_stopping

exp_name: lidar_only
monitor: val/iou
monitor_mode: max
trainer:
  max_epochs: ${scale.gauss.max_epochs}
  gradient_clip_val: 35        # GaussTR clips the gradient norm at 35
model:
  feature_input: resnet
  feature_sup: resnet
  feature_dim: 64
  gaussian_depth: mlp
  depth_sup: [lidar]
  lidar_loss: l1
