"""From a DepthNet's disparity to metric depth: the mapping, then the config's scale recovery."""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import nn

from selftof.geometry import apply_scale, mms_scale, ms_scale
from selftof.models.depth_net import DepthNet

__all__ = ["FrameDepth", "MetricDepth", "metric_depth"]


class MetricDepth(NamedTuple):
    """A DepthNet's output made metric."""

    depth_m: torch.Tensor
    """(B, 1, H, W) float32 depth: metres where scaled, the net's relative units otherwise."""
    disp: torch.Tensor
    """(B, 1, H, W) float32 raw sigmoid disparity (for the smoothness loss)."""
    no_scale: torch.Tensor
    """(B,) bool: no metric scale for this frame (no usable zone, or a net without scale
    recovery such as the Monodepth2 preset); its depth got the fallback scale."""


def metric_depth(
    net: DepthNet,
    image: torch.Tensor,
    tof_depth_m: torch.Tensor | None = None,
    tof_valid: torch.Tensor | None = None,
    fallback_scale: float | torch.Tensor | None = None,
) -> MetricDepth:
    """Run the DepthNet and scale its depth with the zones (MMS, MS or none, per its config).

    `image` (B, 3, H, W), `tof_depth_m` and `tof_valid` (B, 1, R, C). A frame without a usable
    zone gets `fallback_scale`, or by default the median scale of the batch's other frames
    (1.0 when no frame has one). Like the published code the scale is not detached.
    """
    disp = net(image, tof_depth_m, tof_valid).float()
    depth = net.disp_to_depth(disp)
    method = net.cfg.scale_recovery
    if method == "none" or tof_depth_m is None:
        return MetricDepth(
            depth, disp, torch.ones(disp.shape[0], dtype=torch.bool, device=disp.device)
        )
    valid = tof_valid if tof_valid is not None else tof_depth_m > 0
    recover = mms_scale if method == "mms" else ms_scale
    result = recover(depth, tof_depth_m, valid, 1.0 if fallback_scale is None else fallback_scale)
    scale = result.scale
    if fallback_scale is None and result.fallback.any() and not result.fallback.all():
        others = torch.median(scale.detach()[~result.fallback])
        scale = torch.where(result.fallback, others, scale)
    return MetricDepth(apply_scale(depth, scale), disp, result.fallback)


class FrameDepth(nn.Module):
    """Metric depth of laid-out frames as enhance holds them: the DepthNet, MMS and NaN rule.

    Inputs: `image` (B, H, W, 3) uint8 RGB, `zones_m` (B, R, C) float32 metres, `valid`
    (B, R, C) bool; output (B, H, W) float32 metres, all NaN for a frame whose zones give no
    scale (no frame borrows another's). This is the graph `selftof export --format onnx` writes.
    `channels_last` keeps the image NHWC in memory, as the camera delivers it.
    """

    def __init__(self, net: DepthNet, channels_last: bool = False) -> None:
        super().__init__()
        self.net = net
        self.channels_last = channels_last

    def forward(
        self, image: torch.Tensor, zones_m: torch.Tensor, valid: torch.Tensor
    ) -> torch.Tensor:
        """Return (B, H, W) metric depth, NaN for frames without a scale."""
        # A NCHW view of NHWC memory is channels-last already; the float copy keeps that layout.
        x = image.permute(0, 3, 1, 2).float() / 255.0
        if not self.channels_last:
            x = x.contiguous()
        result = metric_depth(
            self.net, x, zones_m[:, None], valid[:, None], fallback_scale=float("nan")
        )
        depth = result.depth_m[:, 0].float()
        return torch.where(result.no_scale[:, None, None], float("nan"), depth)
