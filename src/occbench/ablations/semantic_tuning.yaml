# Semantic tuning (thesis §5.7, table 8): the pre-trained model is frozen, Gaussian features are
# voxelized and an MLP head is trained with CE + 0.5·Lovász on half of the training set (§4.2.5: "We supervise
# semantics of all voxels which are occupied", "L_semantic = L_CE + 0.5 L_Lovász", "on half of the
# Occ3D-nuScenes training set"). "Base" rows are pre-trained with LiDAR; the checkpoints are the best-IoU runs
# of table 7 (§5.7: "the pre-trained checkpoints with the highest IoU score"), whose ResNets are frozen (§4.2.1).
# Assumptions: the tuning schedule (GaussTR's lr 2e-4, 24 epochs), the semantic MLP's size (2 layers, 256) and
# the class weights 1/ln(f + 0.001) of the weighted cross-entropy (the thesis names none).
#   no_lidar_u : from gaussian_count/no_lidar, feature head of the last layer unfrozen (U)
#   base_d     : from gaussian_count/lidar_distilled, everything frozen
#   base_u     : from gaussian_count/lidar, feature head unfrozen
#   base_d_u   : from gaussian_count/lidar_distilled, feature head unfrozen
title: Semantic tuning on frozen pre-trained Gaussians (Occ3D-nuScenes val)
source: Brandin & Mattsson, Explicit Model Pre-training for 3D Occupancy Prediction (Lund University thesis), table 8
paper_data: Occ3D-nuScenes val (camera mask)
base: semantic_tuning
reference_row: base_d
metrics:
  iou: test/iou
  miou: test/miou
  barrier: test/class/barrier
  bicycle: test/class/bicycle
  bus: test/class/bus
  car: test/class/car
  construction_vehicle: test/class/construction_vehicle
  motorcycle: test/class/motorcycle
  pedestrian: test/class/pedestrian
  traffic_cone: test/class/traffic_cone
  trailer: test/class/trailer
  truck: test/class/truck
  driveable_surface: test/class/driveable_surface
  sidewalk: test/class/sidewalk
  terrain: test/class/terrain
  manmade: test/class/manmade
  vegetation: test/class/vegetation
  others: test/class/others
  other_flat: test/class/other_flat
rows:
  - name: no_lidar_u
    label: No LiDAR U
    overrides:
      - "model.pretrained_ckpt={ckpt:gaussian_count/no_lidar}"
      - model.unfreeze_feature_head=true
    paper: {iou: 37.17, miou: 4.98, barrier: 0.0, bicycle: 0.0, bus: 0.0, car: 6.26, construction_vehicle: 0.0, motorcycle: 0.0, pedestrian: 0.08, traffic_cone: 0.0, trailer: 0.04, truck: 0.98, driveable_surface: 35.4, sidewalk: 6.96, terrain: 16.26, manmade: 11.94, vegetation: 6.83, others: 0.0, other_flat: 0.0}
    needs: [gaussian_count/no_lidar]
    note: assumed CE class weights 1/ln(f + 0.001) and tuning schedule (GaussTR's); Lovász weight 0.5 from §4.2.5
  - name: base_d
    label: Base D
    overrides:
      - "model.pretrained_ckpt={ckpt:gaussian_count/lidar_distilled}"
      - model.unfreeze_feature_head=false
    paper: {iou: 41.0, miou: 7.51, barrier: 0.05, bicycle: 0.0, bus: 0.98, car: 14.5, construction_vehicle: 0.0, motorcycle: 0.0, pedestrian: 0.44, traffic_cone: 0.0, trailer: 2.01, truck: 5.63, driveable_surface: 47.43, sidewalk: 9.17, terrain: 16.71, manmade: 16.23, vegetation: 14.41, others: 0.0, other_flat: 0.02}
    needs: [gaussian_count/lidar_distilled]
    note: assumed CE class weights 1/ln(f + 0.001) and tuning schedule (GaussTR's); Lovász weight 0.5 from §4.2.5
  - name: base_u
    label: Base U
    overrides:
      - "model.pretrained_ckpt={ckpt:gaussian_count/lidar}"
      - model.unfreeze_feature_head=true
    paper: {iou: 36.1, miou: 10.03, barrier: 5.95, bicycle: 0.06, bus: 5.08, car: 14.83, construction_vehicle: 1.99, motorcycle: 1.14, pedestrian: 3.18, traffic_cone: 1.36, trailer: 4.18, truck: 5.65, driveable_surface: 47.45, sidewalk: 19.49, terrain: 24.83, manmade: 15.02, vegetation: 14.49, others: 1.26, other_flat: 4.59}
    needs: [gaussian_count/lidar]
    note: assumed CE class weights 1/ln(f + 0.001) and tuning schedule (GaussTR's); Lovász weight 0.5 from §4.2.5
  - name: base_d_u
    label: Base D+U
    overrides:
      - "model.pretrained_ckpt={ckpt:gaussian_count/lidar_distilled}"
      - model.unfreeze_feature_head=true
    paper: {iou: 41.0, miou: 13.57, barrier: 12.61, bicycle: 0.94, bus: 9.93, car: 19.32, construction_vehicle: 4.62, motorcycle: 2.1, pedestrian: 3.97, traffic_cone: 1.52, trailer: 8.42, truck: 10.08, driveable_surface: 53.49, sidewalk: 24.62, terrain: 31.3, manmade: 18.21, vegetation: 18.11, others: 1.96, other_flat: 9.42}
    needs: [gaussian_count/lidar_distilled]
    note: assumed CE class weights 1/ln(f + 0.001) and tuning schedule (GaussTR's); Lovász weight 0.5 from §4.2.5
