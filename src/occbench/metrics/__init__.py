"""Official evaluation metrics: SemanticKITTI SSC and Occ3D-nuScenes (camera mask)."""

from occbench.metrics.occ3d import Occ3DMetrics
from occbench.metrics.ssc import SSCMetrics, confusion_matrix

__all__ = ["Occ3DMetrics", "SSCMetrics", "confusion_matrix"]
