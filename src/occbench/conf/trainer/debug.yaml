# One train and one validation batch, no checkpoints written: a quick check that a config runs.
defaults:
  - cpu
fast_dev_run: true
