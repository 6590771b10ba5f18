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

from selftof.geometry import ShapeError
from selftof.geometry.tof_histogram import (
    DELTAR_BIN_M,
    DELTAR_MAX_RANGE_M,
    DELTAR_MIN_COUNT,
    predicted_zone_stats,
)
from selftof.geometry.zones import ZoneStats, masked_zone_stats

__all__ = ["DepthConsistencyLoss", "ZoneStats", "depth_consistency_loss", "masked_zone_stats"]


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
    pred_mu, pred_sigma, count = predicted_zone_stats(
        depth_m, grid, masking, bin_m, max_range_m, min_count
    )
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
