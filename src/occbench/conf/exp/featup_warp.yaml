# @package _global_
# Table 4 'Warp': as featup_depth_mlp with photometric warping instead of teacher depth supervision.
defaults:
  - override /data: synthetic_surround
  - override /model: gaussian_pretrain
  - override /callbacks: with_early_stopping

exp_name: featup_warp
monitor: val/iou
monitor_mode: max
trainer:
  max_epochs: ${scale.gauss.max_epochs}
  min_epochs: ${scale.gauss.min_epochs}      # paper scale: the whole schedule, the best-IoU epoch kept (§4.4)
  accumulate_grad_batches: ${scale.gauss.accumulate_grad_batches}   # paper scale: the effective batch 8 (§4.4)
  gradient_clip_val: 35        # GaussTR clips the gradient norm at 35
model:
  gaussian_depth: mlp
  depth_sup: [warp]
