"""The full self-supervised objective: w_ph L_ph + w_s L_s + w_dc L_dc (SelfToF eq. 6)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from selftof.geometry import ShapeError, inverse_warp
from selftof.losses.config import LossConfig
from selftof.losses.depth_consistency import depth_consistency_loss
from selftof.losses.photometric import photometric_loss
from selftof.losses.smoothness import smoothness_loss

__all__ = ["LossTerms", "self_supervised_loss"]


@dataclass(frozen=True)
class LossTerms:
    """The weighted total and its unweighted parts (scalars), and the warped sources."""

    total: torch.Tensor
    photometric: torch.Tensor
    smoothness: torch.Tensor
    depth_consistency: torch.Tensor
    warped: tuple[torch.Tensor, ...]
    """Each source warped into the target view, (B, 3, H, W)."""


def self_supervised_loss(
    target: torch.Tensor,
    sources: Sequence[torch.Tensor],
    src_T_tgt: Sequence[torch.Tensor],
    depth_m: torch.Tensor,
    disp: torch.Tensor,
    K: torch.Tensor,
    tof_depth_m: torch.Tensor | None,
    tof_sigma_m: torch.Tensor | None,
    tof_valid: torch.Tensor | None,
    cfg: LossConfig,
    source_used: torch.Tensor | None = None,
) -> LossTerms:
    """Return SelfToF's loss for one target frame and its sources.

    `target` and each source (B, 3, H, W) in [0, 1]; `src_T_tgt` one (B, 4, 4) per source;
    `depth_m` (B, 1, H, W) the MMS-scaled predicted depth (metres); `disp` (B, 1, H, W) the raw
    disparity for the smoothness term; `K` (B, 3, 3) at this resolution; the target's zones
    (B, R, C) for depth consistency (None, or a zero weight, skips it); `source_used` (B, S) bool
    leaves sources out of the photometric term (`photometric_loss`). Computed in float32 with
    autocast off, whatever precision the networks ran in.
    """
    if len(sources) != len(src_T_tgt) or not sources:
        raise ShapeError("need one src_T_tgt per source, and at least one source")
    with torch.autocast(device_type=target.device.type, enabled=False):
        tgt = target.float()
        depth = depth_m.float()
        warped = tuple(
            inverse_warp(src.float(), depth, K.float(), T.float()).image
            for src, T in zip(sources, src_T_tgt, strict=True)
        )
        l_ph = photometric_loss(
            tgt,
            warped,
            [s.float() for s in sources],
            cfg.ssim_weight,
            cfg.auto_mask,
            cfg.min_reprojection,
            source_used,
        )
        l_s = smoothness_loss(disp.float(), tgt)
        zero = depth.sum() * 0.0
        l_dc = zero
        if cfg.depth_consistency_weight > 0 and tof_depth_m is not None:
            if tof_sigma_m is None or tof_valid is None:
                raise ShapeError("depth consistency needs the zones' sigma and validity too")
            l_dc = depth_consistency_loss(
                depth,
                tof_depth_m,
                tof_sigma_m,
                tof_valid,
                cfg.dc_masking,
                cfg.dc_use_sigma,
                cfg.dc_bin_m,
                cfg.dc_max_range_m,
                cfg.dc_min_count,
            )
        total = (
            cfg.photometric_weight * l_ph
            + cfg.smoothness_weight * l_s
            + cfg.depth_consistency_weight * l_dc
        )
    return LossTerms(
        total=total, photometric=l_ph, smoothness=l_s, depth_consistency=l_dc, warped=warped
    )
