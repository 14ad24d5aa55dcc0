# VisHall3D on a CPU in minutes: small backbone, coarse grid, few epochs (synthetic mono data).
max_epochs: 15
batch_size: 2
lr: 1.0e-3
warmup_iters: 10
milestones: [12]
backbone_depth: 18
backbone_weights: null
neck_channels: 64
neck_deform_layers: 0
channels: 32
stride: 2
depth_bins: 32
refine_ffn: 64
unet_levels: 2
mae_channel_mults: null
depth_loss_weight: 0.1
