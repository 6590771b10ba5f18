"""Compress what a recording stores: camera and error images as JPEG or PNG, depth as 16-bit PNG.

A 10 s session of 640x480 frames held raw made a 366 MB recording, most of it float32 ground
truth (1.2 MB a frame); stored this way the same session takes a sixth of that (docs/viewer.md).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import numpy.typing as npt

from selftof.errors import InputError

__all__ = ["DEPTH_STEP_M", "ImageFormat", "encode_depth_png", "encode_rgb"]

ImageFormat = Literal["jpeg", "png", "raw"]
"""How a recording stores an RGB image: JPEG (lossy), PNG (lossless) or raw pixels."""

DEPTH_STEP_M = 0.001
"""Depth step of a 16-bit depth PNG, metres: 1 mm, as ROS's 16UC1 depth images use; a depth image
reaching past 65.535 m is stored in steps ten times coarser until it fits."""
_UINT16_MAX = 65535
# zlib level of the PNGs: on the demo's 640x480 ground truth level 3 gives 44 KB in 22 ms, level 1
# 53 KB in 11 ms, level 9 28 KB in 316 ms (measured on this project's 2-core machine).
_PNG_LEVEL = 3


def encode_rgb(
    image_rgb: npt.NDArray[np.uint8], image_format: ImageFormat, jpeg_quality: int
) -> tuple[bytes, str] | None:
    """Return an RGB image (H, W, 3) as JPEG or PNG bytes and their media type; None for "raw"."""
    import cv2

    if image_format == "raw":
        return None
    bgr = np.ascontiguousarray(image_rgb[..., ::-1])
    if image_format == "jpeg":
        ok, data = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
        media_type = "image/jpeg"
    else:
        ok, data = cv2.imencode(".png", bgr, [cv2.IMWRITE_PNG_COMPRESSION, _PNG_LEVEL])
        media_type = "image/png"
    if not ok:
        raise InputError(f"cannot encode a {image_rgb.shape} image as {image_format}")
    return bytes(data.tobytes()), media_type


def encode_depth_png(depth_m: npt.NDArray[np.floating]) -> tuple[bytes, float]:
    """Return depth (H, W), metres, as a 16-bit single-channel PNG and its steps per metre.

    0 in the PNG means no depth (as 0, NaN or a negative value in `depth_m`). The step is
    `DEPTH_STEP_M`, or ten times coarser as often as the image's largest depth needs; the
    returned steps per metre is what Rerun calls the depth image's `meter`.
    """
    import cv2

    depth = np.asarray(depth_m, np.float64)
    with np.errstate(invalid="ignore"):
        clean = np.where(np.isfinite(depth) & (depth > 0), depth, 0.0)
    units_per_m = 1.0 / DEPTH_STEP_M
    while round(clean.max(initial=0.0) * units_per_m) > _UINT16_MAX:
        units_per_m /= 10.0
    units = np.round(clean * units_per_m).astype(np.uint16)
    ok, data = cv2.imencode(".png", units, [cv2.IMWRITE_PNG_COMPRESSION, _PNG_LEVEL])
    if not ok:
        raise InputError(f"cannot encode a {units.shape} depth image as PNG")
    return bytes(data.tobytes()), units_per_m
