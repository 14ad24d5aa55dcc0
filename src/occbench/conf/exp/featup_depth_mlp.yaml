# @package _global_
# Table 4 'M3D sup': teacher features in and as supervision; a depth MLP places the Gaussians; teacher depth supervision.
defaults:
  - /exp_defaults/gaussian_pretrain
  - _self_

exp_name: featup_depth_mlp
model:
  gaussian_depth: mlp
