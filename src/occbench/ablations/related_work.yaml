# Comparison with related work (thesis §5.8, table 9): quoted numbers only, nothing is run. The
# GaussTR row is its variant with a segmentation loss (another foundation model).
title: Related work on Occ3D-nuScenes (reference numbers)
source: Brandin & Mattsson, Explicit Model Pre-training for 3D Occupancy Prediction (Lund University thesis), table 9
paper_data: Occ3D-nuScenes val (camera mask)
kind: reference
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
  - name: selfocc
    label: SelfOcc
    reference: true
    paper: {iou: 45.01, miou: 9.3, barrier: 0.15, bicycle: 0.66, bus: 5.46, car: 12.54, construction_vehicle: 0.0, motorcycle: 0.8, pedestrian: 2.1, traffic_cone: 0.0, trailer: 0.0, truck: 8.25, driveable_surface: 55.49, sidewalk: 26.3, terrain: 26.54, manmade: 14.22, vegetation: 5.6, others: 0.0, other_flat: 0.0}
  - name: occnerf
    label: OccNeRF
    reference: true
    paper: {iou: 22.81, miou: 9.53, barrier: 0.83, bicycle: 0.82, bus: 5.13, car: 12.49, construction_vehicle: 3.5, motorcycle: 0.23, pedestrian: 3.1, traffic_cone: 1.84, trailer: 0.52, truck: 3.9, driveable_surface: 52.62, sidewalk: 20.81, terrain: 24.75, manmade: 18.45, vegetation: 13.19, others: 0.0, other_flat: 0.0}
  - name: distillnerf
    label: DistillNeRF
    reference: true
    paper: {iou: 29.11, miou: 8.93, barrier: 1.35, bicycle: 2.08, bus: 10.21, car: 10.09, construction_vehicle: 2.56, motorcycle: 1.98, pedestrian: 5.54, traffic_cone: 4.62, trailer: 1.43, truck: 7.9, driveable_surface: 43.02, sidewalk: 16.86, terrain: 15.02, manmade: 14.06, vegetation: 15.06, others: 0.0, other_flat: 0.0}
  - name: gaussianflowocc
    label: GaussianFlowOcc
    reference: true
    paper: {iou: 46.91, miou: 17.08, barrier: 6.75, bicycle: 9.68, bus: 18.98, car: 17.15, construction_vehicle: 4.19, motorcycle: 11.78, pedestrian: 9.27, traffic_cone: 10.3, trailer: 1.83, truck: 12.33, driveable_surface: 61.03, sidewalk: 31.17, terrain: 34.78, manmade: 14.66, vegetation: 12.4, others: 0.0, other_flat: 0.0}
  - name: gausstr_seg
    label: GaussTR (with segmentation loss)
    reference: true
    paper: {iou: 45.19, miou: 11.7, barrier: 2.09, bicycle: 5.22, bus: 14.07, car: 20.43, construction_vehicle: 5.7, motorcycle: 7.08, pedestrian: 5.12, traffic_cone: 3.93, trailer: 0.92, truck: 13.36, driveable_surface: 39.44, sidewalk: 15.68, terrain: 22.89, manmade: 21.17, vegetation: 21.87, others: 0.0, other_flat: 0.0}
  - name: thesis_best
    label: Our Best (thesis, = semantic_tuning/base_d_u)
    reference: true
    paper: {iou: 41.0, miou: 13.57, barrier: 12.61, bicycle: 0.94, bus: 9.93, car: 19.32, construction_vehicle: 4.62, motorcycle: 2.1, pedestrian: 3.97, traffic_cone: 1.52, trailer: 8.42, truck: 10.08, driveable_surface: 53.49, sidewalk: 24.62, terrain: 31.3, manmade: 18.21, vegetation: 18.11, others: 1.96, other_flat: 9.42}
