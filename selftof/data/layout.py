"""Zone layout: where the ToF zones fall in the camera image, and the model input they tile.

The zones cover a rectangle of the image (the *zone region*). The image is cropped to that region
(padded with black where it passes the border) and resized to the model input size, so the R x C
zones tile the model input exactly as (H/R) x (W/C) blocks, as in the paper; the intrinsics are
moved and scaled to match. Three layouts give the region:

- `fov`: the ToF sits beside the camera and looks the same way. Its field of view (45 x 45 degrees
  for the VL53L5CX, or as its messages say) maps to the rectangle of half-size
  fx * tan(fov_x / 2) by fy * tan(fov_y / 2) centred on the principal point.
- `full`: the zones tile the whole image (SelfToF's setting on NYU).
- `boxes`: per-zone pixel boxes from a calibration (DELTAR's ZJU-L5 data carries such boxes); the
  region is their bounding box, and each zone goes to the grid cell its box's centre falls in.

Coordinates here are pixel-corner coordinates (pixel i spans [i, i + 1]); intrinsics use pixel
centres (OpenCV), so the principal point is at corner coordinate cx + 0.5.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import numpy as np
import numpy.typing as npt

from selftof.data.config import DEFAULT_TOF_FOV_DEG, LayoutConfig
from selftof.errors import InputError, UsageError
from selftof.types import Intrinsics

__all__ = ["ZoneLayout", "ZoneRegion", "load_zone_boxes", "make_layout"]

_Z = TypeVar("_Z", bound=np.generic)

log = logging.getLogger(__name__)

# Boxes that stray from the uniform grid by more than this part of a cell get a warning: the
# dataset treats zones as uniform cells of the region.
_BOX_DEVIATION_WARN = 0.25


@dataclass(frozen=True)
class ZoneRegion:
    """A rectangle of the source image in pixel-corner coordinates."""

    x0: float
    y0: float
    width: float
    height: float


def _fov_region(k: Intrinsics, fov_deg: tuple[float, float]) -> ZoneRegion:
    """Return the rectangle a co-located sensor's field of view covers (interface 2)."""
    half_x = k.fx * math.tan(math.radians(fov_deg[0]) / 2.0)
    half_y = k.fy * math.tan(math.radians(fov_deg[1]) / 2.0)
    return ZoneRegion(k.cx + 0.5 - half_x, k.cy + 0.5 - half_y, 2.0 * half_x, 2.0 * half_y)


def load_zone_boxes(path: str | Path) -> npt.NDArray[np.float64]:
    """Read a zone-box file: JSON `{"rows": R, "cols": C, "boxes": [[y0, x0, y1, x1], ...]}`.

    One box per zone in the ToF message's order (row-major), in source-image pixel-corner
    coordinates, y1 and x1 exclusive (DELTAR's `fr` convention). Returns (R, C, 4).
    """
    path = Path(path)
    form = '{"rows": R, "cols": C, "boxes": [[y0, x0, y1, x1], ...]}'
    try:
        data = json.loads(path.read_text())
    except OSError as err:
        raise InputError(f"cannot read zone boxes from {path}: {err.strerror or err}") from err
    except ValueError as err:
        raise InputError(f"{path} is not JSON ({err}); a zone-box file is {form}") from err
    missing = [k for k in ("rows", "cols", "boxes") if not isinstance(data, dict) or k not in data]
    if missing:
        raise InputError(f"{path}: a zone-box file is {form}; this one has no {', '.join(missing)}")
    try:
        rows, cols = int(data["rows"]), int(data["cols"])
        boxes = np.asarray(data["boxes"], dtype=np.float64)
    except (ValueError, TypeError, OverflowError) as err:
        raise InputError(f"{path}: rows and cols must be integers, boxes numbers: {form}") from err
    if not np.isfinite(boxes).all():
        raise InputError(f"{path}: the boxes must be finite numbers")
    if rows <= 0 or cols <= 0 or boxes.shape != (rows * cols, 4):
        raise InputError(
            f"{path}: expected {rows}x{cols} = {rows * cols} boxes of [y0, x0, y1, x1], "
            f"got an array of shape {boxes.shape}"
        )
    if np.any(boxes[:, 2] <= boxes[:, 0]) or np.any(boxes[:, 3] <= boxes[:, 1]):
        raise InputError(f"{path}: every box needs y1 > y0 and x1 > x0")
    return boxes.reshape(rows, cols, 4)


def _boxes_region(
    boxes: npt.NDArray[np.float64], where: str
) -> tuple[ZoneRegion, npt.NDArray[np.int64]]:
    """Return the boxes' bounding region and, per message zone, the grid cell it falls in."""
    rows, cols = boxes.shape[:2]
    flat = boxes.reshape(-1, 4)
    y0, x0 = float(flat[:, 0].min()), float(flat[:, 1].min())
    y1, x1 = float(flat[:, 2].max()), float(flat[:, 3].max())
    cell_h, cell_w = (y1 - y0) / rows, (x1 - x0) / cols
    centre_y = (flat[:, 0] + flat[:, 2]) / 2.0
    centre_x = (flat[:, 1] + flat[:, 3]) / 2.0
    row = np.clip(((centre_y - y0) // cell_h).astype(np.int64), 0, rows - 1)
    col = np.clip(((centre_x - x0) // cell_w).astype(np.int64), 0, cols - 1)
    cell = row * cols + col
    if np.unique(cell).size != cell.size:
        raise InputError(f"{where}: the zone boxes do not form a {rows}x{cols} grid")
    edges = np.stack(
        [y0 + row * cell_h, x0 + col * cell_w, y0 + (row + 1) * cell_h, x0 + (col + 1) * cell_w],
        axis=1,
    )
    deviation = np.abs(flat - edges) / np.array([cell_h, cell_w, cell_h, cell_w])
    if deviation.max() > _BOX_DEVIATION_WARN:
        log.warning(
            "%s: zone boxes stray from a uniform %dx%d grid by up to %.0f%% of a cell; "
            "zones are used as uniform cells of their bounding box",
            where,
            rows,
            cols,
            100 * deviation.max(),
        )
    return ZoneRegion(x0, y0, x1 - x0, y1 - y0), cell


@dataclass(frozen=True)
class ZoneLayout:
    """A zone region, the zone reordering, and the model input size; crops and resizes."""

    region: ZoneRegion
    width: int
    height: int
    grid: tuple[int, int]
    """(rows, cols) of the ToF messages."""
    cell_of_zone: npt.NDArray[np.int64] | None = None
    """(rows * cols,) grid cell of each message zone (boxes layout), None for the identity."""
    transpose: bool = False
    flip_x: bool = False
    flip_y: bool = False

    @property
    def model_grid(self) -> tuple[int, int]:
        """Return (rows, cols) of the zones as the model sees them."""
        rows, cols = self.grid
        return (cols, rows) if self.transpose else (rows, cols)

    @property
    def scale(self) -> tuple[float, float]:
        """Return the (x, y) factor from source to model-input pixels."""
        return self.width / self.region.width, self.height / self.region.height

    def arrange(self, zones: npt.NDArray[_Z]) -> npt.NDArray[_Z]:
        """Return zones (rows, cols) of a message in the model's order (rows', cols')."""
        out = zones
        if self.cell_of_zone is not None:
            placed = np.empty_like(zones.reshape(-1))
            placed[self.cell_of_zone] = zones.reshape(-1)
            out = placed.reshape(zones.shape)
        if self.transpose:
            out = out.T
        if self.flip_x:
            out = out[:, ::-1]
        if self.flip_y:
            out = out[::-1, :]
        return np.ascontiguousarray(out)

    def _matrix(self, factor: int) -> npt.NDArray[np.float64]:
        """Return the 2x3 affine map from source to (factor x) model-input pixel centres."""
        sx, sy = self.scale
        sx, sy = sx * factor, sy * factor
        return np.array(
            [
                [sx, 0.0, sx * (0.5 - self.region.x0) - 0.5],
                [0.0, sy, sy * (0.5 - self.region.y0) - 0.5],
            ]
        )

    def intrinsics(self, k: Intrinsics) -> Intrinsics:
        """Return the intrinsics of the model input made from an image with intrinsics `k`."""
        m = self._matrix(1)
        return Intrinsics(
            k.fx * m[0, 0],
            k.fy * m[1, 1],
            k.cx * m[0, 0] + m[0, 2],
            k.cy * m[1, 1] + m[1, 2],
            self.width,
            self.height,
        )

    def image(self, rgb: npt.NDArray[np.uint8]) -> npt.NDArray[np.uint8]:
        """Crop (pad with black) and resize an (H, W, 3) image to the model input size.

        Shrinking first warps bilinearly to an integer multiple of the output size, then
        averages whole blocks (INTER_AREA at an integer factor is an exact box filter), so the
        result is antialiased and the zone grid stays sub-pixel exact.
        """
        import cv2

        shrink = 1.0 / min(self.scale)
        factor = max(1, math.ceil(shrink - 1e-9))
        size = (self.width * factor, self.height * factor)
        warped = cv2.warpAffine(
            rgb,
            self._matrix(factor),
            size,
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=(0, 0, 0),
        )
        if factor > 1:
            warped = cv2.resize(warped, (self.width, self.height), interpolation=cv2.INTER_AREA)
        return np.asarray(warped, np.uint8)

    def depth(self, depth_m: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
        """Crop and resize an (H, W) depth map by nearest sampling (0 stays invalid, and no
        invalid value is blended into a valid one); outside the image is 0."""
        import cv2

        warped = cv2.warpAffine(
            np.ascontiguousarray(depth_m, np.float32),
            self._matrix(1),
            (self.width, self.height),
            flags=cv2.INTER_NEAREST,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0.0,
        )
        return np.asarray(warped, np.float32)

    def valid_box(self, src_width: int, src_height: int) -> tuple[int, int, int, int]:
        """Return (x0, y0, x1, y1), x1 and y1 exclusive: the model-input pixels that lie wholly
        inside a source image of the given size (the rest is padding)."""
        sx, sy = self.scale
        x0 = math.ceil(max(0.0, -self.region.x0 * sx) - 1e-6)
        y0 = math.ceil(max(0.0, -self.region.y0 * sy) - 1e-6)
        x1 = math.floor(min(float(self.width), (src_width - self.region.x0) * sx) + 1e-6)
        y1 = math.floor(min(float(self.height), (src_height - self.region.y0) * sy) + 1e-6)
        return x0, y0, max(x0, x1), max(y0, y1)


def make_layout(
    cfg: LayoutConfig,
    k: Intrinsics,
    grid: tuple[int, int],
    tof_fov_deg: tuple[float, float] | None = None,
    boxes: npt.NDArray[np.float64] | None = None,
) -> ZoneLayout:
    """Build the layout for a camera with intrinsics `k` and a ToF of `grid` (rows, cols).

    `tof_fov_deg` is the field of view the ToF messages state; `cfg.tof_fov_deg` overrides it;
    without either the VL53L5CX's 45 x 45 degrees is used. `boxes` (R, C, 4), as
    `load_zone_boxes` returns them, stand for the box file of the boxes layout (a data set that
    carries its boxes).
    """
    cell_of_zone = None
    if cfg.kind == "fov":
        fov = cfg.tof_fov_deg or tof_fov_deg or DEFAULT_TOF_FOV_DEG
        if not all(0.0 < f < 180.0 for f in fov):
            raise UsageError(f"ToF field of view must be in (0, 180) degrees, got {fov}")
        region = _fov_region(k, fov)
    elif cfg.kind == "full":
        region = ZoneRegion(0.0, 0.0, float(k.width), float(k.height))
    elif cfg.kind == "boxes":
        if boxes is not None:
            where = "the zone boxes"
        elif cfg.boxes_path is not None:
            where = str(cfg.boxes_path)
            boxes = load_zone_boxes(cfg.boxes_path)
        else:
            raise UsageError("the boxes layout needs a zone-box file")
        if boxes.shape[:2] != grid:
            raise InputError(
                f"{where} holds {boxes.shape[0]}x{boxes.shape[1]} boxes, "
                f"the ToF has {grid[0]}x{grid[1]} zones"
            )
        region, cell_of_zone = _boxes_region(boxes, where)
    else:
        raise UsageError(f"unknown zone layout {cfg.kind!r}; choose fov, full or a box file")
    layout = ZoneLayout(
        region, cfg.width, cfg.height, grid, cell_of_zone, cfg.transpose, cfg.flip_x, cfg.flip_y
    )
    rows, cols = layout.model_grid
    if cfg.width <= 0 or cfg.height <= 0 or cfg.height % rows or cfg.width % cols:
        raise UsageError(
            f"model input {cfg.width}x{cfg.height} must split into {rows}x{cols} equal zones "
            f"(width divisible by {cols}, height by {rows})"
        )
    return layout
