# @package _global_
# Table 3 'RN BB+sup': frozen ResNet input and ResNet-stage feature supervision (64-d Gaussian features); teacher depth.
defaults:
  - /exp_defaults/gaussian_pretrain
  - _self_

exp_name: resnet_sup
model:
  feature_input: resnet
  backbone:
    trainable: false   # §4.2.1: "Since we use ResNet features as input and as supervision target, we freeze the backbone"
  feature_sup: resnet
  feature_dim: 64
