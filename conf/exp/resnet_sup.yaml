# @package _global_
# Table 3 'RN BB+sup': frozen ResNet input and ResNet-stage feature supervision (64-d Gaussian features); teacher depth.
defaults:
  - override /data: synthetic_surround
  - override /model: gaussian_pretrain
  - override /callbacks: with_early_stopping

exp_name: resnet_sup
monitor: val/iou
monitor_mode: max
trainer:
  max_epochs: ${scale.gauss.max_epochs}
  gradient_clip_val: 35        # GaussTR clips the gradient norm at 35
model:
  feature_input: resnet
  feature_sup: resnet
  feature_dim: 64
