# @package _global_
# Table 3 'D RN BB+sup': as resnet_sup with the distilled ResNet (model.distilled_ckpt = a resnet_featup checkpoint).
defaults:
  - /exp_defaults/gaussian_pretrain
  - _self_

exp_name: resnet_sup_distilled
model:
  feature_input: distilled
  distilled_ckpt: ???
  backbone:
    trainable: false   # §4.2.1: "Then, we freeze this modified ResNet instead and train with its features as both input and supervision"
  feature_sup: resnet
  feature_dim: 64
