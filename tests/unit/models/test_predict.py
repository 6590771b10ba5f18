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


def _residual_star(flip_average: bool) -> torch.nn.Module:
    """A SelfToF* residual net whose head is not at its start (so its output is not symmetric)."""
    import dataclasses

    cfg = dataclasses.replace(
        model_preset("selftof-star", grid=(2, 2)), head="residual", flip_average=flip_average
    )
    torch.manual_seed(1)
    net = build_depth_net(cfg).eval()
    with torch.no_grad():
        net.decoder.head.conv.weight.normal_(0.0, 0.05)
    return net


def test_flip_averaging_is_the_mean_of_the_frame_and_its_mirror() -> None:
    from selftof.models.predict import flip_averaged_disp

    net = _residual_star(flip_average=False)
    images, tof, valid = _inputs()
    tof[:, :, :, 1] *= 1.7  # zones that differ left to right
    valid[1, 0, 0, 0] = False
    mirror = [torch.flip(x, dims=[-1]) for x in (images, tof, valid)]
    with torch.no_grad():
        direct = net(images, tof, valid)
        mirrored = torch.flip(net(*mirror), dims=[-1])
        averaged = flip_averaged_disp(net, images, tof, valid)
        # Mirroring the input mirrors the output: the zones are mirrored with the image.
        torch.testing.assert_close(
            flip_averaged_disp(net, *mirror), torch.flip(averaged, dims=[-1])
        )
        on = metric_depth(net, images, tof, valid, flip_average=True)
    torch.testing.assert_close(averaged, 0.5 * (direct + mirrored))
    assert (direct - mirrored).abs().max() > 1e-4  # the test means something
    torch.testing.assert_close(on.disp, averaged)
    torch.testing.assert_close(mms_scale(on.depth_m, tof, valid).scale, torch.ones(2))


def test_frame_depth_flips_as_the_model_config_says_unless_told() -> None:
    from selftof.models.predict import FrameDepth

    images = (torch.rand(2, 64, 64, 3, generator=torch.Generator().manual_seed(2)) * 255).to(
        torch.uint8
    )
    zones = torch.tensor([[[1.0, 2.0], [1.5, 3.0]]]).repeat(2, 1, 1)
    valid = torch.ones(2, 2, 2, dtype=torch.bool)
    flipping, plain = _residual_star(True), _residual_star(False)
    with torch.no_grad():
        by_config = FrameDepth(flipping)(images, zones, valid)
        told = FrameDepth(plain, flip_average=True)(images, zones, valid)
        off = FrameDepth(flipping, flip_average=False)(images, zones, valid)
        reference = FrameDepth(plain)(images, zones, valid)
    torch.testing.assert_close(by_config, told)
    torch.testing.assert_close(off, reference)
    assert (by_config - reference).abs().max() > 1e-4
