# @package _global_
# Table 6 'Base D+L': warp_lidar with the distilled ResNet (model.distilled_ckpt = a resnet_featup checkpoint).
defaults:
  - override /data: synthetic_surround
  - override /model: gaussian_pretrain
  - override /callbacks: with_early_stopping

exp_name: warp_lidar_distilled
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
