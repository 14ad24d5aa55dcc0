defaults:
  - model_checkpoint
  - rich_progress_bar
  - lr_monitor
  - _self_
