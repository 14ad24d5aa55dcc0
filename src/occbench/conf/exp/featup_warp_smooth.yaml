# @package _global_
# Table 4 'Warp+smooth': featup_warp plus the edge-aware smoothness loss.
defaults:
  - /exp_defaults/gaussian_pretrain
  - _self_

exp_name: featup_warp_smooth
model:
  gaussian_depth: mlp
  depth_sup: [warp, smooth]
