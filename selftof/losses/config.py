"""Loss weights and switches, with the paper's values as defaults."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from selftof.errors import UsageError
from selftof.geometry.tof_histogram import DELTAR_BIN_M, DELTAR_MAX_RANGE_M, DELTAR_MIN_COUNT

__all__ = ["LossConfig"]


@dataclass(frozen=True)
class LossConfig:
    """How the self-supervised loss is put together (SelfToF eq. 6 and Sec. III-C)."""

    photometric_weight: float = 1.0
    """w_ph (SelfToF eq. 6)."""
    smoothness_weight: float = 0.1
    """w_s."""
    depth_consistency_weight: float = 0.01
    """w_dc: low, because the zone statistics are an imprecise target (paper, Sec. IV-D)."""
    ssim_weight: float = 0.85
    """alpha in alpha * (1 - SSIM) / 2 + (1 - alpha) * L1 (SelfToF eq. 3, Monodepth2)."""
    auto_mask: bool = False
    """Monodepth2's auto-masking of pixels the unwarped source explains better; SelfToF: off."""
    min_reprojection: bool = False
    """Monodepth2's per-pixel minimum over sources instead of the sum of per-source means."""
    dc_masking: Literal["peak", "plain"] = "peak"
    """Depth-consistency statistics over the zone's dominant histogram peak (published code) or
    over all of the zone's pixels."""
    dc_use_sigma: bool = True
    """Include the (sigma - sigma~)^2 term. Simulated zones carry the depth spread; a real
    VL53L5CX's range_sigma_mm is ranging noise instead, where turning this off may be wiser."""
    dc_bin_m: float = DELTAR_BIN_M
    """Histogram bin width for the dominant peak, metres (DELTAR)."""
    dc_max_range_m: float = DELTAR_MAX_RANGE_M
    """Depths at or beyond this do not enter the peak histogram (DELTAR: the sensor's 4 m;
    SelfToF's configs lift it to 100 m)."""
    dc_min_count: float = DELTAR_MIN_COUNT
    """Counts subtracted from every histogram bin before the peak search (DELTAR)."""
    pose_translation_weight: float = 1.0
    """objective=supervised_pose: radians of rotation error per metre of translation error in
    the relative-pose loss (1: a 1 cm error weighs as 0.01 rad, 0.57 deg)."""

    def __post_init__(self) -> None:
        """Reject values that make no loss."""
        weights = (self.photometric_weight, self.smoothness_weight, self.depth_consistency_weight)
        if min(weights) < 0 or not self.pose_translation_weight >= 0:
            raise UsageError("loss: weights must be >= 0")
        if not 0.0 <= self.ssim_weight <= 1.0:
            raise UsageError("loss: ssim_weight must be in [0, 1]")
        if self.dc_bin_m <= 0 or self.dc_max_range_m <= 0:
            raise UsageError("loss: dc_bin_m and dc_max_range_m must be positive")
