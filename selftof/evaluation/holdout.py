"""Zone hold-out: an accuracy signal from the ToF itself, for logs without ground truth.

Hide a seeded share of a frame's valid zones from a method, let it predict dense depth from the
rest, and compare its depth over each hidden zone with the sensor's reading of that zone. The
predicted zone value is the statistic the depth-consistency loss compares with a reading
(`selftof.geometry.tof_histogram.predicted_zone_stats`: the mean over the zone's dominant
histogram peak), so the comparison is like for like: what the sensor would have read had the
scene been the predicted one. Errors per hidden zone, in metres and relative to the reading
(abs_rel), averaged over all hidden zones of all frames.

The same seed hides the same zones of the same frames for every method, so the numbers compare
across methods and checkpoints. A frame with fewer than MIN_VALID_ZONES valid zones hides none
(a method needs zones left to take its scale from).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
import torch

from selftof.errors import UsageError
from selftof.geometry.tof_histogram import (
    DELTAR_BIN_M,
    DELTAR_MAX_RANGE_M,
    DELTAR_MIN_COUNT,
    predicted_zone_stats,
)

__all__ = [
    "DEFAULT_HOLDOUT_SHARE",
    "MIN_VALID_ZONES",
    "HoldoutConfig",
    "HoldoutRow",
    "HoldoutScore",
    "format_holdout_table",
    "hidden_zones",
    "holdout_errors",
]

DEFAULT_HOLDOUT_SHARE = 0.25
"""Share of each frame's valid zones hidden (rounded, at least one)."""
MIN_VALID_ZONES = 4
"""Frames with fewer valid zones hide none."""
_SEED_MIX = 0x5EED_0F_20
"""Keeps hold-out masks apart from the drop masks of the same (seed, row) (sparsity study)."""


@dataclass(frozen=True)
class HoldoutConfig:
    """Which zones to hide and how a prediction is read as a zone."""

    share: float = DEFAULT_HOLDOUT_SHARE
    seed: int = 0
    bin_m: float = DELTAR_BIN_M
    """Histogram bin width of the zone statistic (the depth-consistency loss's, DELTAR's)."""
    max_range_m: float = DELTAR_MAX_RANGE_M
    min_count: float = DELTAR_MIN_COUNT

    def __post_init__(self) -> None:
        """Reject shares that hide nothing or everything."""
        if not 0.0 < self.share < 1.0:
            raise UsageError(f"zone hold-out share must be in (0, 1), got {self.share}")
        if self.seed < 0:
            raise UsageError(f"zone hold-out seed must be >= 0, got {self.seed}")


def hidden_zones(
    valid: npt.ArrayLike, rows: npt.ArrayLike, share: float, seed: int
) -> npt.NDArray[np.bool_]:
    """Return (N, R, C) the zones to hide of frames (N, R, C) `valid` with dataset `rows` (N,).

    Per frame, round(share x valid zones) of its valid zones (at least one, never all), drawn
    from a generator seeded by (seed, row) alone: the same frame always hides the same zones.
    """
    valid_arr = np.asarray(valid, bool)
    row_arr = np.asarray(rows, np.int64).reshape(-1)
    if valid_arr.ndim != 3 or len(row_arr) != len(valid_arr):
        raise UsageError(f"hidden_zones: need (N, R, C) validity and N rows, got {valid_arr.shape}")
    hidden = np.zeros_like(valid_arr)
    for i, row in enumerate(row_arr):
        flat = np.flatnonzero(valid_arr[i])
        if len(flat) < MIN_VALID_ZONES:
            continue
        count = min(max(1, round(share * len(flat))), len(flat) - 1)
        rng = np.random.default_rng([_SEED_MIX, seed, int(row)])
        hidden[i].reshape(-1)[rng.choice(flat, size=count, replace=False)] = True
    return hidden


def holdout_errors(
    depth_m: npt.ArrayLike,
    tof_depth_m: npt.ArrayLike,
    hidden: npt.ArrayLike,
    cfg: HoldoutConfig,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Return (absolute error m, reading m) of every hidden zone a prediction covers.

    `depth_m` (N, H, W) the predictions made without the hidden zones (NaN or 0: no depth),
    `tof_depth_m` (N, R, C) the sensor's readings, `hidden` (N, R, C). A hidden zone where the
    prediction has no pixel in range counts as missing (left out; `HoldoutScore` counts it).
    """
    depth = torch.as_tensor(np.asarray(depth_m, np.float32))
    reading = np.asarray(tof_depth_m, np.float64)
    mask = np.asarray(hidden, bool)
    if depth.dim() != 3 or reading.shape != mask.shape or reading.shape[0] != depth.shape[0]:
        raise UsageError(
            f"holdout_errors: need (N, H, W) depth and (N, R, C) zones, got "
            f"{tuple(depth.shape)} and {reading.shape}"
        )
    grid = (reading.shape[1], reading.shape[2])
    mean, _, count = predicted_zone_stats(
        depth[:, None], grid, "peak", cfg.bin_m, cfg.max_range_m, cfg.min_count
    )
    covered = mask & (count.numpy() > 0) & np.isfinite(reading) & (reading > 0)
    predicted = mean.double().numpy()
    return np.abs(predicted[covered] - reading[covered]), reading[covered]


@dataclass
class HoldoutScore:
    """Running totals of one method's hold-out errors."""

    abs_err_m: list[float] = field(default_factory=list)
    rel_err: list[float] = field(default_factory=list)
    hidden: int = 0
    """Zones hidden (covered or not)."""
    frames: int = 0
    """Frames that hid at least one zone."""

    def add(
        self,
        depth_m: npt.ArrayLike,
        tof_depth_m: npt.ArrayLike,
        hidden: npt.ArrayLike,
        cfg: HoldoutConfig,
    ) -> None:
        """Score a batch of predictions (see `holdout_errors`)."""
        mask = np.asarray(hidden, bool)
        err, reading = holdout_errors(depth_m, tof_depth_m, mask, cfg)
        self.abs_err_m.extend(err.tolist())
        self.rel_err.extend((err / reading).tolist())
        self.hidden += int(mask.sum())
        self.frames += int(mask.reshape(len(mask), -1).any(axis=1).sum())

    def summary(self) -> dict[str, float] | None:
        """Return {"abs_rel", "mae_m", "rmse_m", "zones", "missing", "frames"}; None if no zone
        was scored."""
        if not self.abs_err_m:
            return None
        err = np.asarray(self.abs_err_m)
        return {
            "abs_rel": float(np.mean(self.rel_err)),
            "mae_m": float(np.mean(err)),
            "rmse_m": float(np.sqrt(np.mean(err**2))),
            "zones": float(len(err)),
            "missing": float(self.hidden - len(err)),
            "frames": float(self.frames),
        }


@dataclass(frozen=True)
class HoldoutRow:
    """One method's zone hold-out result."""

    method: str
    label: str
    metrics: dict[str, float] | None

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-ready dict."""
        return {"method": self.method, "label": self.label, **(self.metrics or {})}


def format_holdout_table(rows: Sequence[HoldoutRow], cfg: HoldoutConfig) -> str:
    """Return the rows as a text table with a title saying what was hidden."""
    title = (
        f"zone hold-out (no ground truth needed): {cfg.share:.0%} of each frame's valid zones "
        f"hidden (seed {cfg.seed}), each compared with the prediction's dominant-peak mean there"
    )
    truth = any(r.metrics and "true_abs_rel" in r.metrics for r in rows)
    if truth:
        title += "; true_abs_rel: the same predictions against ground truth on those zones"
    width = max([len("method"), *(len(r.label) for r in rows)])
    head = f"{'method':<{width}}  {'abs_rel':>8}  {'mae_m':>7}  {'rmse_m':>7}  {'zones':>6}  "
    head += f"{'frames':>6}" + (f"  {'true_abs_rel':>12}" if truth else "")
    lines = [title, head]
    for row in rows:
        m = row.metrics
        if m is None:
            lines.append(f"{row.label:<{width}}  {'-':>8}  {'-':>7}  {'-':>7}  {0:>6}  {0:>6}")
            continue
        line = (
            f"{row.label:<{width}}  {m['abs_rel']:>8.4f}  {m['mae_m']:>7.3f}  {m['rmse_m']:>7.3f}  "
            f"{int(m['zones']):>6}  {int(m['frames']):>6}"
        )
        if truth:
            value = m.get("true_abs_rel")
            line += f"  {value:>12.4f}" if value is not None else f"  {'-':>12}"
        lines.append(line)
    return "\n".join(lines)
