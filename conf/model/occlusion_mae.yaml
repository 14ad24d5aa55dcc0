# VisHall3D: VisFrontierNet (stage 1, supervised on its visible set) + OcclusionMAE (seed 000 §4).
defaults:
  - visfrontier
  - _self_

_target_: occbench.stages.occlusion_mae.OcclusionMAEStage
omae: true                      # false: single stage-1 head on the whole grid
denoise: true                   # structured noise + AdaBN; false removes both
max_shift: 3                    # largest noise level (voxels)
noise_axes: [0, 1]              # horizontal axes shifted: [0, 1] seed (depth + lateral) | [0] public code
coherent_columns: true          # whole vertical columns move together
fuse: concat                    # concat (seed) | add (public code) with the visible context F_vis
mae_channels: null              # null = stage-1 channels
embed_dim: 8
mae_unet_levels: ${scale.vishall3d.unet_levels}
mae_channel_mults: ${scale.vishall3d.mae_channel_mults}  # U-Net widths per level (null: 1, 2, 4)
unet_cond: false                # also condition every U-Net block on the noise level
joint: true                     # train stage 1 jointly; false freezes it (needs stage1_ckpt)
stage1_ckpt: null               # VisFrontierStage checkpoint, or null to train both from scratch in one run
stage1_loss_weight: 1.0
