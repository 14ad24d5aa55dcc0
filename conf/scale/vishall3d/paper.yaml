# VisHall3D at the paper's settings: 384x1280 input, 256x256x32 grid, AdamW 1e-4 / 1e-4, 30 epochs, batch 4.
max_epochs: 30
batch_size: 4
lr: 1.0e-4
warmup_iters: 0
milestones: [20, 25]            # public code conf.yaml
backbone_depth: 50
backbone_weights: imagenet
neck_channels: 256
neck_deform_layers: 6           # MaskDINO's pixel decoder depth
channels: 256                   # public code dim_unet
stride: 4                       # 64x64x8 volume
depth_bins: 128                 # 0.4 m bins on 0-51.2 m
refine_ffn: 512
unet_levels: 3
mae_channel_mults: [1, 2, 2]    # our U-Net uses plain double 3x3x3 convs, not the code's bottlenecks: this
                                # width keeps the total near the paper's 127.8M parameters (120.6M)
depth_loss_weight: 1.0e-3       # public code
