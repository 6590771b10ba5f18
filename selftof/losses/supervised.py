"""The supervised objective: L1 on metric depth against ground truth (the paper's "+S" mode).

SelfToF's Table I "baseline + TD + S" is the same network trained with ground-truth depth instead
of the self-supervised losses: the upper bound of what the zones and the image can give. The
loss is the mean absolute error over every valid ground-truth pixel of the batch (so frames
count by their valid pixels), on the depth after the model's scale recovery.
"""

from __future__ import annotations

import torch
from torch import nn

from selftof.geometry import ShapeError

__all__ = ["SupervisedDepthLoss", "supervised_depth_loss"]


def supervised_depth_loss(depth_m: torch.Tensor, gt_depth_m: torch.Tensor) -> torch.Tensor:
    """Return mean |depth - gt| over the valid ground-truth pixels (metres, float32 scalar).

    `depth_m` and `gt_depth_m` (B, 1, H, W); ground truth is 0 (or not finite) where it has no
    value. A batch without any valid pixel gives 0, still attached to the graph. Computed in
    float32 with autocast off.
    """
    if depth_m.dim() != 4 or depth_m.shape[1] != 1 or gt_depth_m.shape != depth_m.shape:
        raise ShapeError(
            f"need depth_m and gt_depth_m of one (B, 1, H, W) shape, got {tuple(depth_m.shape)} "
            f"and {tuple(gt_depth_m.shape)}"
        )
    with torch.autocast(device_type=depth_m.device.type, enabled=False):
        pred = depth_m.float()
        gt = gt_depth_m.float()
        valid = torch.isfinite(gt) & (gt > 0)
        # Zero the invalid ground truth before subtracting: a NaN there would reach the
        # gradient through abs even where the mask drops it.
        gt = torch.where(valid, gt, torch.zeros_like(gt))
        errors = (pred - gt).abs() * valid
        return errors.sum() / valid.sum().clamp_min(1)


class SupervisedDepthLoss(nn.Module):
    """Module form of `supervised_depth_loss`."""

    def forward(self, depth_m: torch.Tensor, gt_depth_m: torch.Tensor) -> torch.Tensor:
        """Return the scalar loss (see `supervised_depth_loss`)."""
        return supervised_depth_loss(depth_m, gt_depth_m)
