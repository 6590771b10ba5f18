"""Test helper: the tiny training config every training test starts from."""

from __future__ import annotations

import dataclasses
from typing import Any

from selftof.train.config import TrainConfig, train_preset

TINY: dict[str, Any] = {
    "height": 64,
    "width": 64,
    "batch_size": 2,
    "num_workers": 0,
    "precision": "fp32",
    "save_every_steps": 0,
}
"""64 px (the smallest the decoder takes), batch 2, no loader workers, fp32, no periodic saves."""


def tiny_train_config(variant: str = "selftof", **changes: Any) -> TrainConfig:
    """Return the cpu preset of `variant` made tiny (TINY), with further field changes."""
    return dataclasses.replace(train_preset("cpu", variant), **{**TINY, **changes})
