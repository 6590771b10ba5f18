"""Seeded zone drops: one mask per (seed, frame, rate), nested over rates, never all zones."""

from __future__ import annotations

import numpy as np
import pytest

from selftof.errors import UsageError
from selftof.evaluation.sparsity import drop_keep_mask, zone_pixels


def test_the_mask_is_a_function_of_seed_frame_and_rate() -> None:
    valid = np.ones((8, 8), bool)
    a = drop_keep_mask(valid, 0.4, seed=3, frame_index=10)
    np.testing.assert_array_equal(a, drop_keep_mask(valid, 0.4, seed=3, frame_index=10))
    assert not np.array_equal(a, drop_keep_mask(valid, 0.4, seed=3, frame_index=11))
    assert not np.array_equal(a, drop_keep_mask(valid, 0.4, seed=4, frame_index=10))


def test_masks_nest_over_rates_and_drop_about_the_rate() -> None:
    valid = np.ones((8, 8), bool)
    dropped = {0.2: 0, 0.4: 0}
    for frame in range(200):
        light = drop_keep_mask(valid, 0.2, 0, frame)
        heavy = drop_keep_mask(valid, 0.4, 0, frame)
        assert (heavy <= light).all()  # what 0.2 drops, 0.4 drops too
        dropped[0.2] += int((~light).sum())
        dropped[0.4] += int((~heavy).sum())
    assert dropped[0.2] / (200 * 64) == pytest.approx(0.2, abs=0.02)
    assert dropped[0.4] / (200 * 64) == pytest.approx(0.4, abs=0.02)
    assert drop_keep_mask(valid, 0.0, 0, 0).all()


def test_never_every_valid_zone_and_invalid_zones_stay() -> None:
    valid = np.zeros((8, 8), bool)
    valid[2, 5] = valid[6, 1] = True
    for frame in range(50):
        keep = drop_keep_mask(valid, 0.99, 1, frame)
        assert (keep & valid).sum() >= 1
        assert keep[~valid].all()
    assert drop_keep_mask(np.zeros((8, 8), bool), 0.5, 0, 0).all()


def test_bad_rates_are_refused() -> None:
    for rate in (-0.1, 1.0):
        with pytest.raises(UsageError, match="drop rate"):
            drop_keep_mask(np.ones((2, 2), bool), rate, 0, 0)
    with pytest.raises(UsageError, match="non-negative"):
        drop_keep_mask(np.ones((2, 2), bool), 0.5, -1, 0)


def test_zone_pixels_fills_blocks() -> None:
    mask = np.array([[True, False], [False, True]])
    px = zone_pixels(mask, 4, 6)
    assert px.shape == (4, 6)
    assert px[:2, :3].all() and px[2:, 3:].all()
    assert not px[:2, 3:].any() and not px[2:, :3].any()
