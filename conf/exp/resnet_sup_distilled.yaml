# @package _global_
# Table 3 'D RN BB+sup': as resnet_sup with the distilled ResNet (model.distilled_ckpt = a resnet_featup checkpoint).
defaults:
  - override /data: synthetic_surround
  - override /model: gaussian_pretrain
  - override /callbacks: with_early_stopping

exp_name: resnet_sup_distilled
monitor: val/iou
monitor_mode: max
trainer:
  max_epochs: ${scale.gauss.max_epochs}
  gradient_clip_val: 35        # GaussTR clips the gradient norm at 35
model:
  feature_input: distilled
  distilled_ckpt: ???
  feature_sup: resnet
  feature_dim: 64
