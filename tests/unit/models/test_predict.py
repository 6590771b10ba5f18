"""Metric depth from a DepthNet: the mapping plus MMS / MS / none."""

from __future__ import annotations

import torch

from selftof.geometry import mms_scale
from selftof.models import build_depth_net, metric_depth, model_preset


def _inputs(batch: int = 2):
    gen = torch.Generator().manual_seed(0)
    images = torch.rand(batch, 3, 64, 64, generator=gen)
    tof = 0.5 + 3.0 * torch.rand(batch, 1, 2, 2, generator=gen)
    return images, tof, torch.ones(batch, 1, 2, 2, dtype=torch.bool)


def test_mms_makes_the_zones_agree_with_the_depth() -> None:
    net = build_depth_net(model_preset("selftof", grid=(2, 2))).eval()
    images, tof, valid = _inputs()
    with torch.no_grad():
        out = metric_depth(net, images, tof, valid)
    assert not out.no_scale.any()
    # Scaled once, the depth needs no further scale.
    torch.testing.assert_close(mms_scale(out.depth_m, tof, valid).scale, torch.ones(2))
    torch.testing.assert_close(out.disp, net(images, tof, valid))


def test_a_frame_without_zones_borrows_the_batch_median_scale() -> None:
    net = build_depth_net(model_preset("selftof-star", grid=(2, 2))).eval()
    images, tof, valid = _inputs(3)
    valid[2] = False
    with torch.no_grad():
        out = metric_depth(net, images, tof, valid)
        relative = net.disp_to_depth(net(images, tof, valid))
    assert out.no_scale.tolist() == [False, False, True]
    scales = (out.depth_m / relative).flatten(1).mean(1)
    torch.testing.assert_close(scales[2], torch.median(scales[:2]))
    with torch.no_grad():
        fixed = metric_depth(net, images, tof, valid, fallback_scale=1.0)
    torch.testing.assert_close(fixed.depth_m[2], relative[2])


def test_monodepth2_depth_is_not_scaled_and_says_so() -> None:
    net = build_depth_net(model_preset("monodepth2")).eval()
    images, tof, valid = _inputs()
    with torch.no_grad():
        out = metric_depth(net, images, tof, valid)
        torch.testing.assert_close(out.depth_m, net.disp_to_depth(net(images)))
    assert out.no_scale.all()
