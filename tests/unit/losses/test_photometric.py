"""SSIM and the photometric loss, with hand-computed values."""

from __future__ import annotations

import pytest
import torch

from selftof.geometry import ShapeError
from selftof.losses import PhotometricLoss, dssim, photometric_error, photometric_loss, ssim

C1, C2 = 0.01**2, 0.03**2


def test_ssim_of_two_constant_images() -> None:
    x = torch.full((1, 1, 4, 4), 0.5)
    y = torch.full((1, 1, 4, 4), 0.25)
    # Zero variances: SSIM = (2 mx my + C1) C2 / ((mx^2 + my^2 + C1) C2).
    expected = (2 * 0.5 * 0.25 + C1) / (0.5**2 + 0.25**2 + C1)
    torch.testing.assert_close(ssim(x, y), torch.full_like(x, expected))
    torch.testing.assert_close(dssim(x, y), torch.full_like(x, (1 - expected) / 2))


def test_ssim_centre_pixel_of_a_ramp_against_a_constant() -> None:
    x = (torch.arange(9.0) / 8).reshape(1, 1, 3, 3)
    y = torch.full((1, 1, 3, 3), 0.5)
    # The centre window is the whole 3x3 image: mean 1/2, variance E[x^2] - 1/4.
    values = [k / 8 for k in range(9)]
    mean = sum(values) / 9
    var = sum(v * v for v in values) / 9 - mean**2
    expected = ((2 * mean * 0.5 + C1) * C2) / ((mean**2 + 0.25 + C1) * (var + C2))
    assert ssim(x, y)[0, 0, 1, 1].item() == pytest.approx(expected, rel=1e-5)
    torch.testing.assert_close(ssim(x, x), torch.ones_like(x))


def test_photometric_error_golden_value() -> None:
    pred = torch.full((1, 3, 4, 4), 0.5)
    target = torch.full((1, 3, 4, 4), 0.25)
    s = (2 * 0.5 * 0.25 + C1) / (0.5**2 + 0.25**2 + C1)
    expected = 0.85 * (1 - s) / 2 + 0.15 * 0.25
    torch.testing.assert_close(photometric_error(pred, target), torch.full((1, 1, 4, 4), expected))


def test_reductions_sum_min_and_auto_mask() -> None:
    target = torch.full((1, 3, 2, 4), 0.5)
    # Source a is right on the left half, source b on the right half.
    a = target.clone()
    a[..., 2:] = 0.1
    b = target.clone()
    b[..., :2] = 0.1
    # L1 only (SSIM windows straddle the halves): the wrong half of each source errs by 0.4.
    assert photometric_error(a, target, ssim_weight=0.0).mean().item() == pytest.approx(0.2)
    # Published SelfToF: the sum of the per-source means.
    total = photometric_loss(target, [a, b], ssim_weight=0.0)
    assert total.item() == pytest.approx(0.4)
    # Per-pixel minimum over sources: every pixel is explained by one of them.
    best = photometric_loss(target, [a, b], ssim_weight=0.0, min_reprojection=True)
    assert best.item() == pytest.approx(0.0, abs=1e-6)
    # Auto-masking: an unwarped source identical to the target caps every error at 0.
    masked = photometric_loss(target, [a, b], [target, target], auto_mask=True)
    assert masked.item() == pytest.approx(0.0, abs=1e-6)
    # An unwarped source worse than the warped ones changes nothing.
    far = torch.zeros_like(target)
    assert photometric_loss(target, [a, b], [far, far], auto_mask=True).item() == pytest.approx(
        photometric_loss(target, [a, b]).item()
    )
    module = PhotometricLoss(ssim_weight=0.0, min_reprojection=True)
    assert module(target, [a, b]).item() == pytest.approx(0.0, abs=1e-6)


def test_sources_left_out_per_sample() -> None:
    """`source_used`: a sample's sum over sources is S times the mean over its used ones."""
    target = torch.full((2, 3, 2, 4), 0.5)
    a = target.clone()
    a[..., 2:] = 0.1  # sample errors per source (L1): a 0.2, b 0.2 on both samples
    b = target.clone()
    b[..., :2] = 0.1
    b[1] = 0.9  # sample 1's source b errs by 0.4 everywhere
    both = torch.ones(2, 2, dtype=torch.bool)
    plain = photometric_loss(target, [a, b], ssim_weight=0.0)
    assert plain.item() == pytest.approx((0.4 + 0.6) / 2)
    assert photometric_loss(target, [a, b], ssim_weight=0.0, source_used=both).equal(plain)
    # Sample 1 without its bad source b: 2 x a's 0.2, as sample 0's 0.2 + 0.2.
    used = torch.tensor([[True, True], [True, False]])
    assert photometric_loss(target, [a, b], ssim_weight=0.0, source_used=used).item() == (
        pytest.approx(0.4)
    )
    # The per-pixel minimum over used sources only: sample 1 keeps a's wrong half (0.4 there).
    best = photometric_loss(
        target, [a, b], ssim_weight=0.0, min_reprojection=True, source_used=used
    )
    assert best.item() == pytest.approx((0.0 + 0.2) / 2)
    # The dropped source carries no gradient.
    b_grad = b.clone().requires_grad_(True)
    photometric_loss(target, [a, b_grad], ssim_weight=0.0, source_used=used).backward()
    assert b_grad.grad is not None
    assert b_grad.grad[1].abs().sum().item() == 0.0 and b_grad.grad[0].abs().sum().item() > 0
    module = PhotometricLoss(ssim_weight=0.0)
    assert module(target, [a, b], source_used=used).item() == pytest.approx(0.4)


def test_sources_left_out_need_one_per_sample_and_the_right_shape() -> None:
    target = torch.full((2, 3, 2, 4), 0.5)
    with pytest.raises(ShapeError, match="without any source"):
        photometric_loss(
            target, [target, target], source_used=torch.tensor([[True, True], [False, False]])
        )
    with pytest.raises(ShapeError, match=r"\(B, S\)"):
        photometric_loss(target, [target, target], source_used=torch.ones(2, 3, dtype=torch.bool))
