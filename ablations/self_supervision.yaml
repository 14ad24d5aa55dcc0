# Self-supervision without any foundation model (thesis §5.5, table 6): ResNet backbone and ResNet
# feature supervision (64-d), depth MLP, photometric warping supervises depth.
#   base     : original ResNet, warping only → feature_input=resnet feature_sup=resnet depth_sup=[warp]
#   base_d   : distilled ResNet (D) from replace_featup/rn_bb → feature_input=distilled
#   base_l   : + LiDAR L1 depth supervision (L) → depth_sup=[warp,lidar] lidar_loss=l1
#   base_d_l : distilled ResNet + LiDAR
#   only_l   : no warping, LiDAR alone supervises depth → depth_sup=[lidar]; the thesis does not say
#              which backbone, the original ResNet is assumed
title: Self-supervised pre-training (Occ3D-nuScenes val)
source: seed 001_c835f50cd91a19aa.txt, table 6
paper_data: Occ3D-nuScenes val (camera mask)
base: gausstr
reference_row: base
metrics:
  iou: test/iou
  miou: test/miou
rows:
  - name: base
    label: Base
    overrides:
      - model.feature_input=resnet
      - model.backbone.trainable=true
      - model.feature_sup=resnet
      - model.feature_dim=64
      - model.gaussian_depth=mlp
      - "model.depth_sup=[warp]"
    paper: {iou: 34.63}
  - name: base_d
    label: Base D
    overrides:
      - model.feature_input=distilled
      - "model.distilled_ckpt={ckpt:replace_featup/rn_bb}"
      - model.feature_sup=resnet
      - model.feature_dim=64
      - model.gaussian_depth=mlp
      - "model.depth_sup=[warp]"
    paper: {iou: 35.79}
    needs: [replace_featup/rn_bb]
  - name: base_l
    label: Base L
    overrides:
      - model.feature_input=resnet
      - model.backbone.trainable=true
      - model.feature_sup=resnet
      - model.feature_dim=64
      - model.gaussian_depth=mlp
      - "model.depth_sup=[warp,lidar]"
      - model.lidar_loss=l1
    paper: {iou: 34.36}
  - name: base_d_l
    label: Base D+L
    overrides:
      - model.feature_input=distilled
      - "model.distilled_ckpt={ckpt:replace_featup/rn_bb}"
      - model.feature_sup=resnet
      - model.feature_dim=64
      - model.gaussian_depth=mlp
      - "model.depth_sup=[warp,lidar]"
      - model.lidar_loss=l1
    paper: {iou: 39.52}
    needs: [replace_featup/rn_bb]
  - name: only_l
    label: Only L
    overrides:
      - model.feature_input=resnet
      - model.backbone.trainable=true
      - model.feature_sup=resnet
      - model.feature_dim=64
      - model.gaussian_depth=mlp
      - "model.depth_sup=[lidar]"
      - model.lidar_loss=l1
    paper: {iou: 33.31}
    note: backbone not stated in the thesis; original ResNet assumed
