title: Tiny table sharing a run with tiny_lr
source: tests
paper_data: none
base: tiny
metrics:
  iou: test/iou
rows:
  - name: fast
    label: the same config as tiny_lr/fast
    overrides: [model.optim.lr=0.05]
    paper: {iou: 50.0}
  - name: broken
    label: a row with an unknown key
    overrides: [model.no_such_knob=1]
