"""Nearest-stamp pairing and offset statistics."""

from __future__ import annotations

import numpy as np

from selftof.data.sync import median_period_ns, nearest, offset_stats, pair_nearest, time_base


def test_pairs_within_tolerance_only() -> None:
    camera = np.array([0, 33, 66, 100, 133, 500], np.int64)
    tof = np.array([-4, 62, 129], np.int64)
    pairs = pair_nearest(camera, tof, tolerance_ns=33)
    np.testing.assert_array_equal(pairs, [0, 1, 1, 2, 2, -1])
    np.testing.assert_array_equal(pair_nearest(camera, tof[:0], 33), [-1] * 6)


def test_nearest_breaks_ties_to_the_earlier_stamp() -> None:
    index, offset = nearest(np.array([5, 15], np.int64), np.array([0, 10, 20], np.int64))
    np.testing.assert_array_equal(index, [0, 1])
    np.testing.assert_array_equal(offset, [-5, -5])


def test_offset_stats_median_and_worst() -> None:
    camera = np.arange(10, dtype=np.int64) * 100
    tof = camera + np.array([3, 3, 3, -40, 3, 3, 3, 3, 3, 3])
    stats = offset_stats(camera, tof, tolerance_ns=20)
    assert stats is not None
    assert (stats.median_ns, stats.worst_ns, stats.within, stats.frames) == (3, -40, 9, 10)
    assert offset_stats(camera[:0], tof, 20) is None


def test_median_period() -> None:
    assert median_period_ns(np.array([0, 66, 133, 200, 400], np.int64)) == 67
    assert median_period_ns(np.array([5], np.int64)) == 0


def test_one_time_base_header_stamps_or_log_time() -> None:
    camera = [1000, 2000, 3000]
    tof, tof_log = [900, 1900, 2900], [5000, 5400, 6200]
    stamped = time_base(camera, tof, tof_log, None)
    assert (stamped.use_log_time, stamped.tolerance_ns) == (False, 500)
    assert stamped.time_ns(7, 9) == 7
    for unstamped in (
        time_base([1000, 0, 3000], tof, tof_log, None),
        time_base(camera, [0], [5000], None),
    ):
        assert unstamped.use_log_time and unstamped.time_ns(7, 9) == 9
    assert time_base([1000, 0], tof, tof_log, None).tolerance_ns == 300  # of the log times
    assert time_base(camera, tof, tof_log, 0.02).tolerance_ns == 20_000_000
