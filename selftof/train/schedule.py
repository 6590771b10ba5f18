"""The optimiser's parameter groups and learning-rate schedule."""

from __future__ import annotations

from typing import Any

from selftof.train.config import TrainConfig
from selftof.train.system import SelfToFSystem

__all__ = ["group_lr_scale", "lr_at", "param_groups"]


def lr_at(cfg: TrainConfig, step: int, total_steps: int) -> float:
    """Return the learning rate at `step` (0-based): `lr`, then `lr_final` from `drop_at` of the
    run, scaled up linearly over the first `warmup_steps`."""
    optim = cfg.optim
    lr = optim.lr if step < optim.drop_at * total_steps else optim.lr_final
    if optim.warmup_steps > 0 and step < optim.warmup_steps:
        lr *= (step + 1) / optim.warmup_steps
    return lr


def param_groups(system: SelfToFSystem) -> list[dict[str, Any]]:
    """The optimiser's two groups, `depth` (the DepthNet) and `pose` (the rest), each with its
    own learning rate; frozen parameters (the PoseNet of a supervised run) stay out."""
    depth_ids = {id(p) for p in system.depth_net.parameters()}
    trainable = [p for p in system.parameters() if p.requires_grad]
    groups = [
        {"name": "depth", "params": [p for p in trainable if id(p) in depth_ids]},
        {"name": "pose", "params": [p for p in trainable if id(p) not in depth_ids]},
    ]
    return [g for g in groups if g["params"]]


def group_lr_scale(cfg: TrainConfig, group: str, step: int) -> float:
    """The share of the schedule's learning rate a parameter group gets at `step` (0-based)."""
    if group != "depth":
        return 1.0
    if step < cfg.optim.freeze_depth_steps:
        return 0.0
    return cfg.optim.depth_lr_scale
