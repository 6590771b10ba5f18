"""Numpy helpers that turn depth into what the viewer draws: resampled grids, points, colours.

Pixel convention (OpenCV's, as `selftof.types.Intrinsics`): the centre of pixel (row i, column j)
is at (u, v) = (j, i). Two images with intrinsics of the same optical centre and orientation (a
crop or a resize of one camera, as the zone layout makes) map onto each other by an affine map
per axis, u_b = (u_a - cx_a) * fx_b / fx_a + cx_b, so every lookup here is separable.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from selftof.data.layout import ZoneRegion
from selftof.errors import UsageError
from selftof.evaluation.figures import colorize
from selftof.types import Intrinsics

__all__ = [
    "abs_rel_map",
    "backproject",
    "colorize",
    "nearest_indices",
    "point_colors",
    "point_stride",
    "region_boxes",
    "resample_depth",
    "zone_points",
]

# Colour of points whose pixel falls outside the camera image (neutral grey).
_OUTSIDE_RGB = (128, 128, 128)


def nearest_indices(
    src: Intrinsics, dst: Intrinsics
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """Return, for every row and column of `dst`, the nearest row / column of `src`, -1 outside.

    Returns (rows (dst.height,), cols (dst.width,)).
    """
    u_dst = np.arange(dst.width, dtype=np.float64)
    v_dst = np.arange(dst.height, dtype=np.float64)
    u_src = (u_dst - dst.cx) * (src.fx / dst.fx) + src.cx
    v_src = (v_dst - dst.cy) * (src.fy / dst.fy) + src.cy
    cols = np.floor(u_src + 0.5).astype(np.int64)
    rows = np.floor(v_src + 0.5).astype(np.int64)
    cols[(cols < 0) | (cols >= src.width)] = -1
    rows[(rows < 0) | (rows >= src.height)] = -1
    return rows, cols


def resample_depth(
    depth_m: npt.NDArray[np.float32], src: Intrinsics, dst: Intrinsics
) -> npt.NDArray[np.float32]:
    """Return `depth_m` (src.height, src.width) on the pixel grid of `dst`, nearest neighbour.

    Pixels of `dst` that see nothing of `src` get 0 (no depth). Returns (dst.height, dst.width).
    """
    if depth_m.shape != (src.height, src.width):
        raise UsageError(
            f"depth of shape {depth_m.shape} does not match its {src.width}x{src.height} intrinsics"
        )
    rows, cols = nearest_indices(src, dst)
    out = depth_m[np.ix_(np.maximum(rows, 0), np.maximum(cols, 0))].astype(np.float32)
    out[rows < 0, :] = 0.0
    out[:, cols < 0] = 0.0
    return out


def point_stride(height: int, width: int, max_points: int) -> int:
    """Return the smallest pixel step that keeps an (height, width) grid under `max_points`."""
    return max(1, math.ceil(math.sqrt(height * width / max_points)))


def backproject(
    depth_m: npt.NDArray[np.float32], K: Intrinsics, stride: int = 1
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """Lift every `stride`-th pixel with a depth to a 3D point in the camera's optical frame.

    `depth_m` is (H, W) z-depth in metres, 0 or non-finite where there is none. Returns the points
    (N, 3) float32 and the row (N,) and column (N,) of the pixel each came from.
    """
    if depth_m.shape != (K.height, K.width):
        raise UsageError(
            f"depth of shape {depth_m.shape} does not match its {K.width}x{K.height} intrinsics"
        )
    sub = depth_m[::stride, ::stride]
    with np.errstate(invalid="ignore"):
        r, c = np.nonzero(np.isfinite(sub) & (sub > 0))
    rows = (r * stride).astype(np.int64)
    cols = (c * stride).astype(np.int64)
    z = depth_m[rows, cols].astype(np.float64)
    x = (cols - K.cx) / K.fx * z
    y = (rows - K.cy) / K.fy * z
    return np.stack([x, y, z], axis=1).astype(np.float32), rows, cols


def point_colors(
    rows: npt.NDArray[np.int64],
    cols: npt.NDArray[np.int64],
    depth_K: Intrinsics,
    image_rgb: npt.NDArray[np.uint8],
    image_K: Intrinsics,
) -> npt.NDArray[np.uint8]:
    """Return the RGB colour (N, 3) the camera sees at depth pixels (`rows`, `cols`) (N,).

    The depth grid (`depth_K`) and the image (`image_K`, (H, W, 3)) share one optical centre.
    Pixels outside the image are grey.
    """
    img_rows, img_cols = nearest_indices(image_K, depth_K)
    r = img_rows[rows]
    c = img_cols[cols]
    inside = (r >= 0) & (c >= 0)
    out = np.empty((rows.size, 3), np.uint8)
    out[:] = _OUTSIDE_RGB
    out[inside] = image_rgb[r[inside], c[inside]]
    return out


def abs_rel_map(
    pred_m: npt.NDArray[np.float32], gt_m: npt.NDArray[np.float32]
) -> npt.NDArray[np.float32]:
    """Return |pred - gt| / gt per pixel (H, W), NaN where either has no depth."""
    if pred_m.shape != gt_m.shape:
        raise UsageError(f"prediction {pred_m.shape} and ground truth {gt_m.shape} differ")
    with np.errstate(invalid="ignore", divide="ignore"):
        ok = np.isfinite(pred_m) & np.isfinite(gt_m) & (pred_m > 0) & (gt_m > 0)
        err = np.abs(pred_m - gt_m) / gt_m
    return np.where(ok, err, np.nan).astype(np.float32)


def region_boxes(region: ZoneRegion, grid: tuple[int, int]) -> npt.NDArray[np.float64]:
    """Return the boxes (rows * cols, 4) x0, y0, x1, y1 that tile `region` as a (rows, cols) grid.

    Row-major, row 0 at the top; pixel-corner coordinates like the region's (pixel i spans
    [i, i + 1]), which are also Rerun's image coordinates.
    """
    rows, cols = grid
    xs = region.x0 + region.width * np.arange(cols + 1) / cols
    ys = region.y0 + region.height * np.arange(rows + 1) / rows
    x0, y0 = np.meshgrid(xs[:-1], ys[:-1])
    x1, y1 = np.meshgrid(xs[1:], ys[1:])
    return np.stack([x0, y0, x1, y1], axis=-1).reshape(rows * cols, 4)


def zone_points(
    depth_m: npt.NDArray[np.float32], boxes: npt.NDArray[np.float64], K: Intrinsics
) -> npt.NDArray[np.float32]:
    """Return the 3D point (rows * cols, 3) of every zone: its centre ray at its z-depth.

    `depth_m` is (rows, cols), 0 where invalid (those points have z = 0); `boxes` (rows * cols, 4)
    are pixel-corner boxes from `region_boxes`.
    """
    z = depth_m.reshape(-1).astype(np.float64)
    # Box centres in pixel-corner coordinates, moved to OpenCV's pixel-centre convention.
    u = 0.5 * (boxes[:, 0] + boxes[:, 2]) - 0.5
    v = 0.5 * (boxes[:, 1] + boxes[:, 3]) - 0.5
    return np.stack([(u - K.cx) / K.fx * z, (v - K.cy) / K.fy * z, z], axis=1).astype(np.float32)
