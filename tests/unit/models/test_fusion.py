"""Addition and guided feature fusion."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from selftof.models import AddFusion, GuidedFeatureFusion
from selftof.models.config import model_preset
from selftof.models.depth_net import build_depth_net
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


def test_average_pooling_downsampling_has_no_parameters() -> None:
    plain = GuidedFeatureFusion(8)
    assert plain.down is None
    assert sum(p.numel() for p in plain.parameters()) == 3 * 8 * 8
    rgb = torch.rand(1, 8, 16, 16)
    torch.testing.assert_close(plain.to_grid(rgb, (4, 4)), F.adaptive_avg_pool2d(rgb, (4, 4)))


@pytest.mark.parametrize("downsample", ["conv", "dwconv"])
@pytest.mark.parametrize("size", [4, 8, 32])
def test_learned_downsampling_reaches_the_grid_from_any_feature_size(
    downsample: str, size: int
) -> None:
    gff = GuidedFeatureFusion(6, downsample=downsample)  # type: ignore[arg-type]
    rgb = torch.rand(2, 6, size, size)
    assert gff.to_grid(rgb, (4, 4)).shape == (2, 6, 4, 4)
    tof = torch.rand(2, 6, 4, 4)
    assert gff(rgb, tof).shape == rgb.shape


def test_depthwise_downsampling_keeps_channels_apart() -> None:
    gff = GuidedFeatureFusion(4, downsample="dwconv")
    assert gff.down is not None and gff.down.groups == 4
    assert gff.down.weight.shape == (4, 1, 3, 3)
    rgb = torch.rand(1, 4, 8, 8)
    changed = rgb.clone()
    changed[:, 2] += 1.0
    diff = (gff.to_grid(changed, (4, 4)) - gff.to_grid(rgb, (4, 4))).abs().amax(dim=(0, 2, 3))
    assert diff[2] > 0 and diff[[0, 1, 3]].max() == 0


def test_regular_conv_downsampling_mixes_channels() -> None:
    gff = GuidedFeatureFusion(4, downsample="conv")
    assert gff.down is not None and gff.down.weight.shape == (4, 4, 3, 3)
    rgb = torch.rand(1, 4, 8, 8)
    changed = rgb.clone()
    changed[:, 2] += 1.0
    diff = (gff.to_grid(changed, (4, 4)) - gff.to_grid(rgb, (4, 4))).abs().amax(dim=(0, 2, 3))
    assert (diff > 0).all()


def test_unknown_downsampling_is_refused() -> None:
    with pytest.raises(ValueError, match="downsampling"):
        GuidedFeatureFusion(4, downsample="maxpool")  # type: ignore[arg-type]


@pytest.mark.parametrize("downsample", ["avgpool", "conv", "dwconv"])
def test_depth_net_builds_gff_with_the_configured_downsampling(downsample: str) -> None:
    cfg = model_preset("selftof-star", gff_downsample=downsample)
    net = build_depth_net(cfg)
    assert all(isinstance(f, GuidedFeatureFusion) for f in net.fusions)
    assert {f.downsample for f in net.fusions} == {downsample}  # type: ignore[union-attr]
    image = torch.rand(1, 3, 64, 64)
    zones = torch.rand(1, 1, 8, 8) + 0.5
    assert net(image, zones, zones > 0).shape == (1, 1, 64, 64)
