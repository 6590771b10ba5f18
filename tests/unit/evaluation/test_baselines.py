"""Classic zone upsampling."""

from __future__ import annotations

import numpy as np
import pytest

from selftof.errors import UsageError
from selftof.evaluation.baselines import BASELINES, BaselineConfig, upsample_zones
from selftof.inference.estimate import BaselineEstimator


def _zones() -> tuple[np.ndarray, np.ndarray]:
    depth = np.array([[1.0, 2.0], [3.0, 4.0]], np.float32)
    return depth, np.ones((2, 2), bool)


def test_nearest_fills_blocks() -> None:
    depth, valid = _zones()
    out = upsample_zones("nearest", depth, valid, np.zeros((4, 6, 3), np.uint8))
    assert out.shape == (4, 6)
    np.testing.assert_array_equal(out[:2, :3], 1.0)
    np.testing.assert_array_equal(out[2:, 3:], 4.0)


def test_nearest_fills_invalid_zones_from_the_nearest_valid_one() -> None:
    depth, valid = _zones()
    valid[0, 1] = False
    depth[0, 1] = 0.0
    out = upsample_zones("nearest", depth, valid, np.zeros((2, 2, 3), np.uint8))
    assert out[0, 1] in (1.0, 4.0)  # both at grid distance 1
    assert out[0, 1] == 1.0  # ties go to the first valid zone in row-major order


def test_bilinear_is_exact_on_a_plane_between_zone_centres() -> None:
    # Zone values of a linear ramp in x: interior pixels must reproduce the ramp.
    cols = 4
    depth = np.tile(np.arange(1.0, cols + 1.0, dtype=np.float32), (4, 1))
    out = upsample_zones(
        "bilinear", depth, np.ones_like(depth, bool), np.zeros((8, 8, 3), np.uint8)
    )
    x = (np.arange(8) + 0.5) * cols / 8 - 0.5 + 1.0
    inner = slice(1, 7)
    np.testing.assert_allclose(out[0, inner], x[inner], rtol=1e-6)


def test_bilinear_ignores_invalid_zones() -> None:
    depth = np.full((2, 2), 2.0, np.float32)
    valid = np.ones((2, 2), bool)
    depth[1, 1] = 99.0
    valid[1, 1] = False
    out = upsample_zones("bilinear", depth, valid, np.zeros((4, 4, 3), np.uint8))
    np.testing.assert_allclose(out, 2.0)


def test_guided_keeps_a_constant_field_constant() -> None:
    depth = np.full((4, 4), 2.5, np.float32)
    rng = np.random.default_rng(0)
    image = rng.integers(0, 255, (32, 32, 3), dtype=np.uint8)
    out = upsample_zones("guided", depth, np.ones((4, 4), bool), image)
    np.testing.assert_allclose(out, 2.5, rtol=1e-4)


@pytest.mark.parametrize("method", BASELINES)
def test_no_valid_zone_gives_nan(method: str) -> None:
    out = upsample_zones(
        method, np.zeros((2, 2)), np.zeros((2, 2), bool), np.zeros((4, 4, 3), np.uint8)
    )
    assert np.isnan(out).all()


def test_unknown_method() -> None:
    with pytest.raises(UsageError, match="unknown baseline"):
        upsample_zones(
            "cubic", np.ones((2, 2)), np.ones((2, 2), bool), np.zeros((4, 4, 3), np.uint8)
        )
    with pytest.raises(UsageError, match="unknown baseline"):
        BaselineEstimator("cubic")


def test_the_guided_filter_uses_the_published_units_and_radius() -> None:
    import cv2

    rng = np.random.default_rng(4)
    depth = rng.uniform(1.0, 4.0, (8, 8)).astype(np.float32)
    valid = np.ones((8, 8), bool)
    image = rng.integers(0, 256, (128, 128, 3), dtype=np.uint8)
    cfg = BaselineConfig()
    assert cfg.radius_for(128) == 5 and cfg.radius_for(256) == 10 and cfg.guided_eps == 1.0
    near = upsample_zones("nearest", depth, valid, image)
    guide = image.astype(np.float32) / 255.0
    expected = 1.0 / cv2.ximgproc.guidedFilter(guide, (1.0 / near).astype(np.float32), 5, 1.0)
    np.testing.assert_allclose(
        upsample_zones("guided", depth, valid, image, cfg), expected, rtol=1e-5
    )
    # With the guide in [0, 1], eps 1 regularises strongly: close to a box filter of the zones;
    # the same eps on a 0-255 guide (the former setting) follows an image that has the zones'
    # edges far more.
    grey = (near - 1.0) / 3.0 * 200.0
    # Channels with their own noise (a grey guide's colour covariance is singular).
    photo = np.clip(grey[..., None] + rng.normal(0, 8, (*near.shape, 3)), 0, 255).astype(np.uint8)
    # (a filter with a = 0 everywhere returns the box mean of the box mean)
    inverse = (1.0 / near).astype(np.float32)
    for _ in range(2):
        inverse = cv2.blur(inverse, (11, 11), borderType=cv2.BORDER_REFLECT)
    box = 1.0 / inverse
    published = upsample_zones("guided", depth, valid, photo, cfg)
    loose = upsample_zones("guided", depth, valid, photo, BaselineConfig(guided_eps=1 / 255**2))
    assert np.abs(published - box).mean() < 0.2 * np.abs(loose - box).mean()
