# VisHall3D stage 1, VisFrontierNet (seed 000 §3), or the whole single-stage model of the baseline rows.
# Knob defaults follow the seed, else the public code luang321/vishall3d. Scale-dependent sizes: scale.vishall3d.
_target_: occbench.stages.visfrontier.VisFrontierStage
backbone:
  depth: ${scale.vishall3d.backbone_depth}     # 18 | 34 | 50 (paper) | 101
  weights: ${scale.vishall3d.backbone_weights} # imagenet | null | path to a state dict
  trainable: true
neck:
  channels: ${scale.vishall3d.neck_channels}   # FPN width
  deform_layers: ${scale.vishall3d.neck_deform_layers}  # MaskDINO-style deformable encoder layers (0 = FPN only)
  heads: 8
  points: 4
stride: ${scale.vishall3d.stride}              # 3-D volume stride w.r.t. the label grid (paper 4: 64x64x8)
channels: ${scale.vishall3d.channels}
feat_stride: 8                                 # stride of the fused 2-D feature map F2D
depth_bins: ${scale.vishall3d.depth_bins}      # Dp bins on [depth_min, depth_max)
depth_min: 0.0
depth_max: 51.2
theta_a: 3.5                                   # visibility margin (m): visible iff d_v < D(x_v, y_v) + theta_a
visibility: occlusion_aware                    # occlusion_aware | oov_only
udf: true                                      # true: UDF + RoI features; false: hard lifting
udf_beta: 10.0
udf_radius: 1.0
hard_lifting: project                          # udf=false: project (each voxel takes its pixel) | depth (public code)
refine: true                                   # Lift-Splat with Dp + 3-D deformable attention
refine_layers: 3
refine_heads: 4
refine_points: 4
refine_ffn: ${scale.vishall3d.refine_ffn}
volume_net: convs                              # convs (public code) | unet (single 3-D U-Net head)
unet_levels: ${scale.vishall3d.unet_levels}
visible_only: false                            # true when pre-training stage 1 for OcclusionMAE
ce_weight: 1.0
sem_scal_weight: 1.0
geo_scal_weight: 1.0
depth_loss_weight: ${scale.vishall3d.depth_loss_weight}
depth_sigma: 0.5
log_images: true
optim:
  lr: ${scale.vishall3d.lr}
  weight_decay: 1.0e-4
  warmup_iters: ${scale.vishall3d.warmup_iters}
  milestones: ${scale.vishall3d.milestones}
  gamma: 0.1
