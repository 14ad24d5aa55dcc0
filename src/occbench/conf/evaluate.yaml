# `python -m occbench.evaluate ckpt=PATH [split=val|test] [data=...]`: the run's own resolved config is
# loaded from the checkpoint's run directory; anything given here overrides it. Results go under the run
# that wrote the checkpoint: <run>/evaluate/<split>_<time>/metrics.json.
defaults:
  - paths: default
  - scale: smoke
  - hydra: default
  - data: null              # optional: evaluate on another dataset config
  - _self_                  # last: its hydra.run.dir replaces the training one

ckpt: ???
split: test
data_overrides: {}          # keys merged into the data config used, e.g. +data_overrides.num_test=64
exp_name: evaluate

hydra:
  run:
    dir: ${occbench.run_of:${ckpt},${paths.root_dir}/outputs/evaluate}/evaluate/${split}_${now:%Y-%m-%d_%H-%M-%S}
