model_checkpoint:
  _target_: occbench.callbacks.RunCheckpoint   # Lightning's ModelCheckpoint that follows a moved run directory
  dirpath: ${paths.output_dir}/checkpoints
  filename: "epoch_{epoch:03d}"
  monitor: ${monitor}
  mode: ${monitor_mode}
  save_top_k: 1
  save_last: true             # last.ckpt every epoch: what resume=true continues from
  auto_insert_metric_name: false
  enable_version_counter: false  # a resumed run rewrites epoch_XXX.ckpt instead of adding epoch_XXX-v1.ckpt
