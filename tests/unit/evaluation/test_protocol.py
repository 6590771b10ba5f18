"""Each step of the papers' evaluation protocols against values worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from selftof.evaluation.protocol import (
    NYU_PROTOCOL,
    ZJUL5_PROTOCOL,
    crop_mask,
    fixed_drop_masks,
    paper_metrics,
    place_prediction,
    resize_prediction,
    zone_region_mask,
)
from selftof.geometry.sampling import nearest_index


def test_nearest_index_is_pytorch_nearest() -> None:
    # 256 -> 448: floor(i * 4 / 7), in float32 (i = 7 gives 4.0000002 -> 4).
    assert nearest_index(448, 256)[:9].tolist() == [0, 0, 1, 1, 2, 2, 3, 4, 4]
    # 448 -> 256: floor(i * 1.75).
    assert nearest_index(256, 448)[:5].tolist() == [0, 1, 3, 5, 7]
    assert nearest_index(4, 2).tolist() == [0, 0, 1, 1]  # the exact-double case
    torch = pytest.importorskip("torch")
    for out_size, in_size in [(448, 256), (608, 256), (256, 448), (256, 608), (256, 8), (7, 3)]:
        ramp = torch.arange(in_size, dtype=torch.float32)[None, None, :, None]
        ref = torch.nn.functional.interpolate(ramp, size=(out_size, 1), mode="nearest")
        assert ref[0, 0, :, 0].long().tolist() == nearest_index(out_size, in_size).tolist()


def test_eigen_crop_in_the_cropped_image() -> None:
    mask = crop_mask((448, 608), NYU_PROTOCOL, (16, 16))
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    # Rows 44:471 and columns 40:601 of 640x480, 16 px less: 28:455, 24:585 of the 608x448
    # image, whose last row is 447: the authors' slice ends there (rows 44:464 of 640x480).
    assert (rows[0], rows[-1] + 1, cols[0], cols[-1] + 1) == (28, 448, 24, 585)
    assert mask.sum() == 420 * 561
    assert crop_mask((3, 4), ZJUL5_PROTOCOL).all()


def test_resize_disparity_bilinear() -> None:
    depth = np.array([[1.0, 2.0], [4.0, 4.0]])
    out = resize_prediction(depth, (4, 4), NYU_PROTOCOL)
    # Disparity [[1, .5], [.25, .25]]; half-pixel bilinear to 4x4: column 1 of row 0 is
    # 0.75 * 1 + 0.25 * 0.5 = 0.875; row 1, column 0 is 0.75 * 1 + 0.25 * 0.25 = 0.8125.
    assert out[0, 0] == pytest.approx(1.0)
    assert out[0, 1] == pytest.approx(1 / 0.875, rel=1e-6)
    assert out[1, 0] == pytest.approx(1 / 0.8125, rel=1e-6)
    assert out[3, 3] == pytest.approx(4.0)


def test_resize_depth_aligned_corners_after_clipping() -> None:
    out = resize_prediction(np.array([[1.0, 3.0], [20.0, 5.0]]), (3, 3), ZJUL5_PROTOCOL)
    # Clipped to 10 m first; aligned corners: the middle is the mean of its neighbours.
    np.testing.assert_allclose(out[0], [1.0, 2.0, 3.0])
    np.testing.assert_allclose(out[2], [10.0, 7.5, 5.0])
    assert out[1, 1] == pytest.approx((1 + 3 + 10 + 5) / 4)


def test_zone_regions_by_nearest_twice() -> None:
    zones = np.array([[True, False], [False, False]])
    mask = zone_region_mask(zones, (4, 4), (0, 0, 6, 6), (6, 6))
    # 2x2 zones -> 4x4: the top-left 2x2; 4 -> 6 by floor(i * 2 / 3) = 0, 0, 1, 2, 2, 3.
    expected = np.zeros((6, 6), bool)
    expected[:3, :3] = True
    np.testing.assert_array_equal(mask, expected)
    # A region inside a larger image, passing its right border.
    placed = zone_region_mask(np.ones((2, 2), bool), (4, 4), (4, 1, 10, 7), (8, 8))
    assert placed.sum() == 6 * 4 and placed[1:7, 4:8].all()


def test_place_prediction_nan_outside() -> None:
    out = place_prediction(np.ones((2, 3)), (1, 1, 4, 3), (4, 5))
    assert np.isnan(out).sum() == 20 - 6 and out[1:3, 1:4].sum() == 6


def test_fixed_drop_masks_follow_generate_fixed_mask() -> None:
    masks = fixed_drop_masks(3, 0.2, (8, 8))
    rng = np.random.RandomState(115105)
    for i in range(3):  # one stream, frame after frame, row-major zones
        np.testing.assert_array_equal(masks[i].reshape(-1), rng.rand(64) > 0.2)
    assert fixed_drop_masks(2, 0.0, (8, 8)).all()
    # At a rate where most draws keep nothing, every mask still keeps a zone (redrawn).
    assert fixed_drop_masks(20, 0.97, (2, 2)).reshape(20, -1).any(axis=1).all()


def test_paper_metrics_median_scaling_and_clamp() -> None:
    gt = np.array([[1.0, 2.0], [4.0, 0.0]])
    mask = np.array([[True, True], [True, True]])
    pred = 2.0 * gt
    ambiguous = paper_metrics(pred, gt, False, NYU_PROTOCOL, mask)
    assert ambiguous is not None and ambiguous["abs_rel"] == pytest.approx(0.0)
    aware = paper_metrics(pred, gt, True, NYU_PROTOCOL, mask)
    assert aware is not None and aware["abs_rel"] == pytest.approx(1.0)
    # The median over the masked pixels only: gt 1 and 2 with pred 3 and 4 -> medians 1.5, 3.5.
    left = np.array([[True, True], [False, False]])
    scaled = paper_metrics(np.array([[3.0, 4.0], [9.0, 9.0]]), gt, False, NYU_PROTOCOL, left)
    p = np.array([3.0, 4.0]) * 1.5 / 3.5
    assert scaled is not None
    assert scaled["abs_rel"] == pytest.approx(np.mean(np.abs(p - [1, 2]) / [1, 2]))
    # Clamped to 10 m after scaling: 40 m against 4 m is an abs_rel of 1.5.
    far = paper_metrics(np.full((2, 2), 40.0), gt, True, NYU_PROTOCOL, ~left)
    assert far is not None and far["abs_rel"] == pytest.approx(1.5)
    assert paper_metrics(pred, gt, True, NYU_PROTOCOL, np.zeros((2, 2), bool)) is None


def test_baselines_are_the_authors_at_256() -> None:
    """nearest and guided, as `--protocol paper` runs them at 256x256, against the SelfToF code's
    recipe (evaluate_all_nyu_depth.py's NN and GF lines, some_codes/GF.py: upscale_depth)."""
    import cv2
    import torch

    from selftof.evaluation.baselines import BaselineConfig, upsample_zones

    rng = np.random.default_rng(4)
    zones = rng.uniform(0.8, 4.0, (8, 8)).astype(np.float32)
    image = rng.integers(0, 256, (256, 256, 3), dtype=np.uint8)
    valid = np.ones((8, 8), bool)
    # The authors' tof_depth: zones upsampled by nearest to 256x256; NN is 1 / it.
    tof = torch.nn.functional.interpolate(torch.from_numpy(zones)[None, None], (256, 256))
    tof_depth = tof[0, 0].numpy()
    np.testing.assert_array_equal(upsample_zones("nearest", zones, valid, image), tof_depth)
    # GF: cv2.ximgproc.guidedFilter(guide = RGB in [0, 1], src = 1 / tof_depth, 10, 1.0).
    disp = cv2.ximgproc.guidedFilter(
        (image / 255.0).astype(np.float32), (1.0 / tof_depth).astype(np.float32), 10, 1.0, -1
    )
    ours = upsample_zones("guided", zones, valid, image, BaselineConfig())
    np.testing.assert_allclose(1.0 / ours, disp, rtol=1e-4)
