# VisHall3D component ablation (seed 000 §3–§4). The rows are printed in the paper's order, but the
# components are added in the order the seed's text describes, which is what the numbers follow:
#   "adding the unsigned distance function raises IoU from 42.11 to 46.44"       (baseline → udf)
#   "adding OcclusionMAE without denoising changes IoU from 46.44 to 46.38"       (udf → omae)
#   "VisFrontierNet without refinement attains ... 46.44, whereas adding feature
#    refinement lowers IoU to 45.88 while improving mIoU to 16.59"                (omae → refine)
#   + structured noise and AdaBN gives the full model, 46.14 / 17.06              (refine → denoise)
# Knobs per row:
#   baseline : hard-assignment lifting, a single 3D U-Net head on the whole grid
#              → model.omae=false model.volume_net=unet model.udf=false model.refine=false
#   udf      : + truncated UDF volume and RoI-pooled image features → model.udf=true
#   omae     : + OcclusionMAE as the second stage, no noise and no AdaBN (stage 1 on visible voxels)
#              → model.omae=true model.denoise=false model.refine=false
#   refine   : + Lift-Splat with the depth distribution Dp and 3D deformable attention → model.refine=true
#   denoise  : + structured noise and adaptive BatchNorm: the full VisHall3D (+exp=vishall3d as is)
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
    overrides: [model.omae=false, model.volume_net=unet, model.udf=false, model.refine=false]
    paper: {iou: 42.11, miou: 14.56}
  - name: udf
    label: + UDF
    overrides: [model.omae=false, model.volume_net=unet, model.udf=true, model.refine=false]
    paper: {iou: 46.44, miou: 15.11}
  - name: refine
    label: + feature refinement (on top of OcclusionMAE without denoising)
    overrides: [model.omae=true, model.denoise=false, model.udf=true, model.refine=true]
    paper: {iou: 45.88, miou: 16.59}
    note: the seed's text adds refinement after OcclusionMAE (46.38 → 45.88 IoU), so this row includes it
  - name: omae
    label: + OcclusionMAE without denoising
    overrides: [model.omae=true, model.denoise=false, model.udf=true, model.refine=false]
    paper: {iou: 46.38, miou: 15.99}
  - name: denoise
    label: + denoising (noise + AdaBN), the full model
    overrides: [model.omae=true, model.denoise=true, model.udf=true, model.refine=true]
    paper: {iou: 46.14, miou: 17.06}
