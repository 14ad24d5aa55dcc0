# @package _global_
# Table 8: semantic tuning of a frozen pre-trained Gaussian model on half of the training set.
# model.pretrained_ckpt = a checkpoint of a pre-training row (e.g. warp_lidar); model.unfreeze_feature_head=true
# gives the "U" rows.
defaults:
  - override /data: synthetic_surround
  - override /model: semantic_tuning
  - override /callbacks: with_early_stopping

exp_name: semantic_tuning
monitor: val/miou
monitor_mode: max
trainer:
  max_epochs: ${scale.gauss.tuning_epochs}
  min_epochs: ${scale.gauss.tuning_min_epochs}   # paper scale: the whole schedule, the best checkpoint kept
  accumulate_grad_batches: ${scale.gauss.accumulate_grad_batches}   # paper scale: the effective batch 8 (§4.4)
  gradient_clip_val: 35
data:
  # §4.2.5: "semantic tuning is done on half of the Occ3D-nuScenes training set". data=occ3d_nuscenes keeps a
  # seeded random half of whole scenes (its train_subset_seed, 0 unless +data.train_subset_seed=N; the
  # datamodule's train_subset lists them); the synthetic data its first half, every sample its own scene.
  train_fraction: 0.5
