defaults:
  - model_checkpoint
  - rich_progress_bar
  - lr_monitor
  - voxel_figure
  - _self_
