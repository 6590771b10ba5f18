"""Pair camera frames with ToF frames while a log streams by, as ingest pairs them on the whole log.

Ingest reads every frame first and then gives each camera frame the ToF frame of nearest stamp
within a tolerance (`selftof.data.sync.pair_nearest`, on the clock and with the tolerance
`selftof.data.sync.time_base` settles). `StreamPairer` gives the same pairs from
one time-ordered pass: it holds a camera frame until no ToF frame still to come could be within
the tolerance of it, then pairs it with the nearest of the ToF frames it has seen (ties to the
earlier stamp, as `pair_nearest` breaks them) and hands it on, in arrival order. Memory stays
constant: only the frames of the last fraction of a second are held.

When no ToF frame still to come can matter rests on two bounds (`StreamSyncConfig`): a message
is logged at most `max_delay_s` after its header stamp, and a ToF stamp is never more than
`reorder_s` older than a ToF stamp logged before it. Recorders and drivers keep both by far
(stamps are taken at read-out and logged within milliseconds, in order); within them the pairs
are exactly ingest's, which tests/unit/data/test_stream.py checks against `pair_nearest`.
"""

from __future__ import annotations

import bisect
from collections import deque
from dataclasses import dataclass
from typing import Generic, TypeVar

from selftof.errors import UsageError

__all__ = ["Pair", "StreamPairer", "StreamSyncConfig"]

C = TypeVar("C")
T = TypeVar("T")

_NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class StreamSyncConfig:
    """How long the streaming pairer waits for ToF frames that may still arrive."""

    max_delay_s: float = 1.0
    """Longest a message is logged after its header stamp (driver and transport latency;
    milliseconds in practice). A camera frame is paired at the latest when the log time has
    passed its stamp by this plus the tolerance."""
    reorder_s: float = 0.1
    """Most a ToF stamp may be older than one logged before it. A camera frame is paired as soon
    as a ToF frame stamped this much past its tolerance window has arrived."""

    def __post_init__(self) -> None:
        """Reject negative waits."""
        if self.max_delay_s < 0 or self.reorder_s < 0:
            raise UsageError("stream sync: max_delay_s and reorder_s must be >= 0")


@dataclass(frozen=True)
class Pair(Generic[C, T]):
    """A camera frame and the ToF frame paired with it (None when none is within tolerance)."""

    camera: C
    stamp_ns: int
    tof: T | None
    tof_stamp_ns: int = 0
    """The paired ToF frame's stamp; 0 when unpaired."""

    @property
    def offset_ns(self) -> int:
        """Return the ToF stamp minus the camera stamp (0 when unpaired, as ingest stores it)."""
        return self.tof_stamp_ns - self.stamp_ns if self.tof is not None else 0


class StreamPairer(Generic[C, T]):
    """Pair camera frames with the nearest ToF frame within `tolerance_ns`, one message at a time.

    Feed every camera and ToF frame in log-time order (`add_camera`, `add_tof`; `advance` for
    any other message, so that time moves on); each call returns the pairs that became final,
    in camera arrival order. `flush` pairs what is left at the end of the log.
    """

    def __init__(self, tolerance_ns: int, cfg: StreamSyncConfig | None = None) -> None:
        if tolerance_ns < 0:
            raise UsageError(f"sync tolerance must be >= 0, got {tolerance_ns} ns")
        cfg = cfg or StreamSyncConfig()
        self.tolerance_ns = int(tolerance_ns)
        self._max_delay_ns = round(cfg.max_delay_s * _NS_PER_S)
        self._reorder_ns = round(cfg.reorder_s * _NS_PER_S)
        self._cameras: deque[tuple[int, C]] = deque()
        # ToF frames sorted by (stamp, arrival), the order of ingest's stable sort.
        self._tof_keys: list[tuple[int, int]] = []
        self._tof_items: list[T] = []
        self._arrivals = 0
        self._now_ns: int | None = None
        self._latest_tof_ns: int | None = None

    @property
    def pending(self) -> int:
        """Return how many camera frames wait for their pair."""
        return len(self._cameras)

    def add_camera(self, stamp_ns: int, log_time_ns: int, item: C) -> list[Pair[C, T]]:
        """Take a camera frame; return the pairs now final."""
        self._cameras.append((int(stamp_ns), item))
        return self.advance(log_time_ns)

    def add_tof(self, stamp_ns: int, log_time_ns: int, item: T) -> list[Pair[C, T]]:
        """Take a ToF frame; return the pairs now final."""
        key = (int(stamp_ns), self._arrivals)
        self._arrivals += 1
        at = bisect.bisect_right(self._tof_keys, key)
        self._tof_keys.insert(at, key)
        self._tof_items.insert(at, item)
        if self._latest_tof_ns is None or key[0] > self._latest_tof_ns:
            self._latest_tof_ns = key[0]
        return self.advance(log_time_ns)

    def advance(self, log_time_ns: int) -> list[Pair[C, T]]:
        """Note that the log has reached `log_time_ns`; return the pairs now final."""
        if self._now_ns is None or log_time_ns > self._now_ns:
            self._now_ns = int(log_time_ns)
        out = self._release(final=False)
        self._prune()
        return out

    def flush(self) -> list[Pair[C, T]]:
        """Pair every waiting camera frame with what has been seen (the log has ended)."""
        return self._release(final=True)

    def release_oldest(self) -> list[Pair[C, T]]:
        """Pair the oldest waiting camera frame now (to bound memory when a log breaks the
        timing bounds), with any after it that are final."""
        if not self._cameras:
            return []
        out = [self._pair(*self._cameras.popleft())]
        out.extend(self._release(final=False))
        return out

    def _horizon_ns(self) -> int | None:
        """Return a time before which no ToF stamp can still arrive."""
        bounds = []
        if self._now_ns is not None:
            bounds.append(self._now_ns - self._max_delay_ns)
        if self._latest_tof_ns is not None:
            bounds.append(self._latest_tof_ns - self._reorder_ns)
        return max(bounds) if bounds else None

    def _release(self, final: bool) -> list[Pair[C, T]]:
        out: list[Pair[C, T]] = []
        horizon = self._horizon_ns()
        while self._cameras:
            stamp, item = self._cameras[0]
            if not final and (horizon is None or horizon <= stamp + self.tolerance_ns):
                break
            self._cameras.popleft()
            out.append(self._pair(stamp, item))
        return out

    def _pair(self, stamp_ns: int, item: C) -> Pair[C, T]:
        """Pair one camera frame as `pair_nearest` does: nearest stamp, ties to the earlier."""
        n = len(self._tof_keys)
        if n == 0:
            return Pair(item, stamp_ns, None)
        first_at_or_after = bisect.bisect_left(self._tof_keys, (stamp_ns, -1))
        right = min(first_at_or_after, n - 1)
        left = min(max(first_at_or_after - 1, 0), n - 1)
        d_left = self._tof_keys[left][0] - stamp_ns
        d_right = self._tof_keys[right][0] - stamp_ns
        index = right if abs(d_right) < abs(d_left) else left
        offset = d_right if index == right else d_left
        if abs(offset) > self.tolerance_ns:
            return Pair(item, stamp_ns, None)
        return Pair(item, stamp_ns, self._tof_items[index], self._tof_keys[index][0])

    def _prune(self) -> None:
        """Drop ToF frames too old to be within tolerance of any camera frame still to pair.

        Camera frames still to come are stamped after the log time less the largest delay.
        """
        if self._now_ns is None:
            return
        oldest = self._now_ns - self._max_delay_ns
        if self._cameras:
            oldest = min(oldest, min(stamp for stamp, _ in self._cameras))
        floor = oldest - self.tolerance_ns
        # Keep one frame before the floor: it is no pair, but it is the left neighbour that
        # `pair_nearest` compares with, and keeping it costs nothing.
        drop = bisect.bisect_left(self._tof_keys, (floor, -1)) - 1
        if drop > 0:
            del self._tof_keys[:drop]
            del self._tof_items[:drop]
