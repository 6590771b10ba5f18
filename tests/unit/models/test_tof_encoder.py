"""ToF encoders: dense shapes, submanifold semantics, masked BN, spconv agreement."""

from __future__ import annotations

import copy
import sys

import pytest
import torch

from selftof.errors import UsageError
from selftof.models import MaskedBatchNorm2d, ToFEncoder, spconv_available


def _zones(seed: int, batch: int = 3, grid: tuple[int, int] = (8, 8), drop: float = 0.4):
    gen = torch.Generator().manual_seed(seed)
    depth = 0.3 + 3.5 * torch.rand(batch, 1, *grid, generator=gen)
    valid = torch.rand(batch, 1, *grid, generator=gen) > drop
    valid[0, 0, 0, 0] = True
    return depth, valid


def test_dense_encoder_gives_five_maps_at_the_grid() -> None:
    depth, valid = _zones(0, grid=(4, 4))
    outs = ToFEncoder(1)(depth, valid)
    assert [o.shape for o in outs] == [(3, c, 4, 4) for c in (64, 64, 128, 256, 512)]


@pytest.mark.parametrize("training", [True, False])
def test_submanifold_zeroed_zones_stay_zero(training: bool) -> None:
    depth, valid = _zones(1)
    encoder = ToFEncoder(1, submanifold=True).train(training)
    for out in encoder(depth, valid):
        assert (out * ~valid).abs().max() == 0
        assert (out * valid).abs().max() > 0


@pytest.mark.parametrize("training", [True, False])
def test_submanifold_valid_output_ignores_what_invalid_zones_hold(training: bool) -> None:
    depth, valid = _zones(2)
    encoder = ToFEncoder(1, submanifold=True).train(training)
    garbage = torch.where(valid, depth, torch.full_like(depth, 37.0))
    clean = copy.deepcopy(encoder)(depth, valid)
    dirty = copy.deepcopy(encoder)(garbage, valid)
    for a, b in zip(clean, dirty, strict=True):
        torch.testing.assert_close(a, b, atol=0, rtol=0)


def test_submanifold_valid_zone_sees_only_valid_neighbours() -> None:
    # One valid zone among invalid ones answers like a lone zone on a 1x1 grid (no neighbours).
    encoder = ToFEncoder(1, submanifold=True).eval()
    big = torch.zeros(1, 1, 3, 3)
    big[0, 0, 1, 1] = 2.0
    lone = torch.full((1, 1, 1, 1), 2.0)
    outs_big = encoder(big, big > 0)
    outs_lone = encoder._forward_masked(lone, lone > 0)
    for a, b in zip(outs_big, outs_lone, strict=True):
        torch.testing.assert_close(a[..., 1:2, 1:2], b)


def test_dense_encoder_does_spread_invalid_zones() -> None:
    # The contrast that motivates SelfToF*: a dense encoder writes into invalid zones.
    depth, valid = _zones(3)
    outs = ToFEncoder(1).eval()(depth, valid)
    assert (outs[-1] * ~valid).abs().max() > 0


def test_masked_batchnorm_uses_valid_sites_only() -> None:
    gen = torch.Generator().manual_seed(4)
    x = torch.randn(2, 5, 3, 3, generator=gen)
    mask = torch.rand(2, 1, 3, 3, generator=gen) > 0.5
    mbn = MaskedBatchNorm2d(5)
    ref = torch.nn.BatchNorm1d(5)
    out = mbn(x, mask)
    feats = x.permute(0, 2, 3, 1)[mask[:, 0]]
    torch.testing.assert_close(out.permute(0, 2, 3, 1)[mask[:, 0]], ref(feats))
    torch.testing.assert_close(mbn.running_mean, ref.running_mean)
    torch.testing.assert_close(mbn.running_var, ref.running_var)
    assert (out.permute(0, 2, 3, 1)[~mask[:, 0]] == 0).all()
    # Hand check of one channel: zero mean, unit (biased) variance over the valid sites.
    c0 = out[:, 0][mask[:, 0]]
    assert abs(c0.mean().item()) < 1e-6
    assert c0.var(unbiased=False).item() == pytest.approx(1.0, abs=1e-3)


def test_masked_batchnorm_with_one_valid_site_uses_running_stats() -> None:
    mbn = MaskedBatchNorm2d(2)
    x = torch.randn(1, 2, 2, 2)
    mask = torch.zeros(1, 1, 2, 2, dtype=torch.bool)
    mask[0, 0, 0, 0] = True
    out = mbn(x, mask)
    torch.testing.assert_close(out[0, :, 0, 0], x[0, :, 0, 0] / (1 + mbn.eps) ** 0.5)
    assert mbn.running_mean.abs().sum() == 0


def test_gradients_flow_only_from_valid_zones() -> None:
    depth, valid = _zones(5)
    depth.requires_grad_()
    encoder = ToFEncoder(1, submanifold=True)
    sum(o.sum() for o in encoder(depth, valid)).backward()
    assert depth.grad is not None
    assert (depth.grad * ~valid).abs().max() == 0


@pytest.mark.parametrize("training", [True, False])
def test_spconv_backend_equals_masked_dense(training: bool) -> None:
    pytest.importorskip("spconv.pytorch")
    depth, valid = _zones(6)
    dense = ToFEncoder(1, submanifold=True).train(training)
    sparse = ToFEncoder(1, submanifold=True, backend="spconv").train(training)
    sparse.load_state_dict(dense.state_dict())
    # spconv's CPU build has no backward; training mode still checks BN over active sites.
    with torch.no_grad():
        pairs = list(zip(dense(depth, valid), sparse(depth, valid), strict=True))
    for a, b in pairs:
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(dense.state_dict(), sparse.state_dict())


def test_spconv_backend_gathers_from_each_neighbour() -> None:
    # One 3x3 tap at a time: the sparse rulebook must pair each site with the same neighbour as
    # torch's cross-correlation (a scrambled index buffer once kept only the centre tap).
    pytest.importorskip("spconv.pytorch")
    depth = torch.zeros(1, 1, 4, 4)
    depth[0, 0, 1, 1], depth[0, 0, 1, 2], depth[0, 0, 2, 1] = 1.0, 2.0, 3.0
    dense = ToFEncoder(1, channels=(1, 1), submanifold=True).eval()
    for tap in range(9):
        with torch.no_grad():
            dense.stages[0].conv2.weight.zero_().view(-1)[tap] = 1.0
        sparse = ToFEncoder(1, channels=(1, 1), submanifold=True, backend="spconv").eval()
        sparse.load_state_dict(dense.state_dict())
        with torch.no_grad():
            torch.testing.assert_close(dense(depth)[1], sparse(depth)[1])


def test_spconv_backend_refuses_a_cpu_backward() -> None:
    pytest.importorskip("spconv.pytorch")
    depth, valid = _zones(7)
    with pytest.raises(UsageError, match="no backward pass on CPU"):
        ToFEncoder(1, submanifold=True, backend="spconv")(depth, valid)


def test_spconv_backend_without_spconv_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    # A None entry makes the import raise ImportError, as on a machine without spconv.
    monkeypatch.setitem(sys.modules, "spconv.pytorch", None)
    assert not spconv_available()
    with pytest.raises(UsageError, match="needs spconv installed"):
        ToFEncoder(1, submanifold=True, backend="spconv")
