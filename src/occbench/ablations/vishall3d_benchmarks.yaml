# VisHall3D on the two benchmarks' test splits (VisHall3D §5), with the peers it cites as reference
# rows. Our rows run the full model on the synthetic mono data unless data=semantickitti / kitti360 is
# configured (e.g. `make ablations TABLES=vishall3d_benchmarks ARGS="data=semantickitti data.root=..."`).
title: VisHall3D benchmark results (test splits)
source: VisHall3D (Lu et al., 2025), benchmark table (§5)
paper_data: SemanticKITTI test / SSCBench-KITTI-360 test
base: vishall3d
metrics:
  iou: test/iou
  miou: test/miou
rows:
  - name: vishall3d_semantickitti
    label: VisHall3D, SemanticKITTI test
    overrides: []
    paper: {iou: 46.50, miou: 17.46}
  - name: vishall3d_kitti360
    label: VisHall3D, SSCBench-KITTI-360 test (paper); ours on the same data as the row above
    overrides: []
    paper: {iou: 49.12, miou: 20.95}
    note: our number repeats the synthetic run unless data=kitti360 is given for this table
  - name: cgformer_semantickitti
    label: CGFormer, SemanticKITTI test
    reference: true
    paper: {iou: 44.41, miou: 16.63}
  - name: cgformer_kitti360
    label: CGFormer, SSCBench-KITTI-360 test
    reference: true
    paper: {iou: 48.07, miou: 20.05}
  - name: stereoscene_semantickitti
    label: StereoScene, SemanticKITTI test
    reference: true
    paper: {iou: 43.34, miou: 15.36}
  - name: htcl_t_semantickitti
    label: HTCL-T, SemanticKITTI test
    reference: true
    paper: {iou: 44.23, miou: 17.09}
