"""The standard depth metrics, per image, with the SelfToF evaluation protocol.

Protocol (from the paper and its published code): valid ground-truth pixels are
min_depth < g < max_depth (0.01 m and 10 m); scale-ambiguous predictions are first multiplied by
median(g) / median(p) over those pixels; predictions are then clamped to [min_depth, max_depth].
Metrics are computed per image and averaged over images.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from selftof.geometry.errors import ShapeError

__all__ = [
    "METRIC_NAMES",
    "EvalProtocol",
    "depth_metrics",
    "evaluated_pixels",
    "mean_metrics",
    "median_scale_factor",
]

METRIC_NAMES: tuple[str, ...] = (
    "abs_rel",
    "sq_rel",
    "rmse",
    "rmse_log",
    "log10",
    "a1",
    "a2",
    "a3",
)
"""Lower is better for the first five, higher for a1..a3."""


@dataclass(frozen=True)
class EvalProtocol:
    """How predictions are compared with ground truth."""

    min_depth_m: float = 0.01
    """Ground truth at or below this is not evaluated; predictions are clamped up to it."""
    max_depth_m: float = 10.0
    """Ground truth at or above this is not evaluated; predictions are clamped down to it."""
    median_scale: bool = False
    """Rescale each prediction by median(gt) / median(pred) first (for scale-ambiguous methods)."""
    delta: float = 1.25
    """Threshold base of the accuracy metrics a_k = mean(max(g/p, p/g) < delta**k)."""


def evaluated_pixels(
    pred_m: npt.ArrayLike,
    gt_m: npt.ArrayLike,
    protocol: EvalProtocol | None = None,
    mask: npt.ArrayLike | None = None,
) -> npt.NDArray[np.bool_]:
    """Return the (H, W) pixels the protocol evaluates: finite ground truth inside its range,
    a finite prediction, and `mask` (if given)."""
    protocol = protocol or EvalProtocol()
    pred = np.asarray(pred_m)
    gt = np.asarray(gt_m)
    if pred.shape != gt.shape:
        raise ShapeError(f"prediction shape {pred.shape} differs from ground truth {gt.shape}")
    with np.errstate(invalid="ignore"):
        keep = (
            np.isfinite(gt)
            & (gt > protocol.min_depth_m)
            & (gt < protocol.max_depth_m)
            & np.isfinite(pred)
        )
    if mask is not None:
        keep &= np.asarray(mask, dtype=bool)
    return np.asarray(keep, dtype=bool)


def median_scale_factor(
    pred_m: npt.ArrayLike,
    gt_m: npt.ArrayLike,
    protocol: EvalProtocol | None = None,
    mask: npt.ArrayLike | None = None,
) -> float | None:
    """Return median(g) / median(p) over the evaluated pixels, the per-image scale the
    protocol gives scale-ambiguous methods; None when no pixel qualifies or median(p) <= 0."""
    pred = np.asarray(pred_m, dtype=np.float64)
    gt = np.asarray(gt_m, dtype=np.float64)
    keep = evaluated_pixels(pred, gt, protocol, mask)
    if not keep.any():
        return None
    median_p = float(np.median(pred[keep]))
    return float(np.median(gt[keep])) / median_p if median_p > 0 else None


def depth_metrics(
    pred_m: npt.ArrayLike,
    gt_m: npt.ArrayLike,
    protocol: EvalProtocol | None = None,
    mask: npt.ArrayLike | None = None,
) -> dict[str, float] | None:
    """Compute the metrics of one depth map against its ground truth.

    `pred_m`, `gt_m` and `mask` share a shape (H, W). Pixels are evaluated where the ground truth is
    finite and inside the protocol's range, the prediction is finite, and `mask` (if given) is true.
    Returns None when no pixel qualifies.
    """
    protocol = protocol or EvalProtocol()
    pred = np.asarray(pred_m, dtype=np.float64)
    gt = np.asarray(gt_m, dtype=np.float64)
    keep = evaluated_pixels(pred, gt, protocol, mask)
    if not keep.any():
        return None
    g = gt[keep]
    p = pred[keep]
    if protocol.median_scale:
        median_p = float(np.median(p))
        if median_p > 0:
            p = p * (float(np.median(g)) / median_p)
    p = np.clip(p, protocol.min_depth_m, protocol.max_depth_m)
    diff = g - p
    ratio = np.maximum(g / p, p / g)
    return {
        "abs_rel": float(np.mean(np.abs(diff) / g)),
        "sq_rel": float(np.mean(diff**2 / g)),
        "rmse": float(math.sqrt(np.mean(diff**2))),
        "rmse_log": float(math.sqrt(np.mean((np.log(g) - np.log(p)) ** 2))),
        "log10": float(np.mean(np.abs(np.log10(p) - np.log10(g)))),
        "a1": float(np.mean(ratio < protocol.delta)),
        "a2": float(np.mean(ratio < protocol.delta**2)),
        "a3": float(np.mean(ratio < protocol.delta**3)),
    }


def mean_metrics(per_image: Iterable[Mapping[str, float] | None]) -> dict[str, float]:
    """Average per-image metrics (skipping images that had none); adds `count`."""
    rows = [row for row in per_image if row is not None]
    out: dict[str, float] = {"count": float(len(rows))}
    for name in METRIC_NAMES:
        out[name] = float(np.mean([row[name] for row in rows])) if rows else float("nan")
    return out
