"""Configuration of `ingest`: topics, zone layout, ToF validity, sync, triplets and the split."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from selftof.config import check_frame_memory
from selftof.errors import UsageError
from selftof.io.detect import TopicChoice
from selftof.types import DEFAULT_VALID_STATUS

__all__ = ["IngestConfig", "LayoutConfig", "SyncConfig", "ToFConfig", "TripletConfig"]


@dataclass(frozen=True)
class LayoutConfig:
    """Where the ToF zones fall in the camera image, and the model input they become."""

    kind: Literal["fov", "full", "boxes"] = "fov"
    """fov: a co-located sensor whose field of view is a rectangle centred on the principal
    point; full: the zones tile the whole image (the paper's setting); boxes: per-zone pixel boxes
    read from `boxes_path` (as from a calibration)."""
    boxes_path: str | None = None
    """JSON file of per-zone boxes, for kind "boxes" (format in docs/logs.md)."""
    tof_fov_deg: tuple[float, float] | None = None
    """(horizontal, vertical) ToF field of view; None: from the ToF messages, else 45 x 45."""
    transpose: bool = False
    """Transpose the zone grid first (ST's ULD library returns zones transposed against
    the datasheet's zone map)."""
    flip_x: bool = False
    """Then mirror the zone columns."""
    flip_y: bool = False
    """Then mirror the zone rows."""
    width: int = 256
    """Model input width in pixels (SelfToF: 256)."""
    height: int = 256
    """Model input height in pixels (SelfToF: 256)."""

    def __post_init__(self) -> None:
        """Refuse a model input size that is empty or whose frames cannot fit in memory."""
        if self.width < 1 or self.height < 1:
            raise UsageError(f"--size must be at least 1x1 pixels, got {self.width}x{self.height}")
        check_frame_memory(self.width, self.height, MODEL_INPUT_BYTES_PER_PIXEL, "--size")


MODEL_INPUT_BYTES_PER_PIXEL = 16
"""Memory a frame at the model input holds per pixel while it is made and stored (RGB bytes,
float ground truth, resampling buffers)."""


MAX_TIME_S = 3600.0
"""The longest pairing tolerance or triplet offset taken (an hour: anything longer means nothing
for frames of one session, and keeps their nanosecond counts finite integers)."""
MAX_STATUS = 255
"""ST target statuses are one byte."""

# VL53L5CX: 45 x 45 degrees field of view (ST datasheet).
DEFAULT_TOF_FOV_DEG = (45.0, 45.0)


@dataclass(frozen=True)
class ToFConfig:
    """Which ToF zones count as valid."""

    valid_status: tuple[int, ...] = tuple(sorted(DEFAULT_VALID_STATUS))
    """ST target statuses that mean "ranging OK" (ST's header: 5 and 9)."""
    max_range_m: float = 4.0
    """Zones farther than this are invalid (the VL53L5CX ranges to about 4 m; DELTAR's cap)."""

    def __post_init__(self) -> None:
        """Refuse settings that would leave no valid zone."""
        if not self.valid_status or not all(0 <= v <= MAX_STATUS for v in self.valid_status):
            raise UsageError(
                f"valid statuses are one or more of 0-{MAX_STATUS}, got {self.valid_status}"
            )
        if not self.max_range_m > 0:
            raise UsageError(f"--max-range must be positive, got {self.max_range_m}")


@dataclass(frozen=True)
class SyncConfig:
    """How camera frames are paired with ToF frames."""

    tolerance_s: float | None = None
    """Largest camera-ToF stamp difference of a pair; None: half the ToF period."""

    def __post_init__(self) -> None:
        """Refuse a tolerance that is not a positive time."""
        t = self.tolerance_s
        if t is not None and not (math.isfinite(t) and 0.0 < t <= MAX_TIME_S):
            raise UsageError(f"--sync-tolerance-s must be in (0, {MAX_TIME_S:g}] s, got {t}")


@dataclass(frozen=True)
class TripletConfig:
    """How (source, target, source) triplets are chosen among the synced frames."""

    stride: int = 5
    """Take a target every `stride` synced frames (the paper's NYU sequences are subsampled
    every 5 frames of the 30 Hz video)."""
    offset_s: float = 1.0 / 3.0
    """Sources this far before and after the target (the paper: within +-10 frames at 30 Hz)."""
    offset_tolerance: float = 0.25
    """A source frame may be off its ideal time by this fraction of `offset_s`."""
    min_motion: float = 0.01
    """Drop triplets whose target differs from a source by less than this mean absolute
    difference of RGB values (in [0, 1]): a still camera teaches the pose net nothing, and
    Monodepth2-style training needs parallax. selftof's default, not the paper's."""
    val_fraction: float = 0.1
    """Part of each log's triplets, its last in time, kept for validation."""

    def __post_init__(self) -> None:
        """Refuse triplet settings outside their ranges (one message names them all)."""
        ok = (
            self.stride >= 1
            and math.isfinite(self.offset_s)
            and 0.0 < self.offset_s <= MAX_TIME_S
            and 0.0 <= self.offset_tolerance < 1.0
            and 0.0 <= self.min_motion <= 1.0
            and 0.0 <= self.val_fraction < 1.0
        )
        if not ok:
            raise UsageError(
                f"triplets need --stride >= 1, --offset-s in (0, {MAX_TIME_S:g}] s, "
                "--min-motion in [0, 1] and --val-fraction in [0, 1); got stride "
                f"{self.stride}, offset {self.offset_s}, min motion {self.min_motion}, val "
                f"fraction {self.val_fraction}"
            )


@dataclass(frozen=True)
class IngestConfig:
    """Everything `ingest_logs` needs besides the paths."""

    topics: TopicChoice = field(default_factory=TopicChoice)
    intrinsics: tuple[float, float, float, float] | None = None
    """(fx, fy, cx, cy) of the camera in pixels, for logs without a camera info topic (or to
    override it)."""
    layout: LayoutConfig = field(default_factory=LayoutConfig)
    tof: ToFConfig = field(default_factory=ToFConfig)
    sync: SyncConfig = field(default_factory=SyncConfig)
    triplets: TripletConfig = field(default_factory=TripletConfig)
