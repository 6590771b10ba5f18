"""The DepthNet and PoseNet together, as one module whose forward is the training objective.

One module (rather than two) so that DistributedDataParallel wraps a single forward that runs
every parameter, and so a checkpoint holds both nets under stable names.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from selftof.losses.config import LossConfig
from selftof.losses.total import self_supervised_loss
from selftof.models.config import ModelConfig
from selftof.models.depth_net import build_depth_net
from selftof.models.pose_net import build_pose_net
from selftof.models.predict import metric_depth

__all__ = ["SOURCE_OFFSETS", "SelfToFSystem"]

SOURCE_OFFSETS: tuple[int, int] = (-1, 1)
"""Offsets of the two source frames in a sample's frame order [t-k, t, t+k], relative to t."""


class SelfToFSystem(nn.Module):
    """DepthNet + PoseNet; `forward(batch)` returns the loss terms of a batch of triplets."""

    def __init__(self, model_cfg: ModelConfig, loss_cfg: LossConfig) -> None:
        super().__init__()
        self.model_cfg = model_cfg
        self.loss_cfg = loss_cfg
        self.depth_net = build_depth_net(model_cfg)
        self.pose_net = build_pose_net(model_cfg)

    def forward(self, batch: dict[str, Any]) -> dict[str, torch.Tensor]:
        """Return {"total", "photometric", "smoothness", "depth_consistency", "no_scale"}.

        `batch` holds `images` (B, 3, 3, H, W) in frame order [t-k, t, t+k], zones
        `tof_depth_m`, `tof_sigma_m` (B, 3, R, C), `tof_valid` (B, 3, R, C) and `K` (B, 3, 3).
        """
        images = batch["images"]
        tof = batch["tof_depth_m"].unsqueeze(2)  # (B, 3, 1, R, C)
        valid = batch["tof_valid"].unsqueeze(2)
        target = images[:, 1]
        depth_m, disp, no_scale = metric_depth(self.depth_net, target, tof[:, 1], valid[:, 1])
        sources = [images[:, 1 + off] for off in SOURCE_OFFSETS]
        poses = [
            self.pose_net.src_T_tgt(
                target,
                images[:, 1 + off],
                off,
                tof[:, 1],
                tof[:, 1 + off],
                valid[:, 1],
                valid[:, 1 + off],
            )
            for off in SOURCE_OFFSETS
        ]
        uses_tof = self.model_cfg.uses_tof
        terms = self_supervised_loss(
            target,
            sources,
            poses,
            depth_m,
            disp,
            batch["K"],
            batch["tof_depth_m"][:, 1] if uses_tof else None,
            batch["tof_sigma_m"][:, 1] if uses_tof else None,
            batch["tof_valid"][:, 1] if uses_tof else None,
            self.loss_cfg,
        )
        return {
            "total": terms.total,
            "photometric": terms.photometric.detach(),
            "smoothness": terms.smoothness.detach(),
            "depth_consistency": terms.depth_consistency.detach(),
            "no_scale": no_scale.float().mean(),
        }
