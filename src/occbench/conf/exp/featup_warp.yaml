# @package _global_
# Table 4 'Warp': as featup_depth_mlp with photometric warping instead of teacher depth supervision.
defaults:
  - /exp_defaults/gaussian_pretrain
  - _self_

exp_name: featup_warp
model:
  gaussian_depth: mlp
  depth_sup: [warp]
