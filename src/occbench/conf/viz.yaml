# `python -m occbench.viz ckpt=PATH [split=val|test|train] [index=N] [out=FILE]`: the qualitative figure of one
# sample (input image(s), ground truth and prediction rendered in 3-D from behind and above the ego vehicle).
# The checkpoint's run config (beside checkpoints/) names the stage and the dataset, as for occbench.evaluate.
defaults:
  - _self_
  - paths: default
  - scale: smoke
  - data: null              # optional: another dataset config
  - override hydra/job_logging: stdout

ckpt: ???
split: val
index: 0                    # sample of the split
out: null                   # the PNG; default <run>/figures/<split>_<index>.png
render_width: 480           # pixels per 3-D render (its height follows from the grid's projection)
elevation: 40.0             # degrees of the view above the horizontal
distance: 1.5               # eye distance from the grid centre, in grid widths

hydra:
  run:
    dir: .                  # writes nothing but the figure
  output_subdir: null
  job:
    chdir: false
  help:
    app_name: occbench.viz
    header: |
      occbench.viz: the qualitative figure of one sample of a trained run.
      Usage: python -m occbench.viz ckpt=PATH [split=val] [index=0] [out=FILE] [key=value ...]
    footer: ""
