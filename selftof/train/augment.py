"""Training-time augmentation of dataset samples (interface: selftof.data.dataset items).

Both augmentations act on a whole sample (all three frames) at once, so the frames stay
consistent with each other, with the zones and with the intrinsics.
"""

from __future__ import annotations

from typing import Any

import torch

__all__ = ["drop_zones", "hflip_sample"]


def hflip_sample(sample: dict[str, Any]) -> dict[str, Any]:
    """Mirror a sample left-right: images, zones (columns), ground truth and intrinsics.

    With pixel centres at integer x, a mirrored pixel x maps to W - 1 - x, so cx becomes W - 1 - cx.
    """
    out = dict(sample)
    out["images"] = sample["images"].flip(-1)
    for key in ("tof_depth_m", "tof_sigma_m", "tof_valid"):
        if key in sample:
            out[key] = sample[key].flip(-1)
    if "gt_depth_m" in sample:
        out["gt_depth_m"] = sample["gt_depth_m"].flip(-1)
    k = sample["K"].clone()
    width = sample["images"].shape[-1]
    k[0, 2] = (width - 1) - k[0, 2]
    out["K"] = k
    return out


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
    out = dict(sample)
    out["tof_valid"] = sample["tof_valid"] & keep
    out["tof_depth_m"] = torch.where(
        keep, sample["tof_depth_m"], torch.zeros_like(sample["tof_depth_m"])
    )
    if "tof_sigma_m" in sample:
        out["tof_sigma_m"] = torch.where(
            keep, sample["tof_sigma_m"], torch.zeros_like(sample["tof_sigma_m"])
        )
    return out
