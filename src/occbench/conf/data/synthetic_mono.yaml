# Synthetic benchmark, mono rig: one KITTI-like forward camera, SemanticKITTI classes and extent
# (x 0..51.2, y -25.6..25.6, z -2..4.4 m), 0 = empty, 255 = ignore (under the ground).
_target_: occbench.data.synthetic.SyntheticDataModule
rig: mono
image_size: ${scale.data.mono_image_size}
voxel_size: ${scale.data.mono_voxel_size}
num_train: ${scale.data.num_train}
num_val: ${scale.data.num_val}
num_test: ${scale.data.num_test}
batch_size: 1
num_workers: 0
seed: 0                   # the dataset's seed; independent of the training seed
cache_dir: ${paths.cache_dir}/synthetic
depth_noise: stereo       # stereo | metric3d | clean
teacher_dim: 512
lidar_beams: 32
lidar_azimuths: ${scale.data.lidar_azimuths}
supersample: 2
dynamic: true
