"""Per-zone depth histograms and their dominant peak, as DELTAR simulates the VL53L5CX.

DELTAR (zju3dv/deltar), reused by SelfToF for its simulated zones and for the zone-wise depth
consistency loss: per zone, histogram the depths seen in 0.04 m bins over [0, 4 m), zero the first
bin (it holds the invalid zeros), subtract 20 counts from every bin and clip at 0, then keep the
contiguous run of non-zero bins with the largest total. The zone's distance and sigma are the
count-weighted mean and standard deviation of that run's bin centres. A zone with nothing left has
no target.

The same function gives the training loss its dominant-peak mask (`in_peak`): the pixels whose depth
falls in the kept run's bins. Nothing here is differentiated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import torch

from selftof.geometry.errors import ShapeError
from selftof.geometry.zones import ZoneStats, masked_zone_stats

__all__ = [
    "DELTAR_BIN_M",
    "DELTAR_MAX_RANGE_M",
    "DELTAR_MIN_COUNT",
    "ZonePeakStats",
    "predicted_zone_stats",
    "zone_peak_stats",
]

DELTAR_BIN_M = 0.04
"""Histogram bin width in metres (DELTAR's L5 simulation)."""
DELTAR_MAX_RANGE_M = 4.0
"""Sensor range in metres: depths at or beyond it do not count (DELTAR; the VL53L5CX's ~4 m)."""
DELTAR_MIN_COUNT = 20.0
"""Counts subtracted from every bin before the peak search (DELTAR)."""


@dataclass(frozen=True)
class ZonePeakStats:
    """The dominant histogram peak of every zone of a batch of depth maps."""

    mean_m: torch.Tensor
    """(B, R, C) count-weighted mean of the kept run's bin centres, metres; 0 where invalid."""
    sigma_m: torch.Tensor
    """(B, R, C) count-weighted standard deviation of those centres, metres; 0 where invalid."""
    valid: torch.Tensor
    """(B, R, C) bool: the zone kept a peak."""
    in_peak: torch.Tensor
    """(B, 1, H, W) bool: pixels whose depth falls in the bins of their zone's kept peak."""
    n_peaks: torch.Tensor
    """(B, R, C) int64: how many separate runs of non-zero bins the zone's histogram had."""


def zone_peak_stats(
    depth_m: torch.Tensor,
    grid: tuple[int, int],
    bin_m: float = DELTAR_BIN_M,
    max_range_m: float = DELTAR_MAX_RANGE_M,
    min_count: float = DELTAR_MIN_COUNT,
) -> ZonePeakStats:
    """Return each zone's dominant-peak mean, sigma and validity, and the per-pixel peak mask.

    `depth_m` is (B, 1, H, W) with H and W divisible by `grid` = (rows, cols); zones tile it in
    equal blocks, row-major. A depth of 0 or a non-finite one is no return; depths at or beyond
    `max_range_m` do not count. Of two runs with the same total the nearer one is kept.
    """
    if depth_m.dim() != 4 or depth_m.shape[1] != 1:
        raise ValueError(f"depth_m must be (B, 1, H, W), got {tuple(depth_m.shape)}")
    rows, cols = grid
    batch, _, height, width = depth_m.shape
    if rows <= 0 or cols <= 0 or height % rows or width % cols:
        raise ValueError(f"a {height}x{width} depth map cannot be tiled by {rows}x{cols} zones")
    if bin_m <= 0 or max_range_m <= 0:
        raise ValueError("bin_m and max_range_m must be positive")
    zone_h, zone_w = height // rows, width // cols
    # A range that is a whole number of bins up to float error (4.0 / 0.04) must not gain a bin.
    n_bins = max(1, math.ceil(max_range_m / bin_m - 1e-6))

    depth = depth_m.detach()
    dtype = depth.dtype if depth.is_floating_point() else torch.float32
    depth = depth.to(dtype)
    # (B, R, C, zone_h * zone_w): each zone's pixels in one row.
    zones = (
        depth.reshape(batch, rows, zone_h, cols, zone_w)
        .permute(0, 1, 3, 2, 4)
        .reshape(batch, rows, cols, zone_h * zone_w)
    )
    returns = torch.isfinite(zones) & (zones > 0) & (zones < max_range_m)
    bin_idx = torch.floor(torch.where(returns, zones, 0.0) / bin_m).long().clamp(0, n_bins - 1)
    # Pixels without a return go to a spill bin past the end, dropped below.
    bin_idx = torch.where(returns, bin_idx, n_bins)

    counts = torch.zeros((batch, rows, cols, n_bins + 1), dtype=dtype, device=depth.device)
    counts.scatter_add_(-1, bin_idx, torch.ones_like(zones))
    counts = counts[..., :n_bins].clone()
    # DELTAR: the first bin holds the sensor's invalid zeros, so it never forms a peak.
    counts[..., 0] = 0
    kept = (counts - min_count).clamp_min(0)

    nonzero = kept > 0
    previous = torch.zeros_like(nonzero)
    previous[..., 1:] = nonzero[..., :-1]
    run_start = nonzero & ~previous
    # Runs are numbered 1, 2, ... along the bins; bins outside any run get 0.
    run_id = torch.cumsum(run_start.long(), dim=-1) * nonzero.long()
    n_peaks = run_start.sum(dim=-1)
    totals = torch.zeros((batch, rows, cols, n_bins + 1), dtype=dtype, device=depth.device)
    totals.scatter_add_(-1, run_id, kept)
    totals[..., 0] = -1.0  # slot 0 collects the bins outside runs; never the peak
    best = torch.argmax(totals, dim=-1, keepdim=True)  # first maximum: the nearer run on ties
    valid = n_peaks > 0
    in_run = (run_id == best) & valid.unsqueeze(-1)

    weights = kept * in_run
    weight_sum = weights.sum(dim=-1)
    centres = (torch.arange(n_bins, dtype=dtype, device=depth.device) + 0.5) * bin_m
    safe_sum = torch.where(valid, weight_sum, torch.ones_like(weight_sum))
    mean_m = (weights * centres).sum(dim=-1) / safe_sum
    var_m2 = (weights * (centres - mean_m.unsqueeze(-1)) ** 2).sum(dim=-1) / safe_sum
    zero = torch.zeros_like(mean_m)
    mean_m = torch.where(valid, mean_m, zero)
    sigma_m = torch.where(valid, torch.sqrt(var_m2), zero)

    pixel_in_run = torch.gather(in_run, -1, bin_idx.clamp_max(n_bins - 1)) & returns
    in_peak = (
        pixel_in_run.reshape(batch, rows, cols, zone_h, zone_w)
        .permute(0, 1, 3, 2, 4)
        .reshape(batch, 1, height, width)
    )
    return ZonePeakStats(
        mean_m=mean_m, sigma_m=sigma_m, valid=valid, in_peak=in_peak, n_peaks=n_peaks
    )


def predicted_zone_stats(
    depth_m: torch.Tensor,
    grid: tuple[int, int],
    masking: Literal["peak", "plain"] = "peak",
    bin_m: float = DELTAR_BIN_M,
    max_range_m: float = DELTAR_MAX_RANGE_M,
    min_count: float = DELTAR_MIN_COUNT,
) -> ZoneStats:
    """Return a depth map's statistics per zone as a zone reading is compared with them.

    `depth_m` (B, 1, H, W); over each zone's returning pixels (finite, > 0) in its dominant
    histogram peak (`peak`, the published code's rule; the mask is not differentiated) or over all
    of them (`plain`): (mean, sigma, count), each (B, R, C); the depth-consistency loss and the
    zone hold-out score (selftof.evaluation.holdout) use this one rule.
    """
    depth = depth_m.float()
    returns = torch.isfinite(depth) & (depth > 0)
    if masking == "peak":
        mask = zone_peak_stats(depth.detach(), grid, bin_m, max_range_m, min_count).in_peak
        mask = mask & returns
    elif masking == "plain":
        mask = returns
    else:
        raise ShapeError(f"unknown zone masking {masking!r}")
    return masked_zone_stats(depth, mask, grid)
