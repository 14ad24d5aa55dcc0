# Scale preset: values the data, model and experiment configs read as ${scale.<part>.<key>}.
defaults:
  - data: smoke
  - vishall3d: smoke
  - gauss: smoke
  - _self_

name: smoke
