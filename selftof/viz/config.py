"""What `selftof view` shows and how: colour ranges, point-cloud density, ToF defaults."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from selftof.data.config import LayoutConfig, ToFConfig
from selftof.errors import UsageError

__all__ = ["Colormap", "ViewConfig"]

Colormap = Literal["turbo", "inferno", "magma", "plasma", "viridis"]
"""Colour maps both Rerun and OpenCV know by these names."""


@dataclass(frozen=True)
class ViewConfig:
    """Settings of a Rerun recording made from a log."""

    depth_range_m: tuple[float, float] = (0.0, 4.0)
    """Fixed colour range of every depth image (ToF, enhanced, ground truth), metres: the
    VL53L5CX ranges up to about 4 m (ST datasheet), so one colour means one distance."""
    depth_colormap: Colormap = "turbo"
    """Rerun colour map of the depth images (and of the ToF zone points, through OpenCV's)."""
    abs_rel_max: float = 0.25
    """abs-rel error shown at the top of the error colour map; larger errors saturate."""
    error_colormap: Colormap = "inferno"
    """OpenCV colour map of the abs-rel error image."""
    max_points: int = 60_000
    """Most 3D points per frame: the enhanced depth is subsampled on a regular pixel grid to stay
    under it, so a long 640x480 log does not make a recording of many gigabytes."""
    intrinsics: tuple[float, float, float, float] | None = None
    """(fx, fy, cx, cy) of the camera in pixels, for logs without a camera info topic (or to
    override it), as `ingest` takes them."""
    layout: LayoutConfig = field(default_factory=LayoutConfig)
    """Where the zones fall in the image: the same layout `ingest` uses, so the outlines show
    the zones exactly as training sees them."""
    tof: ToFConfig = field(default_factory=ToFConfig)
    """Which zones count as valid (ST statuses, range cap), as `ingest` decides."""
    match_window: int = 8
    """Recent camera frames kept to pair them with depth images and poses of the same stamp."""

    def __post_init__(self) -> None:
        """Reject settings that cannot be drawn."""
        lo, hi = self.depth_range_m
        if not 0.0 <= lo < hi:
            raise UsageError(f"view: depth_range_m must satisfy 0 <= lo < hi, got {lo}, {hi}")
        if self.abs_rel_max <= 0:
            raise UsageError(f"view: abs_rel_max must be positive, got {self.abs_rel_max}")
        if self.max_points < 1:
            raise UsageError(f"view: max_points must be at least 1, got {self.max_points}")
        if self.match_window < 1:
            raise UsageError(f"view: match_window must be at least 1, got {self.match_window}")
