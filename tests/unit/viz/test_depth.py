"""The numpy helpers behind the viewer: grid mapping, back-projection, colours, zone boxes."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from selftof.data.layout import ZoneRegion
from selftof.errors import UsageError
from selftof.types import Intrinsics
from selftof.viz.depth import (
    abs_rel_map,
    backproject,
    colorize,
    nearest_indices,
    point_colors,
    point_stride,
    region_boxes,
    resample_depth,
    zone_points,
)

K = Intrinsics(10.0, 10.0, 3.5, 2.5, 8, 6)


def test_nearest_indices_identity_and_crop() -> None:
    rows, cols = nearest_indices(K, K)
    assert rows.tolist() == list(range(6))
    assert cols.tolist() == list(range(8))
    crop = K.crop(2, 1, 4, 3)
    rows, cols = nearest_indices(K, crop)
    assert cols.tolist() == [2, 3, 4, 5]
    assert rows.tolist() == [1, 2, 3]
    # The other way round: the crop seen from the full image, -1 outside it.
    rows, cols = nearest_indices(crop, K)
    assert cols.tolist() == [-1, -1, 0, 1, 2, 3, -1, -1]
    assert rows.tolist() == [-1, 0, 1, 2, -1, -1]


def test_nearest_indices_resize_by_two() -> None:
    half = K.resize(4, 3)
    rows, cols = nearest_indices(half, K)
    # Pixel-corner resize: full-resolution column j falls in half-resolution column j // 2.
    assert cols.tolist() == [0, 0, 1, 1, 2, 2, 3, 3]
    assert rows.tolist() == [0, 0, 1, 1, 2, 2]


def test_resample_depth_places_a_crop_and_zeroes_the_rest() -> None:
    crop = K.crop(2, 1, 4, 3)
    depth = np.arange(12, dtype=np.float32).reshape(3, 4) + 1.0
    full = resample_depth(depth, crop, K)
    assert full.shape == (6, 8)
    np.testing.assert_array_equal(full[1:4, 2:6], depth)
    assert full.sum() == depth.sum()
    with pytest.raises(UsageError):
        resample_depth(depth, K, crop)


def test_backproject_golden_points() -> None:
    depth = np.zeros((6, 8), np.float32)
    depth[2, 3] = 2.0  # one pixel left of and half a pixel above the principal point
    depth[0, 0] = np.nan
    depth[5, 7] = 4.0
    points, rows, cols = backproject(depth, K)
    assert rows.tolist() == [2, 5] and cols.tolist() == [3, 7]
    np.testing.assert_allclose(points[0], [(3 - 3.5) / 10 * 2, (2 - 2.5) / 10 * 2, 2.0], rtol=1e-6)
    np.testing.assert_allclose(points[1], [(7 - 3.5) / 10 * 4, (5 - 2.5) / 10 * 4, 4.0], rtol=1e-6)
    strided, rows, cols = backproject(np.ones((6, 8), np.float32), K, stride=2)
    assert strided.shape == (12, 3)
    assert set(rows.tolist()) == {0, 2, 4} and set(cols.tolist()) == {0, 2, 4, 6}


def test_point_stride_keeps_under_the_budget() -> None:
    assert point_stride(120, 160, 60_000) == 1
    stride = point_stride(480, 640, 60_000)
    assert stride == 3
    assert math.ceil(480 / stride) * math.ceil(640 / stride) <= 60_000
    assert math.ceil(480 / (stride - 1)) * math.ceil(640 / (stride - 1)) > 60_000


def test_point_colors_sample_the_image_and_grey_outside() -> None:
    image = np.zeros((6, 8, 3), np.uint8)
    image[..., 0] = np.arange(8)[None, :] * 10
    image[..., 1] = np.arange(6)[:, None] * 20
    rows = np.array([1, 4], np.int64)
    cols = np.array([2, 7], np.int64)
    np.testing.assert_array_equal(point_colors(rows, cols, K, image, K), [[20, 20, 0], [70, 80, 0]])
    # A depth grid wider than the image: its outer columns see nothing of the camera.
    wide = Intrinsics(10.0, 10.0, 5.5, 2.5, 12, 6)
    out = point_colors(np.array([0, 0]), np.array([0, 5]), wide, image, K)
    np.testing.assert_array_equal(out, [[128, 128, 128], [30, 0, 0]])


def test_abs_rel_map_golden() -> None:
    pred = np.array([[2.2, 1.0], [0.0, np.nan]], np.float32)
    gt = np.array([[2.0, 2.0], [1.0, 1.0]], np.float32)
    err = abs_rel_map(pred, gt)
    np.testing.assert_allclose(err[0], [0.1, 0.5], rtol=1e-6)
    assert np.isnan(err[1]).all()


def test_colorize_maps_the_range_ends_and_greys_invalid() -> None:
    ramp = cv2.applyColorMap(np.arange(256, dtype=np.uint8).reshape(-1, 1), cv2.COLORMAP_TURBO)
    rgb = colorize(np.array([0.0, 4.0, 8.0, -1.0, np.nan]), 0.0, 4.0, "turbo")
    assert rgb.shape == (5, 3)
    np.testing.assert_array_equal(rgb[0], ramp[0, 0, ::-1])
    np.testing.assert_array_equal(rgb[1], ramp[255, 0, ::-1])
    np.testing.assert_array_equal(rgb[2], rgb[1])  # clipped above
    np.testing.assert_array_equal(rgb[3], rgb[0])  # clipped below
    np.testing.assert_array_equal(rgb[4], [70, 70, 70])  # as the figures draw missing values
    with pytest.raises(UsageError):
        colorize(np.zeros(2), 0.0, 1.0, "no-such-map")


def test_region_boxes_tile_the_region_row_major() -> None:
    boxes = region_boxes(ZoneRegion(10.0, 20.0, 40.0, 20.0), (2, 4))
    assert boxes.shape == (8, 4)
    np.testing.assert_allclose(boxes[0], [10, 20, 20, 30])
    np.testing.assert_allclose(boxes[3], [40, 20, 50, 30])
    np.testing.assert_allclose(boxes[4], [10, 30, 20, 40])
    np.testing.assert_allclose(boxes[7], [40, 30, 50, 40])


def test_zone_points_lie_on_the_zone_centre_rays() -> None:
    # One zone whose pixel-corner box is centred on the principal point (cx + 0.5, cy + 0.5).
    box = np.array([[K.cx + 0.5 - 1.0, K.cy + 0.5 - 1.0, K.cx + 1.5, K.cy + 1.5]])
    np.testing.assert_allclose(zone_points(np.array([[3.0]], np.float32), box, K), [[0, 0, 3]])
    # A zone 5 px right of it at 2 m: x = 5 / fx * 2.
    shifted = box + np.array([5.0, 0.0, 5.0, 0.0])
    np.testing.assert_allclose(
        zone_points(np.array([[2.0]], np.float32), shifted, K), [[1.0, 0, 2]], atol=1e-6
    )
