"""occbench: an experiment framework for camera-based 3D semantic occupancy."""

__version__ = "0.1.0"
