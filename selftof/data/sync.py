"""Pair camera frames with ToF frames by time stamp.

The one sync policy ingest, enhance and inspect follow (`time_base`): frames are paired by their
header stamps, or by log time when any camera or ToF stamp is 0 (a driver that leaves them
unset); within `--sync-tolerance-s`, else half the median ToF period on that clock.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TypeVar

import numpy as np
import numpy.typing as npt

__all__ = [
    "LOG_TIME_WARNING",
    "OffsetStats",
    "TimeBase",
    "median_period_ns",
    "nearest",
    "offset_stats",
    "pair_nearest",
    "sync_tolerance_ns",
    "time_base",
]

LOG_TIME_WARNING = "%s: messages without header stamps; pairing by log time"
"""The warning (with the log's path) of a log paired by log time."""

_NS_PER_S = 1e9

Times = TypeVar("Times", int, npt.NDArray[np.int64])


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


def sync_tolerance_ns(tof_times_ns: npt.ArrayLike, tolerance_s: float | None) -> int:
    """Return the pairing tolerance: `tolerance_s`, else half the median ToF period."""
    if tolerance_s is not None:
        return round(tolerance_s * _NS_PER_S)
    return median_period_ns(np.sort(np.asarray(tof_times_ns, np.int64))) // 2


@dataclass(frozen=True)
class TimeBase:
    """The clock and the tolerance a log's camera frames are paired with ToF frames by."""

    use_log_time: bool
    """Pair by log time (some camera or ToF header stamp is 0), else by header stamps."""
    tolerance_ns: int
    """Largest camera-ToF time difference of a pair."""

    def time_ns(self, stamp_ns: Times, log_time_ns: Times) -> Times:
        """Return the time (or times) a message is paired by: its header stamp or log time."""
        return log_time_ns if self.use_log_time else stamp_ns


def time_base(
    camera_stamps_ns: npt.ArrayLike,
    tof_stamps_ns: npt.ArrayLike,
    tof_log_ns: npt.ArrayLike,
    tolerance_s: float | None,
) -> TimeBase:
    """Settle how a log is paired from its camera and ToF header stamps (0: none) and the ToF
    messages' log times: by log time when any stamp is 0, else by the stamps; within
    `tolerance_s`, else half the median ToF period on that clock (`sync_tolerance_ns`)."""
    camera = np.asarray(camera_stamps_ns, np.int64)
    tof = np.asarray(tof_stamps_ns, np.int64)
    use_log_time = bool((camera == 0).any() or (tof == 0).any())
    tof_times = np.asarray(tof_log_ns, np.int64) if use_log_time else tof
    return TimeBase(use_log_time, sync_tolerance_ns(tof_times, tolerance_s))
