"""The agreed zone tiling in torch."""

from __future__ import annotations

import pytest
import torch

from selftof.geometry import (
    ShapeError,
    upsample_zones,
    zone_blocks,
    zone_mean,
    zone_median,
    zone_size,
)


def test_blocks_are_row_major_from_the_top_left() -> None:
    image = torch.arange(16.0).reshape(1, 1, 4, 4)
    blocks = zone_blocks(image, (2, 2))
    assert blocks.shape == (1, 1, 2, 2, 4)
    assert blocks[0, 0, 0, 0].tolist() == [0.0, 1.0, 4.0, 5.0]
    assert blocks[0, 0, 0, 1].tolist() == [2.0, 3.0, 6.0, 7.0]
    assert blocks[0, 0, 1, 0].tolist() == [8.0, 9.0, 12.0, 13.0]


def test_mean_median_and_upsampling() -> None:
    image = torch.arange(16.0).reshape(1, 1, 4, 4)
    torch.testing.assert_close(
        zone_mean(image, (2, 2))[0, 0], torch.tensor([[2.5, 4.5], [10.5, 12.5]])
    )
    # torch's median of an even count is the lower middle value.
    assert zone_median(image, (2, 2))[0, 0].tolist() == [[1.0, 3.0], [9.0, 11.0]]
    zones = torch.tensor([[[[1.0, 2.0], [3.0, 4.0]]]])
    up = upsample_zones(zones, (4, 6))
    assert up.shape == (1, 1, 4, 6)
    assert up[0, 0, :, 2].tolist() == [1.0, 1.0, 3.0, 3.0]
    assert up[0, 0, 3, 3:].tolist() == [4.0, 4.0, 4.0]
    torch.testing.assert_close(zone_mean(up, (2, 2)), zones)


def test_a_grid_that_does_not_tile_is_refused() -> None:
    assert zone_size(256, 256, (8, 8)) == (32, 32)
    with pytest.raises(ShapeError, match="tile"):
        zone_size(100, 64, (8, 8))
