"""Addition and guided feature fusion."""

from __future__ import annotations

import math

import torch

from selftof.models import AddFusion, GuidedFeatureFusion
from selftof.models.fusion import resize_grid, sinusoidal_encoding


def test_addition_upsamples_the_tof_feature_by_nearest() -> None:
    rgb = torch.zeros(1, 2, 4, 4)
    tof = torch.arange(8.0).reshape(1, 2, 2, 2)
    out = AddFusion()(rgb, tof)
    assert out[0, 0].tolist() == [[0, 0, 1, 1], [0, 0, 1, 1], [2, 2, 3, 3], [2, 2, 3, 3]]


def test_grid_features_shrink_by_averaging() -> None:
    tof = torch.arange(16.0).reshape(1, 1, 4, 4)
    assert resize_grid(tof, (2, 2))[0, 0].tolist() == [[2.5, 4.5], [10.5, 12.5]]


def test_sinusoidal_encoding_golden_values() -> None:
    enc = sinusoidal_encoding(3, 4, dtype=torch.float64, device=torch.device("cpu"))
    assert enc[0].tolist() == [0.0, 1.0, 0.0, 1.0]
    # Channel pair 1 has frequency 10000^(-2/4) = 0.01.
    expected = [math.sin(2), math.cos(2), math.sin(0.02), math.cos(0.02)]
    torch.testing.assert_close(enc[2], torch.tensor(expected, dtype=torch.float64))


def _identity_gff(channels: int, **kwargs: bool) -> GuidedFeatureFusion:
    gff = GuidedFeatureFusion(channels, **kwargs)
    with torch.no_grad():
        gff.value.weight.copy_(torch.eye(channels))
    return gff


def test_uniform_affinity_propagates_the_mean_tof_feature() -> None:
    gff = _identity_gff(4)
    with torch.no_grad():
        gff.query.weight.zero_()
    rgb = torch.rand(2, 4, 8, 8)
    tof = torch.rand(2, 4, 2, 2)
    out = gff(rgb, tof)
    mean = tof.mean(dim=(2, 3), keepdim=True)
    expected = rgb + resize_grid(tof + mean, (8, 8))
    torch.testing.assert_close(out, expected)


def test_affinity_rows_are_distributions_and_masking_drops_invalid_keys() -> None:
    gen = torch.Generator().manual_seed(0)
    rgb = torch.randn(2, 8, 4, 4, generator=gen)
    valid = torch.rand(2, 1, 2, 2, generator=gen) > 0.5
    valid[0] = True
    valid[1] = False
    valid[1, 0, 0, 1] = True
    plain = GuidedFeatureFusion(8)
    attn = plain.affinity(rgb, (2, 2))
    torch.testing.assert_close(attn.sum(-1), torch.ones(2, 4))
    masked = GuidedFeatureFusion(8, mask_invalid_keys=True)
    masked.load_state_dict(plain.state_dict())
    attn_m = masked.affinity(rgb, (2, 2), valid)
    assert attn_m[1][:, [0, 2, 3]].abs().max() == 0
    torch.testing.assert_close(attn_m[1][:, 1], torch.ones(4))
    # No valid key at all: nothing to gather.
    none = masked.affinity(rgb, (2, 2), torch.zeros_like(valid))
    assert none.abs().max() == 0


def test_scaled_logits_divide_by_sqrt_channels() -> None:
    gen = torch.Generator().manual_seed(1)
    rgb = torch.randn(1, 16, 2, 2, generator=gen)
    plain = GuidedFeatureFusion(16)
    scaled = GuidedFeatureFusion(16, scale_logits=True)
    scaled.load_state_dict(plain.state_dict())
    with torch.no_grad():
        scaled.key.weight.mul_(4.0)  # sqrt(16): the scaled logits equal the plain ones
    torch.testing.assert_close(scaled.affinity(rgb, (2, 2)), plain.affinity(rgb, (2, 2)))
