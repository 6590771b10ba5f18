"""Metric depth from a DepthNet: disparity, then depth, then the MMS scale from the zones."""

from __future__ import annotations

import torch

from selftof.geometry.scale import apply_scale, mms_scale
from selftof.models.depth_net import DepthNet

__all__ = ["metric_depth"]


def metric_depth(
    depth_net: DepthNet, image: torch.Tensor, tof_depth_m: torch.Tensor, tof_valid: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Run the DepthNet and scale its output to metres with MMS.

    `image` (B, 3, H, W) in [0, 1]; zones (B, 1, R, C). Returns (depth_m (B, 1, H, W), disp
    (B, 1, H, W), no_scale (B,) bool: frames without a usable zone, left at relative scale).
    A model without ToF input (the Monodepth2 preset) is scale-ambiguous: its depth is returned
    unscaled and every frame is flagged.
    """
    disp = depth_net(image, tof_depth_m, tof_valid)
    depth_rel = depth_net.disp_to_depth(disp.float())
    if not depth_net.cfg.uses_tof:
        return depth_rel, disp, torch.ones(image.shape[0], dtype=torch.bool, device=image.device)
    scale = mms_scale(depth_rel, tof_depth_m, tof_valid)
    return apply_scale(depth_rel, scale.scale), disp, scale.fallback
