"""Zone upsampling in torch against the numpy baselines and OpenCV's guided filter."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from selftof.evaluation.baselines import BaselineConfig, upsample_zones
from selftof.geometry import (
    EMPTY_FRAME_DEPTH,
    ShapeError,
    bilinear_zones,
    box_filter,
    depth_to_disp,
    disp_to_depth,
    fill_invalid_zones,
    guided_filter,
    guided_zones,
)

GUIDED_TOL = 1e-4
"""Agreement promised with cv2.ximgproc.guidedFilter: the filtered inverse depth within this
fraction of the zones' largest inverse depth (both in float32; measured: below 1e-5)."""


def _frame(
    rng: np.random.Generator, grid: tuple[int, int], size: tuple[int, int], p_valid: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    depth = rng.uniform(0.3, 6.0, grid).astype(np.float32)
    valid = rng.random(grid) < p_valid
    valid.flat[int(rng.integers(valid.size))] = True
    image = rng.integers(0, 256, (*size, 3), dtype=np.uint8)
    return depth, valid, image


def _t(zones: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(zones)[None, None]


def _image(image: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(image).permute(2, 0, 1)[None].float() / 255.0


@pytest.mark.parametrize(
    ("grid", "size", "p_valid"),
    [
        ((8, 8), (64, 64), 1.0),
        ((8, 8), (64, 96), 0.6),
        ((4, 4), (128, 64), 0.3),
        ((2, 3), (6, 9), 0.5),
    ],
)
def test_bilinear_equals_the_numpy_baseline(
    grid: tuple[int, int], size: tuple[int, int], p_valid: float
) -> None:
    rng = np.random.default_rng(7)
    for _ in range(3):
        depth, valid, image = _frame(rng, grid, size, p_valid)
        expected = upsample_zones("bilinear", depth, valid, image)
        got = bilinear_zones(_t(depth), _t(valid), size)
        assert got.shape == (1, 1, *size) and got.dtype == torch.float32
        np.testing.assert_allclose(got[0, 0].numpy(), expected, rtol=1e-5)


def test_bilinear_gives_each_pixel_only_valid_zones() -> None:
    depth = torch.tensor([[[[2.0, 99.0], [2.0, 2.0]]]])
    valid = torch.tensor([[[[True, False], [True, True]]]])
    torch.testing.assert_close(bilinear_zones(depth, valid, (4, 4)), torch.full((1, 1, 4, 4), 2.0))


def test_invalid_zones_take_the_nearest_valid_zone_first_in_row_major_order() -> None:
    depth = torch.tensor([[1.0, 0.0], [3.0, 4.0]])[None, None]
    valid = depth > 0
    # Zone (0, 1) is at distance 1 from (0, 0) and (1, 1): the first in row-major order wins.
    assert fill_invalid_zones(depth, valid)[0, 0].tolist() == [[1.0, 1.0], [3.0, 4.0]]
    rng = np.random.default_rng(3)
    d, v, image = _frame(rng, (8, 8), (16, 16), 0.2)
    expected = upsample_zones("nearest", d, v, image)
    got = torch.repeat_interleave(
        torch.repeat_interleave(fill_invalid_zones(_t(d), _t(v)), 2, -1), 2, -2
    )
    np.testing.assert_array_equal(got[0, 0].numpy(), expected)


def test_a_frame_without_valid_zones_gets_the_documented_constant() -> None:
    depth = torch.stack([torch.zeros(1, 2, 2), torch.full((1, 2, 2), 3.0)])  # (2, 1, 2, 2)
    valid = depth > 0
    image = torch.rand(2, 3, 8, 8)
    for out in (bilinear_zones(depth, valid, (8, 8)), guided_zones(depth, valid, image, 2, 1.0)):
        torch.testing.assert_close(out[0], torch.full((1, 8, 8), EMPTY_FRAME_DEPTH))
        torch.testing.assert_close(out[1], torch.full((1, 8, 8), 3.0), rtol=1e-4, atol=0)


@pytest.mark.parametrize(("size", "radius"), [((30, 40), 3), ((9, 7), 5), ((5, 4), 11)])
def test_box_filter_equals_opencv_with_reflected_borders(
    size: tuple[int, int], radius: int
) -> None:
    x = np.random.default_rng(0).random(size).astype(np.float32)
    k = 2 * radius + 1
    expected = cv2.boxFilter(x, cv2.CV_32F, (k, k), normalize=True, borderType=cv2.BORDER_REFLECT)
    got = box_filter(torch.from_numpy(x)[None, None], radius)[0, 0].numpy()
    np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize(
    ("grid", "size", "radius", "p_valid"),
    [((8, 8), (64, 64), 3, 1.0), ((8, 8), (96, 64), 10, 0.7), ((4, 4), (32, 32), 20, 0.5)],
)
def test_guided_zones_equal_the_opencv_baseline(
    grid: tuple[int, int], size: tuple[int, int], radius: int, p_valid: float
) -> None:
    rng = np.random.default_rng(11)
    depth, valid, image = _frame(rng, grid, size, p_valid)
    # A noise guide, and a smoother one with an edge, more like a photo (channels that differ:
    # OpenCV returns NaN for a grey guide, whose colour covariance is singular but for eps).
    rows, cols = np.mgrid[0 : size[0], 0 : size[1]]
    photo = np.stack(
        [255 * cols / size[1], 255 * rows / size[0], np.where(cols > size[1] // 3, 200, 40)], -1
    )
    photo = photo + rng.normal(0, 4, photo.shape)
    guides = (image, np.clip(photo, 0, 255).astype(np.uint8))
    # eps 1 is the published setting; 1e-4 is where OpenCV's float-guide path drifts.
    for guide, eps in ((g, e) for g in guides for e in (1.0, 1e-4)):
        cfg = BaselineConfig(guided_radius_px=radius, guided_eps=eps)
        expected = upsample_zones("guided", depth, valid, guide, cfg)
        got = guided_zones(_t(depth), _t(valid), _image(guide), radius, eps)
        # Compare what is filtered, inverse depth: where the filter undershoots towards zero
        # inverse depth, depth itself magnifies float32 rounding without bound.
        atol = GUIDED_TOL / float(depth[valid].min())
        np.testing.assert_allclose(1.0 / got[0, 0].numpy(), 1.0 / expected, rtol=0, atol=atol)


def test_guided_filter_keeps_a_linear_function_of_the_guide() -> None:
    # With a tiny eps, a source that is an affine function of the guide comes back unchanged.
    guide = torch.rand(2, 3, 16, 16, generator=torch.Generator().manual_seed(0)) * 255.0
    src = 0.01 * guide[:, :1] - 0.02 * guide[:, 2:3] + 3.0
    torch.testing.assert_close(guided_filter(guide, src, 2, 1e-6), src, rtol=1e-3, atol=1e-3)


def test_batched_frames_are_filtered_independently() -> None:
    rng = np.random.default_rng(5)
    frames = [_frame(rng, (4, 4), (16, 16), 0.6) for _ in range(3)]
    depth = torch.stack([torch.from_numpy(f[0])[None] for f in frames])
    valid = torch.stack([torch.from_numpy(f[1])[None] for f in frames])
    image = torch.cat([_image(f[2]) for f in frames])
    together = guided_zones(depth, valid, image, 3, 1.0)
    bilinear = bilinear_zones(depth, valid, (16, 16))
    for i in range(3):
        alone = guided_zones(depth[i : i + 1], valid[i : i + 1], image[i : i + 1], 3, 1.0)
        torch.testing.assert_close(together[i : i + 1], alone)
        torch.testing.assert_close(
            bilinear[i : i + 1], bilinear_zones(depth[i : i + 1], valid[i : i + 1], (16, 16))
        )


def test_float32_under_bf16_autocast() -> None:
    depth = torch.rand(1, 1, 4, 4) + 1.0
    image = torch.rand(1, 3, 16, 16)
    plain = guided_zones(depth, depth > 0, image, 2, 1.0)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        auto = guided_zones(depth, depth > 0, image, 2, 1.0)
        lin = bilinear_zones(depth, depth > 0, (16, 16))
    assert auto.dtype == torch.float32 and lin.dtype == torch.float32
    torch.testing.assert_close(auto, plain)


def test_depth_to_disp_inverts_disp_to_depth_and_clamps() -> None:
    depth = torch.tensor([0.1, 0.5, 2.0, 37.0, 100.0])
    disp = depth_to_disp(depth, 0.1, 100.0)
    torch.testing.assert_close(disp_to_depth(disp, 0.1, 100.0), depth, rtol=1e-6, atol=0)
    assert depth_to_disp(torch.tensor([0.01, 1e4]), 0.1, 100.0).tolist() == [1.0, 0.0]


def test_bad_shapes_are_refused() -> None:
    with pytest.raises(ShapeError, match="tile"):
        bilinear_zones(torch.ones(1, 1, 3, 3), torch.ones(1, 1, 3, 3, dtype=torch.bool), (8, 8))
    with pytest.raises(ShapeError, match="must match"):
        bilinear_zones(torch.ones(1, 1, 2, 2), torch.ones(1, 1, 2, 3, dtype=torch.bool), (8, 8))
    with pytest.raises(ShapeError, match="guide"):
        guided_filter(torch.ones(1, 1, 8, 8), torch.ones(1, 1, 8, 8), 2, 1.0)
    with pytest.raises(ShapeError, match="radius"):
        box_filter(torch.ones(1, 1, 8, 8), 0)
