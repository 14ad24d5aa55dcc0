# @package _global_
# Table 3 'RN BB': a trainable ResNet replaces the teacher input, still supervised by teacher features and depth. Its checkpoint is the 'distilled' ResNet of later rows.
defaults:
  - override /data: synthetic_surround
  - override /model: gaussian_pretrain
  - override /callbacks: with_early_stopping

exp_name: resnet_featup
monitor: val/iou
monitor_mode: max
trainer:
  max_epochs: ${scale.gauss.max_epochs}
  min_epochs: ${scale.gauss.min_epochs}      # paper scale: the whole schedule, the best-IoU epoch kept (§4.4)
  accumulate_grad_batches: ${scale.gauss.accumulate_grad_batches}   # paper scale: the effective batch 8 (§4.4)
  gradient_clip_val: 35        # GaussTR clips the gradient norm at 35
model:
  feature_input: resnet
  backbone:
    trainable: true
