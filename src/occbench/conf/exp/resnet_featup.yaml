# @package _global_
# Table 3 'RN BB': a trainable ResNet replaces the teacher input, still supervised by teacher features and depth. Its checkpoint is the 'distilled' ResNet of later rows.
defaults:
  - /exp_defaults/gaussian_pretrain
  - _self_

exp_name: resnet_featup
model:
  feature_input: resnet
  backbone:
    trainable: true
