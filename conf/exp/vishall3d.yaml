# @package _global_
# VisHall3D, full model (seed 000): VisFrontierNet (UDF + RoI, Lift-Splat + 3-D deformable refinement)
# and OcclusionMAE with structured noise and AdaBN, trained from scratch in one run.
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
