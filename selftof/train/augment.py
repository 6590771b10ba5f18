"""Training-time augmentation of dataset samples (interface: selftof.data.dataset items).

Every augmentation acts on a whole sample (all its frames) at once, so the frames stay
consistent with each other, with the zones and with the intrinsics.
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from selftof.evaluation.holdout import HoldoutConfig, hidden_zones

__all__ = [
    "drop_zones",
    "fixed_mask_generator",
    "hflip_sample",
    "photometric",
    "reserved_zones",
    "withhold_reserved_zones",
]

BRIGHTNESS = (0.75, 1.3)
"""Range of the image gain of the colour jitter."""
CONTRAST = (0.75, 1.3)
"""Range of the contrast factor (about each frame's mean)."""
SATURATION = (0.7, 1.3)
"""Range of the saturation factor (0: grey)."""
CHANNEL_GAIN = (0.9, 1.1)
"""Range of each colour channel's gain (a white balance unlike the simulator's)."""
GAMMA = (0.8, 1.25)
"""Range of the gamma the intensities are raised to."""
BLUR_P, BLUR_SIGMA_PX = 0.3, (0.4, 1.4)
"""Probability and sigma range of a Gaussian blur (defocus, motion)."""
NOISE_P, NOISE_STD = 0.5, (0.0, 0.03)
"""Probability and range of the standard deviation of additive Gaussian sensor noise."""
JPEG_P, JPEG_QUALITY = 0.3, (30, 90)
"""Probability and quality range of a JPEG round trip."""


def _uniform(gen: torch.Generator, bounds: tuple[float, float]) -> float:
    return bounds[0] + (bounds[1] - bounds[0]) * float(torch.rand((), generator=gen))


def _gaussian_blur(images: torch.Tensor, sigma_px: float) -> torch.Tensor:
    radius = max(1, math.ceil(2.5 * sigma_px))
    x = torch.arange(-radius, radius + 1, dtype=images.dtype)
    kernel = torch.exp(-0.5 * (x / sigma_px) ** 2)
    kernel = kernel / kernel.sum()
    channels = images.shape[1]
    out = F.pad(images, (radius, radius, radius, radius), mode="replicate")
    out = F.conv2d(out, kernel.view(1, 1, 1, -1).repeat(channels, 1, 1, 1), groups=channels)
    return F.conv2d(out, kernel.view(1, 1, -1, 1).repeat(channels, 1, 1, 1), groups=channels)


def _jpeg(images: torch.Tensor, quality: int) -> torch.Tensor:
    out = []
    for frame in images:
        rgb = (frame.permute(1, 2, 0).clamp(0, 1) * 255.0).round().to(torch.uint8).numpy()
        ok, data = cv2.imencode(
            ".jpg", np.ascontiguousarray(rgb), [cv2.IMWRITE_JPEG_QUALITY, quality]
        )
        if not ok:  # pragma: no cover - OpenCV encodes any uint8 image
            return images
        decoded = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
        out.append(torch.from_numpy(decoded).permute(2, 0, 1).float() / 255.0)
    return torch.stack(out)


def photometric(sample: dict[str, Any], generator: torch.Generator) -> dict[str, Any]:
    """Change a sample's images as a different camera would see the same scene.

    Colour jitter (gain, contrast, saturation, per-channel gain, gamma), then with some
    probability a Gaussian blur, sensor noise and a JPEG round trip (ranges: the module's
    constants). The same settings for every frame of the sample (the noise itself is drawn per
    pixel); geometry, zones and ground truth are untouched. Images stay in [0, 1].
    """
    images = sample["images"].float()  # (N, 3, H, W)
    gain = _uniform(generator, BRIGHTNESS)
    contrast = _uniform(generator, CONTRAST)
    saturation = _uniform(generator, SATURATION)
    channel = torch.tensor([_uniform(generator, CHANNEL_GAIN) for _ in range(3)])
    gamma = _uniform(generator, GAMMA)
    out = images * gain * channel.view(1, 3, 1, 1)
    mean = out.mean(dim=(1, 2, 3), keepdim=True)
    out = (out - mean) * contrast + mean
    grey = out.mean(dim=1, keepdim=True)
    out = (out - grey) * saturation + grey
    out = out.clamp(0.0, 1.0).pow(gamma)
    if float(torch.rand((), generator=generator)) < BLUR_P:
        out = _gaussian_blur(out, _uniform(generator, BLUR_SIGMA_PX))
    if float(torch.rand((), generator=generator)) < NOISE_P:
        std = _uniform(generator, NOISE_STD)
        out = out + std * torch.randn(out.shape, generator=generator)
    out = out.clamp(0.0, 1.0)
    if float(torch.rand((), generator=generator)) < JPEG_P:
        out = _jpeg(out, round(_uniform(generator, JPEG_QUALITY)))
    result = dict(sample)
    result["images"] = out.to(sample["images"].dtype)
    return result


def hflip_sample(sample: dict[str, Any]) -> dict[str, Any]:
    """Mirror a sample left-right: images, zones (columns), ground truth, intrinsics and poses.

    With pixel centres at integer x, a mirrored pixel x maps to W - 1 - x, so cx becomes W - 1 - cx.
    A camera pose world_T_cam becomes world_T_cam @ S with S = diag(-1, 1, 1, 1) (the mirrored
    camera's x axis flipped), so every relative pose src_T_tgt becomes S src_T_tgt S: a proper
    rigid motion again, the one the mirrored frames show.
    """
    out = dict(sample)
    out["images"] = sample["images"].flip(-1)
    for key in ("tof_depth_m", "tof_sigma_m", "tof_valid"):
        if key in sample:
            out[key] = sample[key].flip(-1)
    if "gt_depth_m" in sample:
        out["gt_depth_m"] = sample["gt_depth_m"].flip(-1)
    if "world_T_cam" in sample:
        mirror = torch.ones(4, dtype=sample["world_T_cam"].dtype)
        mirror[0] = -1.0
        out["world_T_cam"] = sample["world_T_cam"] * mirror  # right-multiplied by diag(mirror)
    k = sample["K"].clone()
    width = sample["images"].shape[-1]
    k[0, 2] = (width - 1) - k[0, 2]
    out["K"] = k
    return out


def fixed_mask_generator(seed: int, index: int) -> torch.Generator:
    """Return the generator of sample `index`'s drop mask when it stays the same all run.

    Seeded by (seed, index) alone, never the epoch: the published code's sparsity training draws
    one mask per sample (`TrainConfig.drop_mask = "fixed"`).
    """
    return torch.Generator().manual_seed(seed * 10_000_019 + index + 1)


def drop_zones(sample: dict[str, Any], rate: float, generator: torch.Generator) -> dict[str, Any]:
    """Invalidate a random `rate` of the zones, with one mask for every frame of the sample.

    As in the paper's sparsity experiments: each zone is dropped with probability `rate`; a mask
    that would drop every zone is drawn again (at most a few times, then one zone is kept).
    """
    if rate <= 0.0:
        return sample
    grid = sample["tof_valid"].shape[-2:]
    keep = torch.rand(grid, generator=generator) >= rate
    for _ in range(16):
        if keep.any():
            break
        keep = torch.rand(grid, generator=generator) >= rate
    if not keep.any():
        flat = keep.view(-1)
        flat[int(torch.randint(flat.numel(), (1,), generator=generator))] = True
    return _keep_zones(sample, keep)


def _keep_zones(sample: dict[str, Any], keep: torch.Tensor) -> dict[str, Any]:
    """Return `sample` with only the zones `keep` (broadcast over its frames) valid: the others
    invalid, their depth and sigma 0."""
    out = dict(sample)
    out["tof_valid"] = sample["tof_valid"] & keep
    for key in ("tof_depth_m", "tof_sigma_m"):
        if key in sample:
            out[key] = torch.where(keep, sample[key], torch.zeros_like(sample[key]))
    return out


def reserved_zones(
    tof_valid: torch.Tensor, frame_rows: torch.Tensor, cfg: HoldoutConfig | None = None
) -> torch.Tensor:
    """Return (..., R, C) bool the zones the zone hold-out hides of frames `tof_valid`
    (..., R, C) with dataset rows `frame_rows` (...): `hidden_zones` with the hold-out's share
    and seed (`HoldoutConfig`, `selftof evaluate`'s defaults), keyed by each frame's row, so a
    frame reserves the same zones wherever it appears and whichever split it is in."""
    cfg = cfg or HoldoutConfig()
    grid = tof_valid.shape[-2:]
    valid = tof_valid.detach().cpu().numpy().reshape(-1, *grid)
    rows = frame_rows.detach().cpu().numpy().reshape(-1)
    hidden = hidden_zones(valid, rows, cfg.share, cfg.seed)
    return torch.from_numpy(hidden).reshape(tof_valid.shape).to(tof_valid.device)


def withhold_reserved_zones(sample: dict[str, Any]) -> dict[str, Any]:
    """Invalidate, in every frame of a sample, the zones the zone hold-out hides
    (`reserved_zones`; the sample needs `frame_rows`), so training neither shows them to the
    network nor compares its depth with them, and the hold-out on these frames stays a test."""
    if "frame_rows" not in sample:
        raise KeyError("withholding the hold-out's zones needs each sample's frame_rows")
    return _keep_zones(sample, ~reserved_zones(sample["tof_valid"], sample["frame_rows"]))
