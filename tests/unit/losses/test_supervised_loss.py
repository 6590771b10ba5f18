"""The supervised L1 loss with hand-computed values."""

from __future__ import annotations

import pytest
import torch

from selftof.geometry import ShapeError
from selftof.losses import SupervisedDepthLoss, supervised_depth_loss


def test_golden_value_over_valid_pixels_only() -> None:
    pred = torch.tensor([[1.0, 2.0], [3.0, 4.0]]).reshape(1, 1, 2, 2)
    gt = torch.tensor([[1.5, 0.0], [2.0, float("nan")]]).reshape(1, 1, 2, 2)
    # Valid: (0, 0) error 0.5 and (1, 0) error 1.0; mean 0.75.
    assert supervised_depth_loss(pred, gt).item() == pytest.approx(0.75)
    assert SupervisedDepthLoss()(pred, gt).item() == pytest.approx(0.75)


def test_frames_count_by_their_valid_pixels() -> None:
    pred = torch.stack([torch.full((1, 2, 2), 1.0), torch.full((1, 2, 2), 1.0)])
    gt = torch.stack([torch.full((1, 2, 2), 2.0), torch.zeros(1, 2, 2)])
    gt[1, 0, 0, 0] = 5.0
    # Four pixels of error 1 and one of error 4: (4 + 4) / 5.
    assert supervised_depth_loss(pred, gt).item() == pytest.approx(1.6)


def test_gradient_is_the_sign_over_valid_pixels_and_finite_elsewhere() -> None:
    pred = torch.tensor([1.0, 3.0, 2.0, 2.0]).reshape(1, 1, 2, 2).requires_grad_()
    gt = torch.tensor([2.0, 2.0, float("nan"), 0.0]).reshape(1, 1, 2, 2)
    supervised_depth_loss(pred, gt).backward()
    assert pred.grad is not None
    assert pred.grad.flatten().tolist() == [-0.5, 0.5, 0.0, 0.0]


def test_no_valid_pixel_gives_zero_with_a_graph() -> None:
    pred = torch.ones(2, 1, 4, 4, requires_grad=True)
    loss = supervised_depth_loss(pred, torch.zeros(2, 1, 4, 4))
    assert loss.item() == 0.0
    loss.backward()
    assert pred.grad is not None and (pred.grad == 0).all()


def test_float32_under_autocast_and_shape_checks() -> None:
    pred = torch.ones(1, 1, 4, 4, dtype=torch.bfloat16)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        assert supervised_depth_loss(pred, torch.full((1, 1, 4, 4), 3.0)).dtype == torch.float32
    with pytest.raises(ShapeError):
        supervised_depth_loss(torch.ones(1, 1, 4, 4), torch.ones(1, 4, 4))
