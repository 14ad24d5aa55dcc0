# @package _global_
# VisHall3D ablation baseline (seed 000 §3): ResNet + neck, hard-assignment lifting, a single 3-D U-Net head
# supervised on the whole grid. Ablation rows add model.udf=true, then model.refine=true.
defaults:
  - override /data: synthetic_mono
  - override /model: visfrontier

exp_name: vishall3d_baseline
monitor: val/miou
monitor_mode: max
model:
  udf: false
  refine: false
  volume_net: unet
trainer:
  max_epochs: ${scale.vishall3d.max_epochs}
data:
  batch_size: ${scale.vishall3d.batch_size}
