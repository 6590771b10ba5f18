"""Zone-wise depth consistency: golden values, peak masking, the ground truth scores ~0."""

from __future__ import annotations

import pytest
import torch

from selftof.geometry.tof_histogram import zone_peak_stats
from selftof.losses import DepthConsistencyLoss, depth_consistency_loss, masked_zone_stats


def test_plain_golden_value() -> None:
    # One 2x2 zone holding 1, 1, 3, 3: mean 2, sigma sqrt(1 + 1e-7); a second zone is invalid.
    depth = torch.tensor([[1.0, 1.0, 5.0, 5.0], [3.0, 3.0, 5.0, 5.0]]).reshape(1, 1, 2, 4)
    mu = torch.tensor([[[2.5, 9.0]]])
    sigma = torch.tensor([[[0.5, 9.0]]])
    valid = torch.tensor([[[True, False]]])
    loss = depth_consistency_loss(depth, mu, sigma, valid, masking="plain")
    expected = (2.5 - 2.0) ** 2 + (0.5 - (1.0 + 1e-7) ** 0.5) ** 2
    assert loss.item() == pytest.approx(expected, rel=1e-5)
    no_sigma = depth_consistency_loss(depth, mu, sigma, valid, masking="plain", use_sigma=False)
    assert no_sigma.item() == pytest.approx(0.25, rel=1e-5)


def test_average_over_zones_then_frames() -> None:
    depth = torch.stack([torch.full((1, 2, 4), 1.0), torch.full((1, 2, 4), 2.0)])
    mu = torch.tensor([[[2.0, 3.0]], [[2.0, 2.0]]])
    sigma = torch.zeros(2, 1, 2)
    valid = torch.tensor([[[True, True]], [[False, False]]])
    # Frame 0's zones: (2 - 1)^2 and (3 - 1)^2, plus sigma~^2 = 1e-7 each; frame 1 has no
    # valid zone and is left out of the batch mean.
    s2 = (1e-7) ** 0.5
    expected = ((1.0 + s2**2) + (4.0 + s2**2)) / 2
    loss = depth_consistency_loss(depth, mu, sigma, valid, masking="plain")
    assert loss.item() == pytest.approx(expected, rel=1e-5)


def test_masked_stats_leave_empty_zones_out() -> None:
    depth = torch.tensor([[1.0, 3.0, 7.0, 7.0]]).reshape(1, 1, 1, 4)
    mask = torch.tensor([[True, True, False, False]]).reshape(1, 1, 1, 4)
    mean, sigma, count = masked_zone_stats(depth, mask, (1, 2))
    assert mean.tolist() == [[[2.0, 0.0]]]
    assert count.tolist() == [[[2.0, 0.0]]]
    assert sigma[0, 0, 0].item() == pytest.approx(1.0, rel=1e-6)


def _two_layer_scene() -> torch.Tensor:
    """Return a 64x64 depth map: a slanted wall and a box in front (4x4 zones of 16x16 px)."""
    v, u = torch.meshgrid(torch.arange(64.0), torch.arange(64.0), indexing="ij")
    wall = 2.0 + 0.004 * u + 0.002 * v  # a gently slanted wall, 2.0-2.4 m
    box = (u > 20) & (u < 44) & (v > 10) & (v < 40)
    return torch.where(box, torch.full_like(wall, 1.1), wall).reshape(1, 1, 64, 64)


def test_the_ground_truth_that_made_the_zones_scores_about_zero() -> None:
    gt = _two_layer_scene()
    zones = zone_peak_stats(gt, (4, 4))
    assert zones.valid.all()
    truth = depth_consistency_loss(gt, zones.mean_m, zones.sigma_m, zones.valid)
    # Bin centres vs pixel values: a few millimetres, squared.
    assert truth.item() < 1e-4
    assert depth_consistency_loss(gt * 1.1, zones.mean_m, zones.sigma_m, zones.valid) > 100 * truth
    # Plain masking mixes box and wall in the edge zones: the peak's statistics do not match.
    plain = depth_consistency_loss(gt, zones.mean_m, zones.sigma_m, zones.valid, masking="plain")
    assert plain > 100 * truth


def test_gradient_reaches_depth_and_module_form_agrees() -> None:
    gt = _two_layer_scene()
    zones = zone_peak_stats(gt, (4, 4))
    pred = (gt * 1.05).requires_grad_()
    loss = DepthConsistencyLoss()(pred, zones.mean_m, zones.sigma_m, zones.valid)
    loss.backward()
    assert pred.grad is not None and pred.grad.abs().sum() > 0
    same = depth_consistency_loss(pred.detach(), zones.mean_m, zones.sigma_m, zones.valid)
    assert loss.item() == pytest.approx(same.item())


def test_no_usable_zone_gives_zero_attached_to_the_graph() -> None:
    pred = torch.ones(1, 1, 4, 4, requires_grad=True)
    zeros = torch.zeros(1, 2, 2)
    loss = depth_consistency_loss(pred, zeros, zeros, zeros.bool())
    assert loss.item() == 0.0
    loss.backward()
