"""Metric scale from the ToF zones, and the disparity-to-depth mapping of the networks.

MMS (SelfToF eq. 1, median of medians): for every valid zone i, r_i = mu_i / median(d over zone i);
the frame's scale is the median of the r_i. MS (the paper's naive variant): median of the valid mu_i
over the median of d over the valid zones' pixels. Medians are taken in float32 even under autocast.
Like the published code, the scale is not detached: callers detach it if they want to.

A frame with no usable zone has no scale: it gets `fallback_scale` and is flagged, so a loop can
skip it, reuse the previous frame's scale or warn.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from selftof.geometry.errors import ShapeError
from selftof.geometry.zones import zone_blocks, zone_median

__all__ = [
    "ScaleResult",
    "apply_scale",
    "depth_to_disp",
    "disp_to_depth",
    "mms_scale",
    "ms_scale",
]

MIN_MEDIAN_DEPTH = 1e-6
"""A zone whose predicted median depth is below this cannot give a ratio (would divide by ~0)."""


@dataclass(frozen=True)
class ScaleResult:
    """Per-frame scales that make a relative depth map metric."""

    scale: torch.Tensor
    """(B,) float32 factor: metric depth = scale * predicted depth."""
    fallback: torch.Tensor
    """(B,) bool: the frame had no usable zone and got the fallback scale."""
    n_zones: torch.Tensor
    """(B,) int64: how many zones the scale was computed from."""


def _zone_inputs(
    depth: torch.Tensor, tof_depth_m: torch.Tensor, tof_valid: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Check and return (depth (B,1,H,W) f32, tof (B,R,C) f32, usable (B,R,C) bool)."""
    if depth.dim() != 4 or depth.shape[1] != 1:
        raise ShapeError(f"depth must be (B, 1, H, W), got {tuple(depth.shape)}")
    if tof_depth_m.dim() == 4 and tof_depth_m.shape[1] == 1:
        tof_depth_m = tof_depth_m[:, 0]
    if tof_valid.dim() == 4 and tof_valid.shape[1] == 1:
        tof_valid = tof_valid[:, 0]
    if tof_depth_m.dim() != 3 or tof_depth_m.shape[0] != depth.shape[0]:
        raise ShapeError(
            f"tof_depth_m must be ({depth.shape[0]}, R, C), got {tuple(tof_depth_m.shape)}"
        )
    if tof_valid.shape != tof_depth_m.shape:
        raise ShapeError(
            f"tof_valid {tuple(tof_valid.shape)} must match tof_depth_m {tuple(tof_depth_m.shape)}"
        )
    tof = tof_depth_m.float()
    usable = tof_valid.bool() & torch.isfinite(tof) & (tof > 0)
    return depth.float(), tof, usable


def _finish(
    per_frame: torch.Tensor, n_zones: torch.Tensor, fallback_scale: float | torch.Tensor
) -> ScaleResult:
    """Replace frames without zones by the fallback and flag them."""
    fallback = n_zones == 0
    default = torch.as_tensor(fallback_scale, dtype=per_frame.dtype, device=per_frame.device)
    default = default.expand_as(per_frame)
    scale = torch.where(fallback, default, per_frame)
    return ScaleResult(scale=scale, fallback=fallback, n_zones=n_zones)


def mms_scale(
    depth: torch.Tensor,
    tof_depth_m: torch.Tensor,
    tof_valid: torch.Tensor,
    fallback_scale: float | torch.Tensor = 1.0,
) -> ScaleResult:
    """Return the median-of-medians scale of a predicted depth (B, 1, H, W).

    `tof_depth_m` and `tof_valid` are (B, R, C) or (B, 1, R, C); the zones tile the depth map.
    """
    depth, tof, usable = _zone_inputs(depth, tof_depth_m, tof_valid)
    grid = (tof.shape[1], tof.shape[2])
    pred_median = zone_median(depth, grid)[:, 0]  # (B, R, C)
    usable = usable & (pred_median > MIN_MEDIAN_DEPTH)
    ratios = tof / pred_median.clamp_min(MIN_MEDIAN_DEPTH)
    nan = torch.full_like(ratios, float("nan"))
    ratios = torch.where(usable, ratios, nan).flatten(1)
    per_frame = torch.nanmedian(ratios, dim=1).values  # NaN for frames with no zone
    n_zones = usable.flatten(1).sum(dim=1)
    return _finish(per_frame, n_zones, fallback_scale)


def ms_scale(
    depth: torch.Tensor,
    tof_depth_m: torch.Tensor,
    tof_valid: torch.Tensor,
    fallback_scale: float | torch.Tensor = 1.0,
) -> ScaleResult:
    """Return the MS scale: median(valid mu) / median(depth over the valid zones' pixels)."""
    depth, tof, usable = _zone_inputs(depth, tof_depth_m, tof_valid)
    grid = (tof.shape[1], tof.shape[2])
    nan_zones = torch.full_like(tof, float("nan"))
    tof_median = torch.nanmedian(torch.where(usable, tof, nan_zones).flatten(1), dim=1).values
    blocks = zone_blocks(depth, grid)[:, 0]  # (B, R, C, h*w)
    in_valid = usable.unsqueeze(-1).expand_as(blocks)
    pixels = torch.where(in_valid, blocks, torch.full_like(blocks, float("nan"))).flatten(1)
    pred_median = torch.nanmedian(pixels, dim=1).values
    n_zones = usable.flatten(1).sum(dim=1)
    ok = (n_zones > 0) & (pred_median > MIN_MEDIAN_DEPTH)
    per_frame = tof_median / pred_median.clamp_min(MIN_MEDIAN_DEPTH)
    return _finish(per_frame, torch.where(ok, n_zones, torch.zeros_like(n_zones)), fallback_scale)


def apply_scale(depth: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    """Multiply each frame of depth (B, 1, H, W) by its scale (B,)."""
    return depth * scale.to(depth.dtype).reshape(-1, 1, 1, 1)


def disp_to_depth(disp: torch.Tensor, min_depth: float, max_depth: float) -> torch.Tensor:
    """Map a sigmoid output in [0, 1] to depth in [min_depth, max_depth] (Monodepth2's mapping).

    Disparity is spread linearly over [1/max_depth, 1/min_depth] and inverted. The bounds keep depth
    finite where the sigmoid saturates (the published code's 1/(disp + 1e-7) reaches 1e7); the
    absolute values do not matter for the metric result because MMS rescales every frame.
    """
    if not 0 < min_depth < max_depth:
        raise ShapeError(f"need 0 < min_depth < max_depth, got {min_depth} and {max_depth}")
    min_disp = 1.0 / max_depth
    max_disp = 1.0 / min_depth
    return 1.0 / (min_disp + (max_disp - min_disp) * disp)


def depth_to_disp(depth: torch.Tensor, min_depth: float, max_depth: float) -> torch.Tensor:
    """Invert `disp_to_depth`: the disparity in [0, 1] whose depth is `depth`, clamped.

    Depths outside [min_depth, max_depth] clamp to the nearest bound (their gradient is zero).
    """
    if not 0 < min_depth < max_depth:
        raise ShapeError(f"need 0 < min_depth < max_depth, got {min_depth} and {max_depth}")
    min_disp = 1.0 / max_depth
    max_disp = 1.0 / min_depth
    return ((1.0 / depth - min_disp) / (max_disp - min_disp)).clamp(0.0, 1.0)
