# @package _global_
# VisHall3D stage 1 alone, trained on its visible set for a later OcclusionMAE run:
#   exp=vishall3d model.stage1_ckpt=<this run's best.ckpt> [model.joint=false]
defaults:
  - override /data: synthetic_mono
  - override /model: visfrontier

exp_name: vishall3d_stage1
monitor: val/visible/miou
monitor_mode: max
model:
  visible_only: true
trainer:
  max_epochs: ${scale.vishall3d.max_epochs}
data:
  batch_size: ${scale.vishall3d.batch_size}
