# Gaussian pre-training at the thesis' / GaussTR's settings (432×768 input; seed 001 §4.4).
max_epochs: 24
tuning_epochs: 24
tuning_lr: 2.0e-4                 # the thesis gives no tuning schedule: GaussTR's
lr: 2.0e-4
weight_decay: 5.0e-3
warmup_iters: 200
milestones: [16]
gaussians_per_view: 300
gaussians_per_view_dense: 400     # table 7: 2400 Gaussians for six views
embed_dim: 256
ffn_dim: 2048
backbone_depth: 50
backbone_weights: imagenet
scale_base_px: 7.5
render_stride: 1
