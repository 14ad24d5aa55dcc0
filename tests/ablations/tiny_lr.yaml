title: Tiny learning-rate table
source: tests
paper_data: none
base: tiny
reference_row: fast
metrics:
  iou: test/iou
  miou: test/miou
rows:
  - name: fast
    label: lr 0.05
    overrides: [model.optim.lr=0.05]
    paper: {iou: 50.0, miou: 40.0}
  - name: slow
    label: lr 0.001, starting from the fast row
    overrides: ["model.optim.lr=0.001", "model.init_from={ckpt:fast}"]
    needs: [fast]
    paper: {iou: 45.0, miou: 35.0}
  - name: same_as_fast
    label: identical to the fast row of tiny_twin
    overrides: [model.optim.lr=0.05]
    paper: {iou: 50.0}
