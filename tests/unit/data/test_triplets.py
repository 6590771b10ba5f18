"""Triplet selection, the motion filter and the time split."""

from __future__ import annotations

import numpy as np
import pytest

from selftof.data.triplets import motion, select_triplets, split_by_time

NS = 1_000_000_000


def test_targets_every_stride_with_sources_at_the_offset() -> None:
    stamps = (np.arange(40) * NS / 30).astype(np.int64)  # 30 Hz
    triplets, missing = select_triplets(stamps, stride=5, offset_s=1 / 3, offset_tolerance=0.25)
    np.testing.assert_array_equal(triplets[:, 1], [10, 15, 20, 25, 30])
    np.testing.assert_array_equal(triplets[:, 0], triplets[:, 1] - 10)
    # Target 30's later source would be frame 40; the last frame, 39, is near enough.
    np.testing.assert_array_equal(triplets[:, 2], [20, 25, 30, 35, 39])
    assert missing == 3  # targets 0, 5 and 35 lack a source


def test_a_gap_in_the_frames_drops_targets_whose_source_fell_in_it() -> None:
    stamps = (np.arange(40) * NS / 30).astype(np.int64)
    stamps = np.delete(stamps, np.arange(2, 9))  # 7 frames lost
    triplets, _ = select_triplets(stamps, stride=1, offset_s=1 / 3, offset_tolerance=0.1)
    before = stamps[triplets[:, 1]] - stamps[triplets[:, 0]]
    after = stamps[triplets[:, 2]] - stamps[triplets[:, 1]]
    assert np.all(np.abs(before - NS / 3) <= 0.1 * NS / 3)
    assert np.all(np.abs(after - NS / 3) <= 0.1 * NS / 3)


def test_motion_is_the_smaller_mean_absolute_difference() -> None:
    images = np.zeros((3, 4, 4, 3), np.uint8)
    images[0, :2] = 102  # half the pixels 0.4 off: 0.2 on average
    images[2] = 255  # 1.0 from the target
    assert motion(images, np.array([[0, 1, 2]]))[0] == pytest.approx(0.2)
    assert motion(images, np.array([[2, 1, 2]]))[0] == pytest.approx(1.0)


def test_validation_is_the_end_and_shares_no_frame_with_training() -> None:
    stamps = np.arange(100, dtype=np.int64) * 10
    triplets = np.stack([np.arange(0, 90), np.arange(5, 95), np.arange(10, 100)], axis=1)
    kept, codes, dropped = split_by_time(triplets, stamps, 0.1)
    val, train = kept[codes == 1], kept[codes == 0]
    assert len(val) == 9 and dropped > 0 and len(train) + len(val) + dropped == 90
    assert train.max() < val.min()
    kept_all, codes_all, _ = split_by_time(triplets, stamps, 0.0)
    assert len(kept_all) == 90 and not codes_all.any()
