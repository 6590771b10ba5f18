"""Zone-wise depth consistency: the predicted depth's per-zone mean and spread against the ToF's.

SelfToF eq. 5: for every valid zone, (mu_i - mu~_i)^2 + (sigma_i - sigma~_i)^2, where mu_i, sigma_i
come from the sensor and mu~_i, sigma~_i from the (MMS-scaled) predicted depth in that zone. Like
the published code, the prediction's statistics cover only its pixels in the zone's dominant
histogram peak (the DELTAR peak extraction the zones were simulated with; the mask is not
differentiated), sigma~ = sqrt(sum m (d - mu~)^2 / sum m + 1e-7); `plain` masking uses every pixel.
The loss averages over the valid, non-empty zones of each frame, then over the frames that have one.
"""

from __future__ import annotations

from typing import Literal

import torch
from torch import nn

from selftof.geometry import ShapeError, zone_blocks
from selftof.geometry.tof_histogram import (
    DELTAR_BIN_M,
    DELTAR_MAX_RANGE_M,
    DELTAR_MIN_COUNT,
    zone_peak_stats,
)

__all__ = ["DepthConsistencyLoss", "ZoneStats", "depth_consistency_loss", "masked_zone_stats"]

SIGMA_EPS = 1e-7
"""Added under the square root of the predicted variance (published code): finite gradient at 0."""

ZoneStats = tuple[torch.Tensor, torch.Tensor, torch.Tensor]
"""(mean (B, R, C), sigma (B, R, C), pixel count (B, R, C))."""


def masked_zone_stats(depth: torch.Tensor, mask: torch.Tensor, grid: tuple[int, int]) -> ZoneStats:
    """Return each zone's mean, sigma and count over the pixels where mask (B, 1, H, W) is True.

    Empty zones get mean and sigma 0 (and count 0); callers leave them out.
    """
    d = zone_blocks(depth, grid)[:, 0]  # (B, R, C, n)
    m = zone_blocks(mask.to(depth.dtype), grid)[:, 0]
    d = torch.where(m > 0, d, torch.zeros_like(d))  # no NaN/inf from pixels outside the mask
    count = m.sum(dim=-1)
    safe = count.clamp_min(1.0)
    mean = (d * m).sum(dim=-1) / safe
    var = (m * (d - mean.unsqueeze(-1)) ** 2).sum(dim=-1) / safe
    sigma = torch.sqrt(var + SIGMA_EPS)
    empty = count == 0
    zero = torch.zeros_like(mean)
    return torch.where(empty, zero, mean), torch.where(empty, zero, sigma), count


def depth_consistency_loss(
    depth_m: torch.Tensor,
    tof_depth_m: torch.Tensor,
    tof_sigma_m: torch.Tensor,
    tof_valid: torch.Tensor,
    masking: Literal["peak", "plain"] = "peak",
    use_sigma: bool = True,
    bin_m: float = DELTAR_BIN_M,
    max_range_m: float = DELTAR_MAX_RANGE_M,
    min_count: float = DELTAR_MIN_COUNT,
) -> torch.Tensor:
    """Return the scalar zone-wise depth consistency loss of depth_m (B, 1, H, W), metres.

    `tof_depth_m`, `tof_sigma_m`, `tof_valid` are (B, R, C) (or (B, 1, R, C)); the zones tile the
    depth map. Computed in float32.
    """
    if depth_m.dim() != 4 or depth_m.shape[1] != 1:
        raise ShapeError(f"depth_m must be (B, 1, H, W), got {tuple(depth_m.shape)}")
    tof = [t[:, 0] if t.dim() == 4 else t for t in (tof_depth_m, tof_sigma_m, tof_valid)]
    mu, sigma, valid = tof[0].float(), tof[1].float(), tof[2].bool()
    if mu.dim() != 3 or mu.shape[0] != depth_m.shape[0] or sigma.shape != mu.shape:
        raise ShapeError(
            f"ToF mean and sigma must be ({depth_m.shape[0]}, R, C), got {tuple(mu.shape)} "
            f"and {tuple(sigma.shape)}"
        )
    if valid.shape != mu.shape:
        raise ShapeError(f"tof_valid {tuple(valid.shape)} must match {tuple(mu.shape)}")
    grid = (mu.shape[1], mu.shape[2])
    depth = depth_m.float()
    returns = torch.isfinite(depth) & (depth > 0)
    if masking == "peak":
        mask = zone_peak_stats(depth.detach(), grid, bin_m, max_range_m, min_count).in_peak
        mask = mask & returns
    elif masking == "plain":
        mask = returns
    else:
        raise ShapeError(f"unknown depth-consistency masking {masking!r}")
    pred_mu, pred_sigma, count = masked_zone_stats(depth, mask, grid)
    used = valid & torch.isfinite(mu) & (mu > 0) & (count > 0)
    per_zone = (mu - pred_mu) ** 2
    if use_sigma:
        per_zone = per_zone + (sigma - pred_sigma) ** 2
    per_zone = torch.where(used, per_zone, torch.zeros_like(per_zone))
    n_used = used.flatten(1).sum(dim=1)
    per_frame = per_zone.flatten(1).sum(dim=1) / n_used.clamp_min(1)
    has_zone = n_used > 0
    n_frames = has_zone.sum()
    # A batch without any usable zone contributes zero, still attached to the graph.
    return (per_frame * has_zone).sum() / n_frames.clamp_min(1)


class DepthConsistencyLoss(nn.Module):
    """Module form of `depth_consistency_loss` with its settings fixed."""

    def __init__(
        self,
        masking: Literal["peak", "plain"] = "peak",
        use_sigma: bool = True,
        bin_m: float = DELTAR_BIN_M,
        max_range_m: float = DELTAR_MAX_RANGE_M,
        min_count: float = DELTAR_MIN_COUNT,
    ) -> None:
        super().__init__()
        self.masking: Literal["peak", "plain"] = masking
        self.use_sigma = use_sigma
        self.bin_m = bin_m
        self.max_range_m = max_range_m
        self.min_count = min_count

    def forward(
        self,
        depth_m: torch.Tensor,
        tof_depth_m: torch.Tensor,
        tof_sigma_m: torch.Tensor,
        tof_valid: torch.Tensor,
    ) -> torch.Tensor:
        """Return the scalar loss (see `depth_consistency_loss`)."""
        return depth_consistency_loss(
            depth_m,
            tof_depth_m,
            tof_sigma_m,
            tof_valid,
            self.masking,
            self.use_sigma,
            self.bin_m,
            self.max_range_m,
            self.min_count,
        )
