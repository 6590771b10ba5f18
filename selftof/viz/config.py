"""What `selftof view` shows and how: colour ranges, point-cloud density, ToF defaults."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, get_args

from selftof.data.config import LayoutConfig, ToFConfig
from selftof.errors import UsageError
from selftof.viz.encode import ImageFormat

__all__ = ["Colormap", "DepthFormat", "ViewConfig"]

Colormap = Literal["turbo", "inferno", "magma", "plasma", "viridis"]
"""Colour maps both Rerun and OpenCV know by these names."""
DepthFormat = Literal["png", "raw"]
"""How a recording stores depth images: 16-bit PNG in millimetres, or raw float32 metres."""
_MAX_JPEG_QUALITY = 100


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
    max_points: int = 10_000
    """Most 3D points per frame: the enhanced depth is subsampled on a regular pixel grid to stay
    under it. Each point takes 16 bytes of the recording (position and colour, hardly
    compressible): at 10 000 a 128x128 depth gives every second pixel in each direction (4096
    points, 20 MB in the demo's 10 s session; 60 000 would keep every pixel, 79 MB)."""
    image_format: ImageFormat = "jpeg"
    """How the camera frames that the log holds raw, and the abs-rel error images, are stored:
    JPEG at `jpeg_quality`, PNG (lossless) or raw RGB. Camera frames the log holds as JPEG or PNG
    are stored as they are."""
    jpeg_quality: int = 90
    """JPEG quality of the images stored as JPEG, 1 to 100."""
    depth_format: DepthFormat = "png"
    """How ground-truth and enhanced depth are stored: "png", 16-bit PNG in 1 mm steps (exact to
    half a millimetre, a quarter to a twenty-fifth of float32's size in the demo), or "raw"
    float32 metres. The 8x8 zone depth stays float32."""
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
        if self.image_format not in get_args(ImageFormat):
            raise UsageError(
                f"view: image_format must be one of {', '.join(get_args(ImageFormat))}, "
                f"got {self.image_format!r}"
            )
        if not 1 <= self.jpeg_quality <= _MAX_JPEG_QUALITY:
            raise UsageError(f"view: jpeg_quality must be from 1 to 100, got {self.jpeg_quality}")
        if self.depth_format not in get_args(DepthFormat):
            raise UsageError(
                f"view: depth_format must be one of {', '.join(get_args(DepthFormat))}, "
                f"got {self.depth_format!r}"
            )
        if self.match_window < 1:
            raise UsageError(f"view: match_window must be at least 1, got {self.match_window}")
