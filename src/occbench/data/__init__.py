"""Datasets (synthetic, SemanticKITTI, SSCBench-KITTI-360, Occ3D-nuScenes), class tables, datamodules."""
