# `python -m occbench.evaluate ckpt=PATH [split=val|test] [data=...]`: the run's own resolved config is
# loaded from the checkpoint's run directory; anything given here overrides it.
defaults:
  - _self_
  - paths: default
  - scale: smoke
  - hydra: default
  - data: null              # optional: evaluate on another dataset config

ckpt: ???
split: test
exp_name: evaluate
