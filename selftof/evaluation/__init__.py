"""Depth metrics (the paper's protocol) and the classic baselines that need no model."""

from selftof.evaluation.baselines import BASELINES, BaselineConfig, upsample_zones
from selftof.evaluation.metrics import METRIC_NAMES, EvalProtocol, depth_metrics, mean_metrics

__all__ = [
    "BASELINES",
    "METRIC_NAMES",
    "BaselineConfig",
    "EvalProtocol",
    "depth_metrics",
    "mean_metrics",
    "upsample_zones",
]
