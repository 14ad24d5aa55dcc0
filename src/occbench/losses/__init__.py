"""Training losses (plain PyTorch): SSC, Lovász, depth, photometric and feature losses."""

from occbench.losses.depth import bin_centers, depth_distribution_loss, l1_loss, silog_loss
from occbench.losses.feature import cosine_feature_loss, pca_reduce
from occbench.losses.lovasz import lovasz_grad, lovasz_softmax
from occbench.losses.photometric import edge_aware_smoothness, photometric_error, reprojection_loss, ssim_map
from occbench.losses.ssc import class_weights, geo_scal_loss, sem_scal_loss, ssc_ce_loss

__all__ = [
    "bin_centers",
    "class_weights",
    "cosine_feature_loss",
    "depth_distribution_loss",
    "edge_aware_smoothness",
    "geo_scal_loss",
    "l1_loss",
    "lovasz_grad",
    "lovasz_softmax",
    "pca_reduce",
    "photometric_error",
    "reprojection_loss",
    "sem_scal_loss",
    "silog_loss",
    "ssc_ce_loss",
    "ssim_map",
]
