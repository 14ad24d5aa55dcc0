# VisHall3D visibility ablation (seed 000 §4, "The visibility split is essential ..."), full model.
#   oov_only : only out-of-view voxels are invisible; every in-image voxel counts as visible
#              → model.visibility=oov_only
#   theta_*  : occlusion-aware split V = {v : d_v < D(x_v, y_v) + θ_a} → model.visibility=occlusion_aware
#              model.theta_a=<metres>
# The seed text lost the four θ_a values. The public code (luang321/vishall3d) uses 3.5 m, which fits
# the best (third) row, so the grid 2.5 / 3.0 / 3.5 / 4.0 m is a reconstruction.
title: VisHall3D visibility split (SemanticKITTI val)
source: seed 000_a41ae635285131ff.txt, visibility ablation (§4)
paper_data: SemanticKITTI val
base: vishall3d
reference_row: oov_only
metrics:
  iou: test/iou
  miou: test/miou
plot: {x: "θ_a (m)", rows: [theta_2_5, theta_3_0, theta_3_5, theta_4_0], values: [2.5, 3.0, 3.5, 4.0]}
rows:
  - name: oov_only
    label: only out-of-view voxels invisible
    overrides:
      - model.visibility=oov_only
    paper: {iou: 43.98, miou: 15.89}
  - name: theta_2_5
    label: occlusion-aware, θ_a = 2.5 m (reconstructed)
    overrides:
      - model.visibility=occlusion_aware
      - model.theta_a=2.5
    paper: {iou: 45.87, miou: 16.65}
    note: θ_a value reconstructed (the seed lost it)
  - name: theta_3_0
    label: occlusion-aware, θ_a = 3.0 m (reconstructed)
    overrides:
      - model.visibility=occlusion_aware
      - model.theta_a=3.0
    paper: {iou: 45.83, miou: 16.92}
    note: θ_a value reconstructed (the seed lost it)
  - name: theta_3_5
    label: occlusion-aware, θ_a = 3.5 m (reconstructed; the public code's value)
    overrides:
      - model.visibility=occlusion_aware
      - model.theta_a=3.5
    paper: {iou: 46.14, miou: 17.06}
    note: θ_a value reconstructed; 3.5 m is the public code's default and matches the best row
  - name: theta_4_0
    label: occlusion-aware, θ_a = 4.0 m (reconstructed)
    overrides:
      - model.visibility=occlusion_aware
      - model.theta_a=4.0
    paper: {iou: 45.94, miou: 16.95}
    note: θ_a value reconstructed (the seed lost it)
