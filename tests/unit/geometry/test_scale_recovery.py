"""MMS and MS scale recovery and the disparity-to-depth mapping."""

from __future__ import annotations

import pytest
import torch

from selftof.geometry import apply_scale, disp_to_depth, mms_scale, ms_scale, zone_mean


def test_mms_returns_exactly_the_scale_a_scaled_depth_needs() -> None:
    gen = torch.Generator().manual_seed(1)
    gt = 0.5 + 3.0 * torch.rand(2, 1, 32, 32, generator=gen)
    tof = zone_mean(gt, (4, 4))[:, 0]
    # The zone mean is not the zone median: use zones that a single depth per zone fills.
    flat = torch.repeat_interleave(torch.repeat_interleave(tof, 8, dim=1), 8, dim=2)[:, None]
    pred = flat / torch.tensor([2.5, 0.2]).reshape(2, 1, 1, 1)
    valid = torch.ones(2, 4, 4, dtype=torch.bool)
    result = mms_scale(pred, tof, valid)
    torch.testing.assert_close(result.scale, torch.tensor([2.5, 0.2]))
    torch.testing.assert_close(apply_scale(pred, result.scale), flat)
    assert not result.fallback.any()
    assert result.n_zones.tolist() == [16, 16]


def test_mms_is_the_median_of_per_zone_ratios_over_valid_zones() -> None:
    pred = torch.ones(1, 1, 4, 4)
    # Zone ratios 1, 2, 3 and an invalid 100: median over the valid three is 2.
    tof = torch.tensor([[[1.0, 2.0], [3.0, 100.0]]])
    valid = torch.tensor([[[True, True], [True, False]]])
    result = mms_scale(pred, tof, valid)
    assert result.scale.item() == pytest.approx(2.0)
    assert result.n_zones.item() == 3
    # Zones with depth 0 are unusable whatever the flag says.
    tof0 = torch.tensor([[[1.0, 2.0], [0.0, 100.0]]])
    assert mms_scale(pred, tof0, torch.ones(1, 2, 2, dtype=torch.bool)).n_zones.item() == 3


def test_frames_without_a_valid_zone_fall_back_and_are_flagged() -> None:
    pred = torch.ones(2, 1, 4, 4)
    tof = torch.full((2, 1, 2, 2), 3.0)
    valid = torch.tensor([True, False]).reshape(2, 1, 1, 1).expand(2, 1, 2, 2)
    for fn in (mms_scale, ms_scale):
        result = fn(pred, tof, valid, fallback_scale=0.7)
        assert result.fallback.tolist() == [False, True]
        torch.testing.assert_close(result.scale, torch.tensor([3.0, 0.7]))
        assert torch.isfinite(result.scale).all()


def test_ms_golden_value() -> None:
    pred = torch.tensor([[1.0, 1.0, 2.0, 2.0], [4.0, 4.0, 8.0, 8.0]]).reshape(1, 1, 2, 4)
    tof = torch.tensor([[[2.0, 6.0]]])
    valid = torch.tensor([[[True, True]]])
    # median(2, 6) = 2 (lower middle) over the lower median of {1,1,4,4,2,2,8,8} = 2.
    assert ms_scale(pred, tof, valid).scale.item() == pytest.approx(1.0)


def test_mms_gradient_reaches_the_prediction() -> None:
    pred = (torch.rand(1, 1, 8, 8) + 1).requires_grad_()
    result = mms_scale(pred, torch.full((1, 2, 2), 2.0), torch.ones(1, 2, 2, dtype=torch.bool))
    (result.scale.sum()).backward()
    assert pred.grad is not None and pred.grad.abs().sum() > 0


def test_disp_to_depth_bounds() -> None:
    disp = torch.tensor([0.0, 1.0, 0.5])
    depth = disp_to_depth(disp, 0.1, 100.0)
    torch.testing.assert_close(depth[:2], torch.tensor([100.0, 0.1]))
    assert depth[2].item() == pytest.approx(1.0 / (0.01 + 0.5 * 9.99))
