# @package _global_
# Table 2 'GaussTR (reimp.)': teacher (FeatUp-like) features in and as supervision, teacher (Metric3D-like) depth places the Gaussians and supervises the rendered depth.
# GaussTR's decoder (model.decoder_variant=gausstr) and zero-shot head (model.zero_shot.head=gausstr) are the model defaults.
defaults:
  - override /data: synthetic_surround
  - override /model: gaussian_pretrain
  - override /callbacks: with_early_stopping

exp_name: gausstr
monitor: val/iou
monitor_mode: max
trainer:
  max_epochs: ${scale.gauss.max_epochs}
  min_epochs: ${scale.gauss.min_epochs}      # paper scale: the whole schedule, the best-IoU epoch kept (§4.4)
  accumulate_grad_batches: ${scale.gauss.accumulate_grad_batches}   # paper scale: the effective batch 8 (§4.4)
  gradient_clip_val: 35        # GaussTR clips the gradient norm at 35
