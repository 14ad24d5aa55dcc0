# @package _global_
# Table 8: semantic tuning of a frozen pre-trained Gaussian model on half of the training set.
# model.pretrained_ckpt = a checkpoint of a pre-training row (e.g. warp_lidar); model.unfreeze_feature_head=true
# gives the "U" rows.
defaults:
  - override /data: synthetic_surround
  - override /model: semantic_tuning
  - override /callbacks: with_early_stopping

exp_name: semantic_tuning
monitor: val/miou
monitor_mode: max
trainer:
  max_epochs: ${scale.gauss.tuning_epochs}
  gradient_clip_val: 35
data:
  train_fraction: 0.5      # the thesis tunes on half of the training set (every datamodule takes this key)
