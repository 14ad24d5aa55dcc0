# @package _global_
# Table 4 'M3D sup': teacher features in and as supervision; a depth MLP places the Gaussians; teacher depth supervision.
defaults:
  - override /data: synthetic_surround
  - override /model: gaussian_pretrain
  - override /callbacks: with_early_stopping

exp_name: featup_depth_mlp
monitor: val/iou
monitor_mode: max
trainer:
  max_epochs: ${scale.gauss.max_epochs}
  min_epochs: ${scale.gauss.min_epochs}      # paper scale: the whole schedule, the best-IoU epoch kept (§4.4)
  accumulate_grad_batches: ${scale.gauss.accumulate_grad_batches}   # paper scale: the effective batch 8 (§4.4)
  gradient_clip_val: 35        # GaussTR clips the gradient norm at 35
model:
  gaussian_depth: mlp
