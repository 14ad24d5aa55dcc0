# @package _global_
# What every Gaussian pre-training experiment of conf/exp/ shares (the thesis §4.4 and GaussTR's schedule):
# the surround synthetic data, the stage, early stopping on val/iou, and the trainer settings.
defaults:
  - override /data: synthetic_surround
  - override /model: gaussian_pretrain
  - override /callbacks: with_early_stopping

monitor: val/iou
monitor_mode: max
trainer:
  max_epochs: ${scale.gauss.max_epochs}
  min_epochs: ${scale.gauss.min_epochs}      # paper scale: the whole schedule, the best-IoU epoch kept (§4.4)
  accumulate_grad_batches: ${scale.gauss.accumulate_grad_batches}   # paper scale: the effective batch 8 (§4.4)
  gradient_clip_val: 35        # GaussTR clips the gradient norm at 35
