# SSCBench-KITTI-360 SSC (docs/datasets.md). `root` is the folder holding data_2d_raw/2013_05_28_drive_00SS_sync/.
_target_: occbench.data.kitti360.KITTI360DataModule
root: ???
image_size: [376, 1408]           # native 1408x376, top-left crop as SSCBench's loaders
depth_root: ${.root}/depth        # <depth_root>/2013_05_28_drive_00SS_sync/NNNNNN.npy; null = no depth
label_scale: 1
label_rule: sscnet
splits:
  train: ["00", "02", "03", "04", "05", "07", "10"]
  val: ["06"]
  test: ["09"]
test_on: test                     # SSCBench's test split is labelled
batch_size: 1
num_workers: 4
cache_dir: null
