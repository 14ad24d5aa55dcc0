"""Models: nn.Modules composed from occbench.nn, geometry and gaussians blocks."""

from occbench.models.occlusion_mae import OcclusionMAE as OcclusionMAE
from occbench.models.ssc_head import SSCHead as SSCHead
from occbench.models.visfrontier import VisFrontierNet as VisFrontierNet
