# @package _global_
# VisHall3D, full model (VisHall3D §2-§5): VisFrontierNet (UDF + RoI pooling, refinement by 3-D deformable
# attention into the Dp-weighted frustum) and OcclusionMAE with structured noise and AdaBN, trained from
# scratch in one run. docs/vishall3d.md lists every component's source and knob.
defaults:
  - override /data: synthetic_mono
  - override /model: occlusion_mae

exp_name: vishall3d
monitor: val/miou
monitor_mode: max
trainer:
  max_epochs: ${scale.vishall3d.max_epochs}
data:
  batch_size: ${scale.vishall3d.batch_size}
