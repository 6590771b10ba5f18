"""The papers' own evaluation protocols, step by step: `selftof evaluate --protocol paper`.

`selftof evaluate` scores at the dataset's model input resolution by default. The published
numbers are computed differently, and these functions redo each step as the authors' code does:

NYU Depth v2, SelfToF (`evaluate_all_nyu_depth.py: evaluate` and `datasets/nyu_dataset.py:
NYUDataset` of github.com/denyingmxd/selftof):

1. The 640x480 image and depth lose a 16 px border (`NYUDataset.edge_crop`): 608x448.
2. The network sees the image resized to 256x256; zones are simulated on the depth resized to
   256x256 by nearest sampling (`MonoDataset.get_tof_depth`, PyTorch `interpolate(mode='nearest')`).
3. The predicted disparity (1 / depth) is resized bilinearly to the 608x448 ground truth
   (`cv2.resize`, default INTER_LINEAR) and inverted (`resize_prediction`, "disparity").
4. Pixels scored: 0.01 < gt < 10 m, inside the Eigen crop (`NYUDataset.default_crop`, rows 44:471
   and columns 40:601 of the 640x480 image: rows 28:455, columns 24:585 of the 608x448 one, where
   the row slice stops at the image's end, 448: rows 44:464 of 640x480 are scored), and
   in the region: in-zone = pixels of valid zones after the drop, out-of-zone = every other pixel
   (zones dropped or without a peak), the zone mask upsampled by nearest sampling twice, 8x8 to
   256x256 to 608x448 (`tof_mask`, `zone_region_mask`).
5. Scale-ambiguous methods: the prediction times median(gt) / median(pred) over those pixels;
   then the prediction is clamped to [0.01, 10] m; metrics per image, images with no pixel
   skipped, the mean over images.
6. Zone drops: one fixed mask per test image (`generate_fixed_mask.py`): NumPy's legacy
   generator seeded 115105, 64 uniform draws per image in test-file order, a zone kept where its
   draw exceeds the rate, redrawn while no zone is kept (`fixed_drop_masks`).

ZJU-L5, DELTAR (`evaluate.py: eval, predict_tta, compute_errors` of github.com/zju3dv/deltar):
the prediction is clipped to [0.001, 10] m, resized bilinearly with aligned corners to the 640x480
ground truth (`resize_prediction`, "depth_corners"); pixels 0.001 < gt < 10 m; no crop; per image,
then the mean. Zones are the recorded ones (no drop masks are published; the SelfToF generator is
used for drops).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from selftof.evaluation.metrics import EvalProtocol, depth_metrics, median_scale_factor
from selftof.geometry.sampling import nearest_index

__all__ = [
    "NYU_PROTOCOL",
    "PROTOCOLS",
    "SELFTOF_DROP_SEED",
    "ZJUL5_PROTOCOL",
    "PaperProtocol",
    "crop_mask",
    "fixed_drop_masks",
    "paper_metrics",
    "place_prediction",
    "resize_prediction",
    "zone_region_mask",
]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

SELFTOF_DROP_SEED = 115105
"""Seed of the SelfToF test drop masks (`generate_fixed_mask.py`, test files)."""

Resize = Literal["disparity", "depth_corners"]


@dataclass(frozen=True)
class PaperProtocol:
    """How one paper scores its predictions against its ground truth."""

    name: str
    """Key a dataset's manifest names it by (`protocol.name`)."""
    source: str
    """Where the steps come from."""
    min_depth_m: float
    """Ground truth above this is scored; predictions are clamped up to it."""
    max_depth_m: float
    """Ground truth below this is scored; predictions are clamped down to it."""
    crop_px: tuple[int, int, int, int] | None
    """(y0, y1, x0, x1), end exclusive, of the pixels scored, in the source image (before any
    border the dataset took off: its manifest's `protocol.offset_px`); None: all."""
    resize: Resize
    """disparity: bilinear on 1 / depth (half-pixel centres, cv2.resize); depth_corners: the
    depth clipped to the range first, bilinear with aligned corners (torch align_corners=True)."""
    drop_seed: int = SELFTOF_DROP_SEED
    """Seed of the fixed per-frame zone drop masks."""


NYU_PROTOCOL = PaperProtocol(
    name="nyu",
    source="SelfToF evaluate_all_nyu_depth.py / NYUDataset (github.com/denyingmxd/selftof)",
    min_depth_m=0.01,
    max_depth_m=10.0,
    # The Eigen crop of the 640x480 image (NYUDataset.default_crop plus its edge_crop).
    crop_px=(44, 471, 40, 601),
    resize="disparity",
)
ZJUL5_PROTOCOL = PaperProtocol(
    name="zjul5",
    source="DELTAR evaluate.py, configs/test_zjuL5.txt (github.com/zju3dv/deltar)",
    min_depth_m=1e-3,
    max_depth_m=10.0,
    crop_px=None,
    resize="depth_corners",
)
PROTOCOLS: dict[str, PaperProtocol] = {p.name: p for p in (NYU_PROTOCOL, ZJUL5_PROTOCOL)}
"""The protocols by the name a dataset's manifest gives."""


def _resize_corners(a: FloatArray, height: int, width: int) -> FloatArray:
    """Resize (h, w) bilinearly with aligned corners (torch align_corners=True)."""

    def axis(
        n_out: int, n_in: int
    ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64], FloatArray]:
        pos = np.arange(n_out) * ((n_in - 1) / (n_out - 1)) if n_out > 1 else np.zeros(1)
        lo = np.clip(np.floor(pos).astype(np.int64), 0, n_in - 1)
        hi = np.minimum(lo + 1, n_in - 1)
        return lo, hi, pos - lo

    y0, y1, fy = axis(height, a.shape[0])
    x0, x1, fx = axis(width, a.shape[1])
    top = a[y0][:, x0] * (1 - fx) + a[y0][:, x1] * fx
    bottom = a[y1][:, x0] * (1 - fx) + a[y1][:, x1] * fx
    out: FloatArray = top * (1 - fy)[:, None] + bottom * fy[:, None]
    return out


def resize_prediction(
    depth_m: npt.ArrayLike, size: tuple[int, int], protocol: PaperProtocol
) -> FloatArray:
    """Resize an (h, w) depth prediction to `size` = (H, W) as the protocol does.

    "disparity" (SelfToF): 1 / depth resized by `cv2.resize` (INTER_LINEAR), inverted back; a
    depth of 0 is an infinite disparity there as in the authors' code. "depth_corners"
    (DELTAR): the depth clipped to the protocol's range, then resized with aligned corners.
    """
    import cv2

    d = np.asarray(depth_m, np.float64)
    height, width = size
    if protocol.resize == "depth_corners":
        clipped = np.clip(d, protocol.min_depth_m, protocol.max_depth_m)
        return _resize_corners(clipped, height, width)
    with np.errstate(divide="ignore", invalid="ignore"):
        disp = (1.0 / d).astype(np.float32)
        resized = cv2.resize(disp, (width, height), interpolation=cv2.INTER_LINEAR)
        return np.asarray(1.0 / resized.astype(np.float64), np.float64)


def _paste(out: npt.NDArray[np.generic], tile: npt.NDArray[np.generic], x0: int, y0: int) -> None:
    """Write `tile` into `out` with its top-left corner at (x0, y0), clipped to `out`."""
    height, width = out.shape[:2]
    th, tw = tile.shape[:2]
    ys, xs = max(0, -y0), max(0, -x0)
    ye, xe = min(th, height - y0), min(tw, width - x0)
    if ye > ys and xe > xs:
        out[y0 + ys : y0 + ye, x0 + xs : x0 + xe] = tile[ys:ye, xs:xe]


def place_prediction(
    pred_m: FloatArray, region_px: tuple[int, int, int, int], size: tuple[int, int]
) -> FloatArray:
    """Return an (H, W) map, NaN outside `region_px` = (x0, y0, x1, y1), `pred_m` inside it.

    `pred_m` must already have the region's size (y1 - y0, x1 - x0); a region that passes the
    image's border is clipped to it.
    """
    x0, y0, x1, y1 = region_px
    if pred_m.shape != (y1 - y0, x1 - x0):
        raise ValueError(f"prediction {pred_m.shape} does not fit the region {region_px}")
    out = np.full(size, np.nan, np.float64)
    _paste(out, pred_m, x0, y0)
    return out


def zone_region_mask(
    zone_mask: npt.ArrayLike,
    model_size: tuple[int, int],
    region_px: tuple[int, int, int, int],
    size: tuple[int, int],
) -> BoolArray:
    """Return the (H, W) pixels of the ground-truth image that belong to the masked zones.

    As the SelfToF code builds `tof_mask`: the (R, C) zones upsampled by nearest sampling to the
    model input (h, w) = `model_size`, then again to the region of the ground truth; False
    outside `region_px` = (x0, y0, x1, y1).
    """
    m = np.asarray(zone_mask, bool)
    h, w = model_size
    at_model = m[nearest_index(h, m.shape[0])[:, None], nearest_index(w, m.shape[1])[None, :]]
    x0, y0, x1, y1 = region_px
    inside = at_model[nearest_index(y1 - y0, h)[:, None], nearest_index(x1 - x0, w)[None, :]]
    out = np.zeros(size, bool)
    _paste(out, inside, x0, y0)
    return out


def crop_mask(
    size: tuple[int, int], protocol: PaperProtocol, offset_px: tuple[int, int] = (0, 0)
) -> BoolArray:
    """Return the (H, W) pixels the protocol's crop keeps (all without a crop).

    `offset_px` = (y, x) is where the ground-truth image starts in the source image (NYU: 16 px
    off each side, so the Eigen crop's rows 44:471 are rows 28:455 of the 448-row image).
    """
    out = np.zeros(size, bool)
    if protocol.crop_px is None:
        out[:] = True
        return out
    y0, y1, x0, x1 = protocol.crop_px
    oy, ox = offset_px
    out[max(0, y0 - oy) : max(0, y1 - oy), max(0, x0 - ox) : max(0, x1 - ox)] = True
    return out


def fixed_drop_masks(
    frames: int, rate: float, grid: tuple[int, int], seed: int = SELFTOF_DROP_SEED
) -> BoolArray:
    """Return (frames, R, C) zone keep masks, the SelfToF test masks at `rate`.

    `generate_fixed_mask.py`: `np.random.seed(seed)`, then per frame in order `rand(R * C) >
    rate`, drawn again while no zone is kept; the flat mask is the zones in row-major order.
    Rate 0 keeps every zone (the authors load no mask then).
    """
    if not 0.0 <= rate < 1.0:
        raise ValueError(f"drop rate must be in [0, 1), got {rate}")
    rows, cols = grid
    if rate == 0.0:
        return np.ones((frames, rows, cols), bool)
    rng = np.random.RandomState(seed)  # the legacy generator the authors seed
    out = np.empty((frames, rows * cols), bool)
    for i in range(frames):
        while True:
            keep = rng.rand(rows * cols) > rate
            if keep.any():
                break
        out[i] = keep
    return out.reshape(frames, rows, cols)


def paper_metrics(
    pred_m: FloatArray,
    gt_m: FloatArray,
    scale_aware: bool,
    protocol: PaperProtocol,
    mask: BoolArray,
) -> dict[str, float] | None:
    """Score one prediction, already at the ground truth's size, over `mask` as the paper does.

    The pixels are those of `mask` with min < gt < max and a finite prediction; a
    scale-ambiguous prediction is first multiplied by median(gt) / median(pred) over exactly
    those pixels; then clamped to [min, max] (`depth_metrics`). None when no pixel qualifies.
    """
    scoring = EvalProtocol(min_depth_m=protocol.min_depth_m, max_depth_m=protocol.max_depth_m)
    pred = np.asarray(pred_m, np.float64)
    if not scale_aware:
        factor = median_scale_factor(pred, gt_m, scoring, mask)
        if factor is None:
            return None
        pred = pred * factor
    return depth_metrics(pred, gt_m, scoring, mask)
