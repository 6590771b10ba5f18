"""The inference fast paths (issue #21) give what the plain formulation gives.

Each reference below is the code path as it was written before the small-op overhead was cut: a
plain loop that gathers the valid zones for batch normalisation, pads before each convolution,
recomputes the position encoding and upsamples before adding. The fast paths must match them
to float tolerance, in eval and in training mode, with and without missing zones.
"""

from __future__ import annotations

import copy

import pytest
import torch
import torch.nn.functional as F

from selftof.models import GuidedFeatureFusion, MaskedBatchNorm2d, ToFEncoder
from selftof.models.config import model_preset
from selftof.models.depth_net import build_depth_net
from selftof.models.fusion import (
    AddFusion,
    add_grid,
    position_encoding,
    resize_grid,
    sinusoidal_encoding,
)

TOL = {"atol": 1e-5, "rtol": 1e-5}


def _reference_bn(bn: MaskedBatchNorm2d, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Normalise the list of valid sites as BatchNorm1d would, and scatter it back."""
    sites = mask[:, 0]
    channels_last = x.permute(0, 2, 3, 1)
    out = torch.zeros_like(channels_last)
    out[sites] = bn.forward_features(channels_last[sites])
    return out.permute(0, 3, 1, 2)


def _reference_encoder(
    enc: ToFEncoder, depth: torch.Tensor, valid: torch.Tensor
) -> list[torch.Tensor]:
    """The submanifold encoder as a plain loop: gathered BN, explicit zero pad, then the mask."""
    m = valid.to(depth.dtype)
    x = torch.where(valid, depth, torch.zeros_like(depth))
    x = F.relu(_reference_bn(enc.stem_bn, enc.stem_conv(x), valid))
    outs = [x]
    for stage in enc.stages:
        x = F.relu(_reference_bn(stage.bn, stage.conv1(x), valid))
        x = F.elu(stage.conv2(F.pad(x, (1, 1, 1, 1))) * m)
        outs.append(x)
    return outs


def _zones(seed: int, batch: int = 3, drop: float = 0.4) -> tuple[torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    depth = 0.3 + 3.5 * torch.rand(batch, 1, 8, 8, generator=gen)
    valid = torch.rand(batch, 1, 8, 8, generator=gen) > drop
    valid[-1] = False  # a frame without any valid zone
    valid[0, 0, 0, 0] = True
    return depth, valid


def _trained_stats(enc: ToFEncoder, seed: int) -> None:
    """Give the BN layers running statistics and affine parameters that are not the defaults."""
    gen = torch.Generator().manual_seed(seed)
    for module in enc.modules():
        if isinstance(module, MaskedBatchNorm2d):
            c = module.num_features
            with torch.no_grad():
                module.running_mean.copy_(torch.randn(c, generator=gen))
                module.running_var.copy_(0.5 + torch.rand(c, generator=gen))
                module.weight.copy_(1.0 + 0.3 * torch.randn(c, generator=gen))
                module.bias.copy_(0.3 * torch.randn(c, generator=gen))


@pytest.mark.parametrize("training", [False, True])
def test_masked_encoder_matches_the_plain_loop(training: bool) -> None:
    torch.manual_seed(0)
    enc = ToFEncoder(1, submanifold=True)
    _trained_stats(enc, 1)
    ref = copy.deepcopy(enc)
    enc.train(training)
    ref.train(training)
    depth, valid = _zones(2)
    with torch.no_grad():
        fast = enc(depth, valid)
        slow = _reference_encoder(ref, depth, valid)
    for a, b in zip(fast, slow, strict=True):
        torch.testing.assert_close(a, b, **TOL)
        assert (a * ~valid).abs().max() == 0
    torch.testing.assert_close(enc.state_dict(), ref.state_dict())


def test_masked_batchnorm_eval_form_equals_gathering_the_valid_sites() -> None:
    gen = torch.Generator().manual_seed(3)
    bn = MaskedBatchNorm2d(6).eval()
    with torch.no_grad():
        bn.running_mean.copy_(torch.randn(6, generator=gen))
        bn.running_var.copy_(0.2 + torch.rand(6, generator=gen))
    x = torch.randn(2, 6, 5, 4, generator=gen)
    mask = torch.rand(2, 1, 5, 4, generator=gen) > 0.5
    torch.testing.assert_close(bn(x, mask), _reference_bn(bn, x, mask), **TOL)


@pytest.mark.parametrize("size", [(64, 48), (8, 8), (4, 4), (12, 10)])
def test_add_grid_equals_upsampling_then_adding(size: tuple[int, int]) -> None:
    gen = torch.Generator().manual_seed(4)
    feature = torch.randn(2, 5, *size, generator=gen)
    grid = torch.randn(2, 5, 8, 8, generator=gen)
    expected = feature + resize_grid(grid, size)
    torch.testing.assert_close(add_grid(feature, grid), expected, atol=0, rtol=0)
    channels_last = feature.contiguous(memory_format=torch.channels_last)
    torch.testing.assert_close(add_grid(channels_last, grid), expected, atol=0, rtol=0)
    torch.testing.assert_close(AddFusion()(feature, grid), expected, atol=0, rtol=0)


def test_cached_position_encoding_is_the_encoding_and_trains() -> None:
    cpu = torch.device("cpu")
    with torch.inference_mode():
        first = position_encoding(64, 32, dtype=torch.float32, device=cpu)
    assert not first.is_inference()
    assert position_encoding(64, 32, dtype=torch.float32, device=cpu) is first
    torch.testing.assert_close(
        first, sinusoidal_encoding(64, 32, dtype=torch.float32, device=cpu), atol=0, rtol=0
    )
    # Made under inference mode, used by a training step: gradients still flow.
    gff = GuidedFeatureFusion(32)
    rgb = torch.randn(1, 32, 16, 16, requires_grad=True)
    gff(rgb, torch.randn(1, 32, 8, 8)).sum().backward()
    assert rgb.grad is not None and gff.query.weight.grad is not None


def _reference_gff(
    gff: GuidedFeatureFusion, rgb: torch.Tensor, tof: torch.Tensor, valid: torch.Tensor
) -> torch.Tensor:
    """GFF with the encoding computed afresh and the sum upsampled before it is added."""
    batch, chans, rows, cols = tof.shape
    tokens = gff.to_grid(rgb, (rows, cols)).flatten(2).transpose(1, 2)
    tokens = tokens + sinusoidal_encoding(rows * cols, chans, dtype=rgb.dtype, device=rgb.device)
    logits = (gff.query(tokens) @ gff.key(tokens).transpose(1, 2)).float()
    attn = torch.softmax(logits, dim=-1).to(rgb.dtype)
    values = gff.value(tof.flatten(2).transpose(1, 2))
    propagated = (attn @ values).transpose(1, 2).reshape(batch, chans, rows, cols)
    return rgb + resize_grid(tof + propagated, (rgb.shape[-2], rgb.shape[-1]))


@pytest.mark.parametrize("size", [(32, 32), (8, 8), (4, 4)])
def test_gff_matches_the_plain_formulation(size: tuple[int, int]) -> None:
    torch.manual_seed(5)
    gff = GuidedFeatureFusion(16).eval()
    rgb = torch.randn(2, 16, *size)
    tof = torch.randn(2, 16, 8, 8)
    valid = torch.rand(2, 1, 8, 8) > 0.3
    with torch.no_grad():
        torch.testing.assert_close(
            gff(rgb, tof, valid), _reference_gff(gff, rgb, tof, valid), **TOL
        )


def test_selftof_star_depth_net_matches_its_plain_parts() -> None:
    # The whole net, eval mode, on frames with missing zones and one frame with none.
    torch.manual_seed(6)
    net = build_depth_net(model_preset("selftof-star", grid=(8, 8))).eval()
    assert net.tof_encoder is not None
    _trained_stats(net.tof_encoder, 7)
    image = torch.rand(3, 3, 64, 64)
    depth, valid = _zones(8)
    with torch.no_grad():
        fast = net(image, depth, valid)
        features = net.encoder(image)
        tof = _reference_encoder(net.tof_encoder, depth, valid)
        fused = [
            _reference_gff(g, r, t, valid)
            for g, r, t in zip(net.fusions, features, tof, strict=True)
        ]
        slow = net.decoder(fused)
    torch.testing.assert_close(fast, slow, **TOL)
