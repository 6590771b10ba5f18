"""The residual head: the untrained net is its base upsampling, it learns, and it is bounded."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from selftof.config import apply_overrides, from_dict, to_dict
from selftof.errors import UsageError
from selftof.evaluation.baselines import BaselineConfig, upsample_zones
from selftof.geometry import bilinear_zones, guided_zones
from selftof.models import ModelConfig, build_depth_net, metric_depth, model_preset
from selftof.train.config import train_preset

SIZE = 64
GRID = 8


def _inputs(batch: int = 2, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Return images from uint8 (as the dataset gives them), zones with invalid ones, valid."""
    gen = torch.Generator().manual_seed(seed)
    images = torch.randint(0, 256, (batch, 3, SIZE, SIZE), generator=gen).float() / 255.0
    tof = 0.5 + 3.0 * torch.rand(batch, 1, GRID, GRID, generator=gen)
    valid = torch.rand(batch, 1, GRID, GRID, generator=gen) > 0.3
    return images, torch.where(valid, tof, torch.zeros_like(tof)), valid


def _baseline(
    method: str,
    image: torch.Tensor,
    tof: torch.Tensor,
    valid: torch.Tensor,
    radius: int,
    guide_range: float = 1.0,
):
    rgb = (image.permute(1, 2, 0) * 255.0).round().to(torch.uint8).numpy()
    # The baseline's eps is in [0, 1] guide units: a guide scaled by g needs eps / g^2.
    cfg = BaselineConfig(guided_radius_px=radius, guided_eps=1.0 / guide_range**2)
    return upsample_zones(method, tof[0].numpy(), valid[0].numpy(), rgb, cfg)


@pytest.mark.parametrize("preset", ["selftof", "selftof-star"])
@pytest.mark.parametrize(
    ("base", "guide_range"), [("bilinear", 255.0), ("guided", 255.0), ("guided", 1.0)]
)
def test_the_untrained_net_outputs_exactly_its_base(
    preset: str, base: str, guide_range: float
) -> None:
    net = build_depth_net(
        model_preset(preset, head="residual", residual_base=base, residual_guide_range=guide_range)
    )
    images, tof, valid = _inputs()
    for mode in (net.train, net.eval):
        mode()
        with torch.no_grad():
            depth = net.disp_to_depth(net(images, tof, valid))
        if base == "bilinear":
            expected = bilinear_zones(tof, valid, (SIZE, SIZE))
        else:
            expected = guided_zones(tof, valid, images, net.guided_radius(SIZE), 1.0, guide_range)
        torch.testing.assert_close(depth, expected, rtol=1e-5, atol=0)
    # And the same numbers as the evaluation's baseline rows (numpy, OpenCV).
    radius = net.guided_radius(SIZE)
    for i in range(images.shape[0]):
        reference = _baseline(base, images[i], tof[i], valid[i], radius, guide_range)
        if base == "bilinear":
            np.testing.assert_allclose(depth[i, 0].numpy(), reference, rtol=2e-5)
        else:  # compared as the filtered inverse depth (see the geometry tests)
            atol = 1e-4 / float(tof[i][valid[i]].min())
            np.testing.assert_allclose(1 / depth[i, 0].numpy(), 1 / reference, atol=atol, rtol=0)


def test_the_guided_radius_scales_with_the_input_height() -> None:
    net = build_depth_net(model_preset("selftof", head="residual", residual_base="guided"))
    assert [net.guided_radius(h) for h in (256, 128, 64, 16)] == [10, 5, 2, 1]


def test_uniform_zones_give_metric_depth_equal_to_the_zones() -> None:
    net = build_depth_net(model_preset("selftof", head="residual")).eval()
    images, _, _ = _inputs(batch=1)
    tof = torch.full((1, 1, GRID, GRID), 2.5)
    with torch.no_grad():
        result = metric_depth(net, images, tof, tof > 0)
    torch.testing.assert_close(result.depth_m, torch.full((1, 1, SIZE, SIZE), 2.5))
    assert not result.no_scale.any()


def test_gradients_reach_the_head_then_the_whole_net() -> None:
    net = build_depth_net(model_preset("selftof", head="residual"))
    images, tof, valid = _inputs()
    target = 1.5 * bilinear_zones(tof, valid, (SIZE, SIZE))

    def loss() -> torch.Tensor:
        return (net.disp_to_depth(net(images, tof, valid)) - target).abs().mean()

    loss().backward()
    head = net.decoder.head.conv
    assert head.weight.grad is not None and head.weight.grad.abs().sum() > 0
    assert head.bias is not None and head.bias.grad is not None and head.bias.grad.abs() > 0
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-3)
    before = float(loss().detach())
    optimizer.step()
    optimizer.zero_grad()
    loss().backward()
    encoder_grad = net.encoder.conv1.weight.grad
    assert encoder_grad is not None and encoder_grad.abs().sum() > 0
    assert float(loss().detach()) < before


def test_the_correction_is_bounded() -> None:
    net = build_depth_net(model_preset("selftof", head="residual", residual_max_log=0.5)).eval()
    images, tof, valid = _inputs()
    base = bilinear_zones(tof, valid, (SIZE, SIZE))
    for bias in (50.0, -50.0):
        with torch.no_grad():
            assert net.decoder.head.conv.bias is not None
            net.decoder.head.conv.bias.fill_(bias)
            ratio = net.disp_to_depth(net(images, tof, valid)) / base
        expected = torch.full_like(ratio, float(np.exp(0.5 if bias > 0 else -0.5)))
        torch.testing.assert_close(ratio, expected, rtol=1e-4, atol=0)


def test_both_heads_share_parameter_names_and_absolute_is_unchanged() -> None:
    absolute = build_depth_net(model_preset("selftof"))
    residual = build_depth_net(model_preset("selftof", head="residual"))
    assert absolute.state_dict().keys() == residual.state_dict().keys()
    # The absolute head's sigmoid output is what it was: loading its weights into a fresh
    # absolute net reproduces it.
    images, tof, valid = _inputs()
    twin = build_depth_net(model_preset("selftof"))
    twin.load_state_dict(absolute.state_dict())
    with torch.no_grad():
        torch.testing.assert_close(
            twin.eval()(images, tof, valid), absolute.eval()(images, tof, valid)
        )


def test_float32_under_bf16_autocast() -> None:
    net = build_depth_net(model_preset("selftof-star", head="residual", residual_base="guided"))
    images, tof, valid = _inputs(batch=1)
    with torch.autocast("cpu", dtype=torch.bfloat16), torch.no_grad():
        disp = net.eval()(images, tof, valid)
    assert disp.dtype == torch.float32


def test_config_fields_checks_overrides_and_old_configs() -> None:
    with pytest.raises(UsageError, match="ToF encoder"):
        model_preset("monodepth2", head="residual")
    with pytest.raises(UsageError, match="residual_max_log"):
        ModelConfig(head="residual", residual_max_log=0.0)
    with pytest.raises(UsageError, match="not one of"):
        apply_overrides(train_preset("cpu"), ["model.head=relative"])
    cfg = apply_overrides(
        train_preset("cpu"), ["model.head=residual", "model.residual_base=guided"]
    )
    assert cfg.model.head == "residual" and cfg.model.residual_base == "guided"
    # A config saved before the residual head existed loads as the absolute head.
    old = to_dict(model_preset("selftof-star"))
    for key in [k for k in old if k.startswith(("head", "residual_"))]:
        del old[key]
    loaded = from_dict(ModelConfig, old)
    assert loaded.head == "absolute" and loaded == model_preset("selftof-star")
    for preset in ("selftof", "selftof-star", "monodepth2"):
        assert model_preset(preset).head == "absolute"


@pytest.mark.parametrize("share", [0.5, 0.9])
def test_the_untrained_blend_is_the_geometric_mean_of_its_two_bases(share: float) -> None:
    net = build_depth_net(
        model_preset(
            "selftof-star",
            head="residual",
            residual_base="blend",
            residual_guide_range=1.0,
            residual_blend_start=share,
        )
    ).eval()
    images, tof, valid = _inputs()
    with torch.no_grad():
        depth = net.disp_to_depth(net(images, tof, valid))
    guided = guided_zones(tof, valid, images, net.guided_radius(SIZE), 1.0, 1.0)
    bilinear = bilinear_zones(tof, valid, (SIZE, SIZE))
    torch.testing.assert_close(depth, guided**share * bilinear ** (1 - share), rtol=1e-5, atol=0)
    # The two bases differ here, so the share shows: the blend is neither of them.
    assert not torch.allclose(depth, guided, rtol=1e-3) and not torch.allclose(depth, bilinear)


def test_the_blend_gate_learns_and_only_the_blend_has_one() -> None:
    blend = build_depth_net(model_preset("selftof-star", head="residual", residual_base="blend"))
    guided = build_depth_net(model_preset("selftof-star", head="residual", residual_base="guided"))
    extra = set(blend.state_dict()) - set(guided.state_dict())
    assert extra == {"decoder.gate.conv.weight", "decoder.gate.conv.bias"}
    images, tof, valid = _inputs()
    blend.disp_to_depth(blend(images, tof, valid)).mean().backward()
    gate = blend.decoder.gate
    assert gate is not None and gate.conv.weight.grad is not None
    assert gate.conv.weight.grad.abs().sum() > 0
    with pytest.raises(UsageError, match="residual_blend_start"):
        ModelConfig(head="residual", residual_base="blend", residual_blend_start=1.0)
