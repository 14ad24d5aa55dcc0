# VisHall3D component ablation (seed 000 §3–§4, "The ablation results ..."): each row adds one
# component to the previous one, so the knobs are cumulative.
#   baseline  : ResNet-50 + MaskDINO neck, hard-assignment lifting, a single 3D U-Net head
#               → model.udf=false (hard lifting), model.refine=false, model.omae=false
#   udf       : + truncated unsigned distance volume and RoI-pooled image features → model.udf=true
#   refine    : + Lift-Splat with the depth distribution Dp and 3D deformable attention → model.refine=true
#   omae      : + OcclusionMAE as a second stage, without noise and AdaBN → model.omae=true model.denoise=false
#   denoise   : + structured noise and adaptive BatchNorm (the full VisHall3D) → model.denoise=true
title: VisHall3D components (SemanticKITTI val)
source: seed 000_a41ae635285131ff.txt, component ablation (§3–§4)
paper_data: SemanticKITTI val
base: vishall3d
reference_row: baseline
metrics:
  iou: test/iou
  miou: test/miou
rows:
  - name: baseline
    label: baseline (hard lifting, single 3D U-Net head)
    overrides:
      - model.udf=false
      - model.refine=false
      - model.omae=false
    paper: {iou: 42.11, miou: 14.56}
  - name: udf
    label: + UDF
    overrides:
      - model.udf=true
      - model.refine=false
      - model.omae=false
    paper: {iou: 46.44, miou: 15.11}
  - name: refine
    label: + feature refinement
    overrides:
      - model.udf=true
      - model.refine=true
      - model.omae=false
    paper: {iou: 45.88, miou: 16.59}
  - name: omae
    label: + OcclusionMAE without denoising
    overrides:
      - model.udf=true
      - model.refine=true
      - model.omae=true
      - model.denoise=false
    paper: {iou: 46.38, miou: 15.99}
  - name: denoise
    label: + denoising (noise + AdaBN)
    overrides:
      - model.udf=true
      - model.refine=true
      - model.omae=true
      - model.denoise=true
    paper: {iou: 46.14, miou: 17.06}
