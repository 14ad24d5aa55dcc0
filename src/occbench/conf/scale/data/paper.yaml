# Synthetic data sizes at paper scale: the papers' input and grid resolutions.
mono_image_size: [384, 1280]
mono_voxel_size: 0.2        # 256 x 256 x 32, the SemanticKITTI grid
surround_image_size: [432, 768]
surround_voxel_size: 0.4    # 200 x 200 x 16, the Occ3D-nuScenes grid
num_train: 2000
num_val: 400
num_test: 400
lidar_azimuths: 2048
