# Opt in with `callbacks=with_early_stopping` or `+callbacks/early_stopping@callbacks=early_stopping`.
early_stopping:
  _target_: lightning.pytorch.callbacks.EarlyStopping
  monitor: ${monitor}
  mode: ${monitor_mode}
  patience: 5
  min_delta: 0.0
