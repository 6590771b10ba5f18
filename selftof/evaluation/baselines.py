"""Classic upsampling of the ToF zones to a dense depth map: the baselines that need no model.

The zones tile the image as everywhere in selftof (R x C equal blocks, row-major; the zone layout
has already cropped the image to them). Invalid zones are filled from the nearest valid zone for
`nearest` and `guided`, and left out of the interpolation weights for `bilinear`. A frame with no
valid zone gives an all-NaN map.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from selftof.errors import UsageError
from selftof.evaluation.methods import BASELINES
from selftof.geometry.upsample import (
    PUBLISHED_GUIDED_EPS,
    PUBLISHED_GUIDED_RADIUS_PX,
    scaled_guided_radius,
)

__all__ = ["BASELINES", "BaselineConfig", "upsample_zones"]

FloatArray = npt.NDArray[np.float32]


@dataclass(frozen=True)
class BaselineConfig:
    """Settings of the classic baselines."""

    guided_radius_px: int | None = None
    """Guided-filter window radius in pixels; None: the published comparison's 10 px at a
    256 px image height, scaled to the image's height (5 px at 128)."""
    guided_eps: float = PUBLISHED_GUIDED_EPS
    """Guided-filter regulariser in squared units of the guide scaled to [0, 1], as the
    published comparison filters (its eps 1.0)."""

    def radius_for(self, height_px: int) -> int:
        """Return the guided-filter radius used on an image `height_px` tall."""
        if self.guided_radius_px is not None:
            return self.guided_radius_px
        return scaled_guided_radius(PUBLISHED_GUIDED_RADIUS_PX, height_px)

    def describe(self) -> str:
        """Return the guided filter's settings as a short text, e.g. 'r 5 px, eps 1'."""
        radius = (
            f"{self.guided_radius_px} px"
            if self.guided_radius_px is not None
            else f"{PUBLISHED_GUIDED_RADIUS_PX} px at 256 px, scaled"
        )
        return f"radius {radius}, eps {self.guided_eps:g}"


def _fill_invalid(depth_m: FloatArray, valid: npt.NDArray[np.bool_]) -> FloatArray:
    """Give each invalid zone the value of the nearest valid zone (grid distance; ties: first)."""
    if valid.all():
        return depth_m.astype(np.float32)
    rows, cols = depth_m.shape
    vr, vc = np.nonzero(valid)
    rr, cc = np.mgrid[0:rows, 0:cols]
    dist = (rr[..., None] - vr) ** 2 + (cc[..., None] - vc) ** 2
    nearest = np.argmin(dist, axis=-1)
    return depth_m[vr[nearest], vc[nearest]].astype(np.float32)


def _interp_matrix(n_out: int, n_zones: int) -> npt.NDArray[np.float64]:
    """Return (n_out, n_zones) linear-interpolation weights from zone centres to pixel centres."""
    u = (np.arange(n_out) + 0.5) * n_zones / n_out - 0.5
    u = np.clip(u, 0.0, n_zones - 1)
    lo = np.floor(u).astype(int)
    hi = np.minimum(lo + 1, n_zones - 1)
    frac = u - lo
    w = np.zeros((n_out, n_zones))
    np.add.at(w, (np.arange(n_out), lo), 1.0 - frac)
    np.add.at(w, (np.arange(n_out), hi), frac)
    return w


def _nearest(
    depth_m: FloatArray, valid: npt.NDArray[np.bool_], height: int, width: int
) -> FloatArray:
    rows, cols = depth_m.shape
    filled = _fill_invalid(depth_m, valid)
    zy = (np.arange(height) * rows) // height
    zx = (np.arange(width) * cols) // width
    return filled[zy[:, None], zx[None, :]]


def _bilinear(
    depth_m: FloatArray, valid: npt.NDArray[np.bool_], height: int, width: int
) -> FloatArray:
    rows, cols = depth_m.shape
    wy = _interp_matrix(height, rows)
    wx = _interp_matrix(width, cols)
    v = valid.astype(np.float64)
    num = wy @ (np.where(valid, depth_m, 0.0) * v) @ wx.T
    den = wy @ v @ wx.T
    out = _nearest(depth_m, valid, height, width).astype(np.float64)
    # Normalised interpolation: invalid zones carry no weight; pixels that only see invalid zones
    # keep the nearest valid zone's value.
    has = den > 1e-6
    out[has] = num[has] / den[has]
    return out.astype(np.float32)


def _guided(
    depth_m: FloatArray,
    valid: npt.NDArray[np.bool_],
    image_rgb: npt.NDArray[np.uint8],
    cfg: BaselineConfig,
) -> FloatArray:
    import cv2

    height, width = image_rgb.shape[:2]
    near = _nearest(depth_m, valid, height, width)
    # The published comparison filters inverse depth, guided by the RGB image in [0, 1] with
    # eps in those units. The same filter on the 0-255 image with eps x 255^2 gives the same
    # output, and OpenCV computes it exactly: with a float [0, 1] guide its result drifts from
    # the filter's below eps ~1e-3 (measured: 0.33 in inverse depth at eps 1e-4).
    inv = (1.0 / np.maximum(near, 1e-3)).astype(np.float32)
    eps_255 = cfg.guided_eps * 255.0**2
    out = cv2.ximgproc.guidedFilter(
        np.ascontiguousarray(image_rgb), inv, cfg.radius_for(height), eps_255
    )
    return (1.0 / np.maximum(out, 1e-6)).astype(np.float32)


def upsample_zones(
    method: str,
    depth_m: npt.ArrayLike,
    valid: npt.ArrayLike,
    image_rgb: npt.NDArray[np.uint8],
    cfg: BaselineConfig | None = None,
) -> FloatArray:
    """Upsample one frame's zones to a depth map of the image's size with a classic method.

    `depth_m`, `valid`: (R, C) zone means (metres) and validity; `image_rgb`: (H, W, 3) uint8, the
    image the zones tile. Returns (H, W) float32 metres, all NaN when no zone is valid.
    """
    if method not in BASELINES:
        raise UsageError(f"unknown baseline {method!r}; choose from {', '.join(BASELINES)}")
    cfg = cfg or BaselineConfig()
    d = np.asarray(depth_m, dtype=np.float32)
    v = np.asarray(valid, dtype=bool) & np.isfinite(d) & (d > 0)
    height, width = image_rgb.shape[:2]
    if not v.any():
        return np.full((height, width), np.nan, np.float32)
    if method == "nearest":
        return _nearest(d, v, height, width)
    if method == "bilinear":
        return _bilinear(d, v, height, width)
    return _guided(d, v, image_rgb, cfg)
