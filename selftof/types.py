"""Plain typed records shared by every layer: camera intrinsics, camera frames, ToF frames.

Conventions used throughout selftof:

- Time stamps are integer nanoseconds (`stamp_ns`), from the message header when it has one.
- Images are RGB `uint8` arrays of shape (H, W, 3), row 0 at the top.
- Camera frames follow the optical convention (x right, y down, z forward, as OpenCV and ROS
  `*_optical_frame`); depth is the z coordinate in metres (`depth_m`), not the ray length.
- A ToF frame is a grid of zones of shape (rows, cols), row-major; row 0 is the top of the image
  and column 0 its left, as the camera sees them. Invalid zones carry depth 0 and `valid == False`.
- Poses are 4x4 homogeneous matrices named `dst_T_src` (maps points from `src` into `dst`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

__all__ = [
    "DEFAULT_VALID_STATUS",
    "CameraFrame",
    "Intrinsics",
    "ProgressCallback",
    "ToFFrame",
    "pinhole_problem",
]

# ST's ULD header: "5 & 9 means ranging OK" (5 valid, 9 valid with merged pulse).
DEFAULT_VALID_STATUS: frozenset[int] = frozenset({5, 9})


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of an image of `width` x `height` pixels (no distortion)."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @property
    def K(self) -> npt.NDArray[np.float64]:
        """Return the 3x3 camera matrix."""
        return np.array(
            [[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]], dtype=np.float64
        )

    def crop(self, x0: float, y0: float, width: int, height: int) -> Intrinsics:
        """Return the intrinsics of the crop whose top-left pixel corner is at (x0, y0)."""
        return Intrinsics(self.fx, self.fy, self.cx - x0, self.cy - y0, width, height)

    def resize(self, width: int, height: int) -> Intrinsics:
        """Return the intrinsics after resizing the image to `width` x `height`.

        Uses the pixel-corner convention (a pixel centre at i + 0.5 maps to (i + 0.5) * scale), the
        one OpenCV's and torch's `align_corners=False` resizing follow.
        """
        sx = width / self.width
        sy = height / self.height
        return Intrinsics(
            self.fx * sx,
            self.fy * sy,
            (self.cx + 0.5) * sx - 0.5,
            (self.cy + 0.5) * sy - 0.5,
            width,
            height,
        )

    def problem(self) -> str | None:
        """Return why these intrinsics describe no camera (`pinhole_problem`), or None."""
        return pinhole_problem(self.fx, self.fy, self.cx, self.cy, self.width, self.height)


def pinhole_problem(
    fx: float, fy: float, cx: float, cy: float, width: int | None = None, height: int | None = None
) -> str | None:
    """Return why fx, fy, cx, cy describe no pinhole camera, or None: every value finite, focal
    lengths positive and, when the image size is given, the principal point within the image
    (pixel corners: -0.5 to W - 0.5)."""
    if not all(math.isfinite(v) for v in (fx, fy, cx, cy)):
        return "fx, fy, cx and cy must be finite numbers"
    if fx <= 0 or fy <= 0:
        return f"focal lengths must be positive pixels, got fx {fx:g}, fy {fy:g}"
    if width is None or height is None:
        return None
    if width < 1 or height < 1:
        return f"the image size must be positive, got {width}x{height}"
    if not (-0.5 <= cx <= width - 0.5 and -0.5 <= cy <= height - 0.5):
        return f"the principal point ({cx:g}, {cy:g}) lies outside the {width}x{height} image"
    return None


@dataclass(frozen=True)
class CameraFrame:
    """One decoded camera image."""

    stamp_ns: int
    image_rgb: npt.NDArray[np.uint8]
    """(H, W, 3) uint8, RGB."""
    frame_id: str = ""
    log_time_ns: int = 0


@dataclass(frozen=True)
class ToFFrame:
    """One multi-zone ToF measurement (e.g. VL53L5CX 8x8)."""

    stamp_ns: int
    depth_m: npt.NDArray[np.float32]
    """(rows, cols) float32 zone mean distance in metres; 0 where invalid."""
    valid: npt.NDArray[np.bool_]
    """(rows, cols) bool."""
    sigma_m: npt.NDArray[np.float32] = field(default_factory=lambda: np.zeros((0, 0), np.float32))
    """(rows, cols) float32 1-sigma range noise in metres; empty when the source has none."""
    status: npt.NDArray[np.uint8] = field(default_factory=lambda: np.zeros((0, 0), np.uint8))
    """(rows, cols) uint8 ST target status; empty when the source has none."""
    fov_deg: tuple[float, float] | None = None
    """Horizontal and vertical field of view when the message says it."""
    frame_id: str = ""
    log_time_ns: int = 0

    @property
    def grid(self) -> tuple[int, int]:
        """Return (rows, cols)."""
        rows, cols = self.depth_m.shape
        return int(rows), int(cols)


ProgressCallback = Callable[[int, int | None], None]
"""Called as `progress(done, total)` by long library operations; `total` is None when unknown."""
