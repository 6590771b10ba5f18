"""From a DepthNet's disparity to metric depth: the mapping, then the config's scale recovery."""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import nn

from selftof.geometry import apply_scale, mms_scale, ms_scale
from selftof.models.depth_net import DepthNet

__all__ = ["FrameDepth", "MetricDepth", "flip_averaged_disp", "metric_depth"]


class MetricDepth(NamedTuple):
    """A DepthNet's output made metric."""

    depth_m: torch.Tensor
    """(B, 1, H, W) float32 depth: metres where scaled, the net's relative units otherwise."""
    disp: torch.Tensor
    """(B, 1, H, W) float32 raw sigmoid disparity (for the smoothness loss)."""
    no_scale: torch.Tensor
    """(B,) bool: no metric scale for this frame (no usable zone, or a net without scale
    recovery such as the Monodepth2 preset); its depth got the fallback scale."""


def flip_averaged_disp(
    net: DepthNet,
    image: torch.Tensor,
    tof_depth_m: torch.Tensor | None = None,
    tof_valid: torch.Tensor | None = None,
) -> torch.Tensor:
    """Return the mean of the net's disparity for the frames and for their mirror images.

    The mirrored frames (image and zone grid flipped left-right) run as a second pass (one
    batch of twice the frames would fix the batch size of an exported graph); their disparity is
    flipped back before the mean, so every output pixel sees the same scene point.
    """

    def mirror(x: torch.Tensor | None) -> torch.Tensor | None:
        return None if x is None else torch.flip(x, dims=[-1])

    direct = net(image, tof_depth_m, tof_valid).float()
    mirrored = net(mirror(image), mirror(tof_depth_m), mirror(tof_valid)).float()
    return 0.5 * (direct + torch.flip(mirrored, dims=[-1]))


def metric_depth(
    net: DepthNet,
    image: torch.Tensor,
    tof_depth_m: torch.Tensor | None = None,
    tof_valid: torch.Tensor | None = None,
    fallback_scale: float | torch.Tensor | None = None,
    flip_average: bool = False,
) -> MetricDepth:
    """Run the DepthNet and scale its depth with the zones (MMS, MS or none, per its config).

    `image` (B, 3, H, W), `tof_depth_m` and `tof_valid` (B, 1, R, C). A frame without a usable
    zone gets `fallback_scale`, or by default the median scale of the batch's other frames
    (1.0 when no frame has one). Like the published code the scale is not detached.
    `flip_average`: the disparity is `flip_averaged_disp`'s (inference only; training never
    flips).
    """
    if flip_average:
        disp = flip_averaged_disp(net, image, tof_depth_m, tof_valid)
    else:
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
    `channels_last` keeps the image NHWC in memory, as the camera delivers it. `flip_average`
    (None: the model config's `flip_average`) averages each frame's disparity with its mirror
    image's.
    """

    def __init__(
        self, net: DepthNet, channels_last: bool = False, flip_average: bool | None = None
    ) -> None:
        super().__init__()
        self.net = net
        self.channels_last = channels_last
        self.flip_average = net.cfg.flip_average if flip_average is None else flip_average

    def forward(
        self, image: torch.Tensor, zones_m: torch.Tensor, valid: torch.Tensor
    ) -> torch.Tensor:
        """Return (B, H, W) metric depth, NaN for frames without a scale."""
        # A NCHW view of NHWC memory is channels-last already; the float copy keeps that layout.
        x = image.permute(0, 3, 1, 2).float() / 255.0
        if not self.channels_last:
            x = x.contiguous()
        result = metric_depth(
            self.net,
            x,
            zones_m[:, None],
            valid[:, None],
            fallback_scale=float("nan"),
            flip_average=self.flip_average,
        )
        depth = result.depth_m[:, 0].float()
        return torch.where(result.no_scale[:, None, None], float("nan"), depth)
