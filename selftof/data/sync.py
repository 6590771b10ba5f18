"""Pair camera frames with ToF frames by time stamp."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = ["OffsetStats", "median_period_ns", "nearest", "offset_stats", "pair_nearest"]


def median_period_ns(stamps_ns: npt.NDArray[np.int64]) -> int:
    """Return the median interval between sorted stamps (0 with fewer than two)."""
    if stamps_ns.size < 2:
        return 0
    diffs = np.diff(np.sort(stamps_ns))
    diffs = diffs[diffs > 0]
    return int(np.median(diffs)) if diffs.size else 0


def nearest(
    queries_ns: npt.NDArray[np.int64], stamps_ns: npt.NDArray[np.int64]
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """Return, per query, the index of the nearest of the sorted `stamps_ns` and the signed
    offset `stamps_ns[index] - query`. `stamps_ns` must not be empty."""
    right = np.searchsorted(stamps_ns, queries_ns)
    left = np.clip(right - 1, 0, stamps_ns.size - 1)
    right = np.clip(right, 0, stamps_ns.size - 1)
    d_left = stamps_ns[left] - queries_ns
    d_right = stamps_ns[right] - queries_ns
    take_right = np.abs(d_right) < np.abs(d_left)
    index = np.where(take_right, right, left).astype(np.int64)
    return index, np.where(take_right, d_right, d_left).astype(np.int64)


def pair_nearest(
    camera_ns: npt.NDArray[np.int64], tof_ns: npt.NDArray[np.int64], tolerance_ns: int
) -> npt.NDArray[np.int64]:
    """Return, per camera frame, the index of the nearest ToF frame within `tolerance_ns`, or -1.

    `tof_ns` must be sorted. Pairs may share a ToF frame (a 30 Hz camera with a 15 Hz sensor).
    """
    if tof_ns.size == 0:
        return np.full(camera_ns.shape, -1, np.int64)
    index, offset = nearest(camera_ns, tof_ns)
    return np.where(np.abs(offset) <= tolerance_ns, index, -1).astype(np.int64)


@dataclass(frozen=True)
class OffsetStats:
    """How far each camera frame is from its nearest ToF frame (ToF stamp minus camera)."""

    median_ns: int
    worst_ns: int
    """The offset of largest magnitude, with its sign."""
    within: int
    """Camera frames with a ToF frame within the tolerance."""
    frames: int
    tolerance_ns: int


def offset_stats(
    camera_ns: npt.NDArray[np.int64], tof_ns: npt.NDArray[np.int64], tolerance_ns: int
) -> OffsetStats | None:
    """Return the camera-to-nearest-ToF offsets' median and worst, None without frames."""
    if camera_ns.size == 0 or tof_ns.size == 0:
        return None
    _, offset = nearest(camera_ns, np.sort(tof_ns))
    worst = int(offset[np.argmax(np.abs(offset))])
    within = int(np.count_nonzero(np.abs(offset) <= tolerance_ns))
    return OffsetStats(int(np.median(offset)), worst, within, int(camera_ns.size), tolerance_ns)
