# Synthetic data sizes at smoke scale: CPU minutes.
mono_image_size: [96, 320]
mono_voxel_size: 0.8        # 64 x 64 x 8 grid over the SemanticKITTI extent
surround_image_size: [64, 112]
surround_voxel_size: 1.6    # 50 x 50 x 4 grid over the Occ3D extent
num_train: 32
num_val: 8
num_test: 8
lidar_azimuths: 512
