# Scale preset: values the data, model and experiment configs read as ${scale.<part>.<key>}.
defaults:
  - data: paper
  - vishall3d: paper
  - gauss: paper
  - _self_

name: paper
