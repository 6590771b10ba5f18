"""The combined objective and its config."""

from __future__ import annotations

import pytest
import torch

from selftof.config import from_dict, to_dict
from selftof.errors import UsageError
from selftof.geometry import se3_from_axis_angle
from selftof.losses import LossConfig, self_supervised_loss


def _batch(seed: int = 0):
    gen = torch.Generator().manual_seed(seed)
    target = torch.rand(2, 3, 32, 32, generator=gen)
    sources = [torch.rand(2, 3, 32, 32, generator=gen) for _ in range(2)]
    poses = [
        se3_from_axis_angle(
            torch.randn(2, 3, generator=gen) * 0.01, torch.randn(2, 3, generator=gen) * 0.05
        )
        for _ in range(2)
    ]
    disp = torch.rand(2, 1, 32, 32, generator=gen).requires_grad_()
    depth = 1.0 / (0.1 + disp)
    K = torch.tensor([[30.0, 0, 15.5], [0, 30.0, 15.5], [0, 0, 1]]).expand(2, 3, 3)
    tof = torch.full((2, 4, 4), 2.0)
    return target, sources, poses, depth, disp, K, tof, torch.full((2, 4, 4), 0.1), tof > 0


def test_paper_weights_are_the_defaults() -> None:
    cfg = LossConfig()
    assert (cfg.photometric_weight, cfg.smoothness_weight, cfg.depth_consistency_weight) == (
        1.0,
        0.1,
        0.01,
    )
    assert (cfg.auto_mask, cfg.min_reprojection, cfg.dc_masking) == (False, False, "peak")
    assert from_dict(LossConfig, to_dict(cfg)) == cfg
    with pytest.raises(UsageError):
        LossConfig(smoothness_weight=-1.0)


@pytest.mark.parametrize("masking", ["peak", "plain"])
def test_total_is_the_weighted_sum(masking: str) -> None:
    target, sources, poses, depth, disp, K, tof, sigma, valid = _batch()
    cfg = LossConfig(dc_masking=masking, dc_min_count=0.0)  # type: ignore[arg-type]
    terms = self_supervised_loss(target, sources, poses, depth, disp, K, tof, sigma, valid, cfg)
    expected = terms.photometric + 0.1 * terms.smoothness + 0.01 * terms.depth_consistency
    torch.testing.assert_close(terms.total, expected)
    assert terms.depth_consistency > 0 and len(terms.warped) == 2
    terms.total.backward()
    assert disp.grad is not None and torch.isfinite(disp.grad).all()


def test_losses_are_float32_under_bf16_autocast() -> None:
    target, sources, poses, depth, disp, K, tof, sigma, valid = _batch(1)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        terms = self_supervised_loss(
            target.bfloat16(),
            sources,
            poses,
            depth.bfloat16(),
            disp,
            K,
            tof,
            sigma,
            valid,
            LossConfig(),
        )
    assert terms.total.dtype == torch.float32
    reference = self_supervised_loss(
        target.bfloat16().float(),
        sources,
        poses,
        depth.bfloat16().float(),
        disp,
        K,
        tof,
        sigma,
        valid,
        LossConfig(),
    )
    torch.testing.assert_close(terms.total, reference.total)
