"""Compression of what a recording stores: RGB as JPEG / PNG, depth as 16-bit PNG."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from selftof.errors import UsageError
from selftof.viz.config import ViewConfig
from selftof.viz.encode import encode_depth_png, encode_rgb


def _decode(data: bytes) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)


def test_depth_png_keeps_millimetres_and_marks_no_depth_zero() -> None:
    depth = np.array([[0.0, 1.0004, 1.0006], [np.nan, -2.0, 65.535]], np.float32)
    data, units_per_m = encode_depth_png(depth)
    assert units_per_m == pytest.approx(1000.0)
    stored = _decode(data)
    assert stored.dtype == np.uint16
    np.testing.assert_array_equal(stored, [[0, 1000, 1001], [0, 0, 65535]])


def test_depth_png_past_65_m_takes_coarser_steps() -> None:
    data, units_per_m = encode_depth_png(np.array([[1.234, 120.0]], np.float32))
    assert units_per_m == pytest.approx(100.0)
    np.testing.assert_array_equal(_decode(data), [[123, 12000]])


def test_rgb_png_is_lossless_jpeg_close_raw_none() -> None:
    gen = np.random.default_rng(0)
    image = np.repeat(np.arange(64, dtype=np.uint8)[None, :, None] * 4, 48, axis=0)
    image = np.concatenate([image, image[..., :1] // 2, gen.integers(0, 9, image.shape)], -1)
    image = image.astype(np.uint8)
    png, media = encode_rgb(image, "png", 90) or (b"", "")
    assert media == "image/png"
    np.testing.assert_array_equal(_decode(png)[..., ::-1], image)
    jpeg, media = encode_rgb(image, "jpeg", 95) or (b"", "")
    assert media == "image/jpeg"
    assert np.abs(_decode(jpeg)[..., ::-1].astype(int) - image).mean() < 3
    assert encode_rgb(image, "raw", 90) is None


@pytest.mark.parametrize(
    ("field", "value"),
    [("image_format", "gif"), ("jpeg_quality", 0), ("jpeg_quality", 101), ("depth_format", "exr")],
)
def test_view_config_refuses_unknown_formats(field: str, value: object) -> None:
    with pytest.raises(UsageError, match=field):
        ViewConfig(**{field: value})  # type: ignore[arg-type]
