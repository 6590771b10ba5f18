"""Depth metrics (the paper's protocol) and the classic baselines that need no model.

The names below load on first use, so `selftof.evaluation.methods` (the method names, which the
command line offers as choices) imports without torch.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "BASELINES",
    "METRIC_NAMES",
    "BaselineConfig",
    "EvalProtocol",
    "depth_metrics",
    "mean_metrics",
    "upsample_zones",
]

_HOMES = {
    "BASELINES": "methods",
    "BaselineConfig": "baselines",
    "upsample_zones": "baselines",
    "METRIC_NAMES": "metrics",
    "EvalProtocol": "metrics",
    "depth_metrics": "metrics",
    "mean_metrics": "metrics",
}


def __getattr__(name: str) -> Any:
    """Import a public name from its module on first use."""
    if name not in _HOMES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_HOMES[name]}"), name)
