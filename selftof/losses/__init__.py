"""Losses: photometric (SSIM + L1), edge-aware smoothness, zone consistency; supervised L1."""

from selftof.losses.config import LossConfig
from selftof.losses.depth_consistency import (
    DepthConsistencyLoss,
    depth_consistency_loss,
    masked_zone_stats,
)
from selftof.losses.photometric import (
    PhotometricLoss,
    dssim,
    photometric_error,
    photometric_loss,
    ssim,
)
from selftof.losses.smoothness import SmoothnessLoss, smoothness_loss
from selftof.losses.supervised import SupervisedDepthLoss, supervised_depth_loss
from selftof.losses.total import LossTerms, self_supervised_loss

__all__ = [
    "DepthConsistencyLoss",
    "LossConfig",
    "LossTerms",
    "PhotometricLoss",
    "SmoothnessLoss",
    "SupervisedDepthLoss",
    "depth_consistency_loss",
    "dssim",
    "masked_zone_stats",
    "photometric_error",
    "photometric_loss",
    "self_supervised_loss",
    "smoothness_loss",
    "ssim",
    "supervised_depth_loss",
]
