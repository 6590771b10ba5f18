"""DepthNet and PoseNet for every preset, their checks, and the MAC budget."""

from __future__ import annotations

import pytest
import torch
from torch.utils.flop_counter import FlopCounterMode

from selftof.config import from_dict, to_dict
from selftof.errors import UsageError
from selftof.geometry import ShapeError, invert_se3
from selftof.models import (
    MODEL_PRESETS,
    ModelConfig,
    build_depth_net,
    build_pose_net,
    model_preset,
)


def _inputs(batch: int, size: int, grid: int, seed: int = 0):
    gen = torch.Generator().manual_seed(seed)
    images = torch.rand(batch, 3, size, size, generator=gen)
    tof = 0.5 + 3.0 * torch.rand(batch, 1, grid, grid, generator=gen)
    valid = torch.rand(batch, 1, grid, grid, generator=gen) > 0.3
    return images, torch.where(valid, tof, torch.zeros_like(tof)), valid


@pytest.mark.parametrize("preset", sorted(MODEL_PRESETS))
def test_every_preset_runs_forward_and_backward(preset: str) -> None:
    cfg = model_preset(preset, grid=(2, 2))
    depth_net, pose_net = build_depth_net(cfg), build_pose_net(cfg)
    images, tof, valid = _inputs(2, 64, 2)
    disp = depth_net(images, tof, valid)
    assert disp.shape == (2, 1, 64, 64)
    assert ((disp > 0) & (disp < 1)).all()
    T = pose_net(images, images.flip(0), tof, tof.flip(0), valid, valid.flip(0))
    assert T.shape == (2, 4, 4)
    rot = T[:, :3, :3]
    torch.testing.assert_close(
        rot @ rot.transpose(1, 2), torch.eye(3).expand(2, 3, 3), atol=1e-5, rtol=0
    )
    (disp.mean() + T[:, :3, 3].sum()).backward()
    grads = [p.grad for p in list(depth_net.parameters()) + list(pose_net.parameters())]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)


def test_a_4x4_grid_at_128_pixels() -> None:
    cfg = model_preset("selftof-star", grid=(4, 4))
    images, tof, valid = _inputs(1, 128, 4)
    assert build_depth_net(cfg)(images, tof, valid).shape == (1, 1, 128, 128)


def test_monodepth2_ignores_the_zones() -> None:
    net = build_depth_net(model_preset("monodepth2")).eval()
    images, tof, valid = _inputs(1, 64, 2)
    with torch.no_grad():
        torch.testing.assert_close(net(images, tof, valid), net(images))


def test_tof_changes_the_selftof_prediction() -> None:
    net = build_depth_net(model_preset("selftof", grid=(2, 2))).eval()
    images, tof, valid = _inputs(1, 64, 2)
    with torch.no_grad():
        assert (net(images, tof, valid) - net(images, tof * 2, valid)).abs().max() > 0


def test_bad_inputs_are_refused() -> None:
    net = build_depth_net(model_preset("selftof", grid=(2, 2)))
    images, tof, valid = _inputs(1, 64, 2)
    with pytest.raises(ShapeError, match="multiple of 32"):
        net(torch.rand(1, 3, 48, 64), tof, valid)
    with pytest.raises(ShapeError, match="tof_depth_m must be"):
        net(images, torch.rand(1, 1, 4, 4))
    with pytest.raises(ShapeError, match="takes ToF zones"):
        net(images)


def test_src_T_tgt_inverts_for_an_earlier_source() -> None:
    pose_net = build_pose_net(model_preset("selftof", grid=(2, 2))).eval()
    target, tof_t, valid_t = _inputs(1, 64, 2, seed=1)
    source, tof_s, valid_s = _inputs(1, 64, 2, seed=2)
    with torch.no_grad():
        tgt_T_src = pose_net(source, target, tof_s, tof_t, valid_s, valid_t)
        earlier = pose_net.src_T_tgt(target, source, -2, tof_t, tof_s, valid_t, valid_s)
        src_T_tgt_later = pose_net(target, source, tof_t, tof_s, valid_t, valid_s)
        later = pose_net.src_T_tgt(target, source, 2, tof_t, tof_s, valid_t, valid_s)
    torch.testing.assert_close(earlier, invert_se3(tgt_T_src))
    torch.testing.assert_close(later, src_T_tgt_later)
    with pytest.raises(UsageError):
        pose_net.src_T_tgt(target, source, 0, tof_t, tof_s, valid_t, valid_s)


def test_config_checks_and_round_trips() -> None:
    with pytest.raises(UsageError, match="unknown model preset"):
        model_preset("selftof-plus")
    with pytest.raises(UsageError):
        ModelConfig(tof_encoder="none", fusion="add")
    with pytest.raises(UsageError):
        ModelConfig(tof_encoder="dense", tof_backend="spconv")
    cfg = model_preset("selftof-star", grid=(4, 4))
    assert from_dict(ModelConfig, to_dict(cfg)) == cfg


def _gmacs(net: torch.nn.Module, *args: torch.Tensor) -> float:
    with torch.no_grad(), FlopCounterMode(display=False) as counter:
        net(*args)
    return counter.get_total_flops() / 2e9  # the counter counts 2 FLOPs per multiply-accumulate


def test_selftof_costs_at_most_ten_percent_more_than_monodepth2() -> None:
    # The paper: 2.59 vs 2.38 GMACs at 256x256 with an 8x8 grid (ratio 1.09).
    images, tof, valid = _inputs(1, 256, 8)
    macs = {
        name: _gmacs(build_depth_net(model_preset(name)).eval(), images, tof, valid)
        for name in ("monodepth2", "selftof")
    }
    assert macs["selftof"] / macs["monodepth2"] < 1.1
    assert macs["selftof"] > macs["monodepth2"]


def test_outputs_are_float32_under_bf16_autocast() -> None:
    cfg = model_preset("selftof-star", grid=(2, 2))
    images, tof, valid = _inputs(1, 64, 2)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        disp = build_depth_net(cfg)(images, tof, valid)
        pose = build_pose_net(cfg)(images, images, tof, tof, valid, valid)
    assert disp.dtype == torch.float32 and pose.dtype == torch.float32
