"""Shared records."""

from __future__ import annotations

import numpy as np

from selftof.types import Intrinsics


def test_crop_then_resize_moves_the_principal_point() -> None:
    k = Intrinsics(fx=500.0, fy=500.0, cx=320.0, cy=240.0, width=640, height=480)
    cropped = k.crop(80.0, 0.0, 480, 480)
    assert (cropped.cx, cropped.cy, cropped.width) == (240.0, 240.0, 480)
    small = cropped.resize(240, 240)
    assert small.fx == 250.0
    # Pixel-corner convention: the image centre stays the image centre.
    assert small.cx == (240.0 + 0.5) * 0.5 - 0.5


def test_K_is_the_camera_matrix() -> None:
    k = Intrinsics(fx=1.0, fy=2.0, cx=3.0, cy=4.0, width=8, height=8)
    np.testing.assert_array_equal(k.K, [[1, 0, 3], [0, 2, 4], [0, 0, 1]])
