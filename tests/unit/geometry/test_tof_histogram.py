"""DELTAR's per-zone histogram peak, with golden values worked out by hand."""

from __future__ import annotations

import math

import pytest
import torch

from selftof.geometry.tof_histogram import zone_peak_stats


def _zone(values: list[float], side: int) -> torch.Tensor:
    """Return a (1, 1, side, side) depth map holding `values` then zeros."""
    flat = torch.zeros(side * side, dtype=torch.float64)
    flat[: len(values)] = torch.tensor(values, dtype=torch.float64)
    return flat.reshape(1, 1, side, side)


def test_single_peak_golden_mean_and_sigma() -> None:
    # 6 pixels in bin 25 (centre 1.02 m), 4 in bin 26 (centre 1.06 m); min_count 1 leaves 5 and 3.
    depth = _zone([1.01] * 6 + [1.05] * 4, side=4)
    stats = zone_peak_stats(depth, (1, 1), min_count=1.0)
    mean = (5 * 1.02 + 3 * 1.06) / 8
    sigma = math.sqrt((5 * (1.02 - mean) ** 2 + 3 * (1.06 - mean) ** 2) / 8)
    assert stats.valid.tolist() == [[[True]]]
    assert stats.mean_m.item() == pytest.approx(mean, abs=1e-12)
    assert stats.sigma_m.item() == pytest.approx(sigma, abs=1e-12)
    assert stats.n_peaks.item() == 1
    assert stats.in_peak.sum().item() == 10


def test_largest_run_wins_and_other_pixels_leave_the_mask() -> None:
    # Run A: bin 10 with 3 px (2 after subtraction). Run B: bins 50-51 with 2 + 3 px (1 + 2).
    depth = _zone([0.41] * 3 + [2.01] * 2 + [2.05] * 3, side=3)
    stats = zone_peak_stats(depth, (1, 1), min_count=1.0)
    mean = (1 * 2.02 + 2 * 2.06) / 3
    assert stats.mean_m.item() == pytest.approx(mean, abs=1e-12)
    assert stats.n_peaks.item() == 2
    mask = stats.in_peak.flatten().tolist()
    assert mask == [False] * 3 + [True] * 5 + [False]


def test_tie_keeps_the_nearer_run() -> None:
    depth = _zone([0.5] * 3 + [3.0] * 3, side=3)
    stats = zone_peak_stats(depth, (1, 1), min_count=1.0)
    assert stats.mean_m.item() == pytest.approx(0.50, abs=1e-12)  # bin 12, centre 0.50


def test_counts_at_or_below_min_count_leave_no_target() -> None:
    depth = _zone([1.0] * 20, side=5)
    stats = zone_peak_stats(depth, (1, 1), min_count=20.0)
    assert not stats.valid.item()
    assert stats.mean_m.item() == 0.0 and stats.sigma_m.item() == 0.0
    assert not stats.in_peak.any()
    assert stats.n_peaks.item() == 0


def test_first_bin_zero_nan_and_beyond_range_do_not_count() -> None:
    # Values in the first bin, NaN, inf, exactly 4 m and beyond: none counts.
    depth = _zone([0.01] * 5 + [math.nan, math.inf, 4.0, 4.5, 9.0], side=4)
    stats = zone_peak_stats(depth, (1, 1), min_count=0.0)
    assert not stats.valid.item()
    assert not stats.in_peak.any()


def test_zones_are_row_major_blocks() -> None:
    # 2x3 zones of 2x2 px, zone (r, c) at depth 1 + r + 0.5 c (each a bin centre).
    depth = torch.zeros(1, 1, 4, 6)
    for r in range(2):
        for c in range(3):
            depth[0, 0, 2 * r : 2 * r + 2, 2 * c : 2 * c + 2] = 1.02 + r + 0.48 * c
    stats = zone_peak_stats(depth, (2, 3), min_count=0.0)
    expected = torch.tensor([[1.02 + r + 0.48 * c for c in range(3)] for r in range(2)])
    torch.testing.assert_close(stats.mean_m[0], expected, atol=1e-5, rtol=0)
    assert stats.sigma_m.abs().max().item() < 1e-3
    assert stats.in_peak.all()


def test_float32_batch_matches_per_sample_and_deltar_defaults() -> None:
    generator = torch.Generator().manual_seed(0)
    depth = torch.rand(3, 1, 16, 16, generator=generator) * 5.0
    depth[1, 0, :8, :8] = 0.0
    batch = zone_peak_stats(depth, (2, 2), min_count=3.0)
    for b in range(3):
        single = zone_peak_stats(depth[b : b + 1], (2, 2), min_count=3.0)
        torch.testing.assert_close(batch.mean_m[b : b + 1], single.mean_m)
        assert torch.equal(batch.in_peak[b : b + 1], single.in_peak)
    assert batch.mean_m.dtype == torch.float32
    assert not batch.valid[1, 0, 0]
    # With DELTAR's 20-count threshold none of 64 scattered pixels per zone survives.
    assert not zone_peak_stats(depth, (2, 2)).valid.any()


@pytest.mark.parametrize("shape", [(1, 2, 4, 4), (1, 1, 5, 4)])
def test_bad_shapes_are_refused(shape: tuple[int, ...]) -> None:
    with pytest.raises(ValueError):
        zone_peak_stats(torch.zeros(shape), (2, 2))
