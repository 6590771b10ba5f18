"""Photometric reconstruction loss: 0.85 (1 - SSIM) / 2 + 0.15 |I_t - I_s->t| (SelfToF eq. 3).

SSIM as Monodepth2 computes it: 3x3 average pooling after reflection padding by 1, C1 = 0.01^2,
C2 = 0.03^2, the dissimilarity (1 - SSIM) / 2 clamped to [0, 1]. The published SelfToF sums the
per-source mean errors at one scale, with neither auto-masking nor the per-pixel minimum over
sources; both Monodepth2 options are here behind flags.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from selftof.geometry import ShapeError

__all__ = [
    "SSIM_C1",
    "SSIM_C2",
    "PhotometricLoss",
    "dssim",
    "photometric_error",
    "photometric_loss",
    "ssim",
]

SSIM_C1 = 0.01**2
"""SSIM's luminance stabiliser for [0, 1] images, (K1 L)^2 with K1 = 0.01 (Wang et al. 2004)."""
SSIM_C2 = 0.03**2
"""SSIM's contrast stabiliser, (K2 L)^2 with K2 = 0.03."""


def ssim(
    x: torch.Tensor, y: torch.Tensor, c1: float = SSIM_C1, c2: float = SSIM_C2
) -> torch.Tensor:
    """Return the per-pixel SSIM index (B, C, H, W) of two images (B, C, H, W) over 3x3 windows."""
    if x.shape != y.shape or x.dim() != 4:
        raise ShapeError(
            f"ssim needs two (B, C, H, W) images, got {tuple(x.shape)}, {tuple(y.shape)}"
        )
    x = F.pad(x, (1, 1, 1, 1), mode="reflect")
    y = F.pad(y, (1, 1, 1, 1), mode="reflect")
    mu_x = F.avg_pool2d(x, 3, 1)
    mu_y = F.avg_pool2d(y, 3, 1)
    var_x = F.avg_pool2d(x * x, 3, 1) - mu_x * mu_x
    var_y = F.avg_pool2d(y * y, 3, 1) - mu_y * mu_y
    cov_xy = F.avg_pool2d(x * y, 3, 1) - mu_x * mu_y
    num = (2 * mu_x * mu_y + c1) * (2 * cov_xy + c2)
    den = (mu_x * mu_x + mu_y * mu_y + c1) * (var_x + var_y + c2)
    return num / den


def dssim(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Return the structural dissimilarity (1 - SSIM) / 2 clamped to [0, 1], (B, C, H, W)."""
    return ((1.0 - ssim(x, y)) / 2.0).clamp(0.0, 1.0)


def photometric_error(
    pred: torch.Tensor, target: torch.Tensor, ssim_weight: float = 0.85
) -> torch.Tensor:
    """Return the per-pixel error (B, 1, H, W): a DSSIM + (1 - a) L1, each a channel mean."""
    l1 = (pred - target).abs().mean(dim=1, keepdim=True)
    if ssim_weight == 0.0:
        return l1
    return ssim_weight * dssim(pred, target).mean(dim=1, keepdim=True) + (1.0 - ssim_weight) * l1


def photometric_loss(
    target: torch.Tensor,
    warped: Sequence[torch.Tensor],
    sources: Sequence[torch.Tensor] | None = None,
    ssim_weight: float = 0.85,
    auto_mask: bool = False,
    min_reprojection: bool = False,
    source_used: torch.Tensor | None = None,
) -> torch.Tensor:
    """Return the scalar photometric loss of the warped sources (each (B, 3, H, W)) vs target.

    Default (published SelfToF): the sum over sources of each one's mean error. With
    `min_reprojection`, the mean over pixels of the minimum error over sources. With `auto_mask`
    (needs the unwarped `sources`), each pixel's error is capped by the unwarped sources' smallest
    error, which removes the gradient wherever not moving explains the pixel better (Monodepth2's
    auto-masking: static camera, objects moving with it, textureless areas).

    `source_used` (B, S) bool leaves out the sources of each sample it marks False (a camera
    motion the images do not pin down): a sample's sum over sources becomes S times the mean
    over its used ones, and its per-pixel minimum is taken over them, so a sample with one used
    source weighs as much as one with all. Every sample needs at least one; None: all used.
    """
    if not warped:
        raise ShapeError("photometric_loss needs at least one warped source")
    errors = torch.cat([photometric_error(w, target, ssim_weight) for w in warped], dim=1)
    used: torch.Tensor | None = None
    if source_used is not None:
        if source_used.shape != errors.shape[:2]:
            raise ShapeError(
                f"source_used must be (B, S) = {tuple(errors.shape[:2])}, got "
                f"{tuple(source_used.shape)}"
            )
        used = source_used.to(device=errors.device, dtype=torch.bool)
        if not bool(used.any(dim=1).all()):
            raise ShapeError("source_used leaves a sample without any source")
        if bool(used.all()):
            used = None  # the same loss as without, to the bit
    identity: torch.Tensor | None = None
    if auto_mask:
        if sources is None or len(sources) != len(warped):
            raise ShapeError("auto_mask needs the unwarped source of every warped one")
        identity = torch.cat([photometric_error(s, target, ssim_weight) for s in sources], dim=1)
        identity = identity.min(dim=1, keepdim=True).values.detach()
    if min_reprojection:
        candidates = (
            errors if used is None else errors.masked_fill(~used[:, :, None, None], torch.inf)
        )
        per_pixel = candidates.min(dim=1, keepdim=True).values
        if identity is not None:
            per_pixel = torch.minimum(per_pixel, identity)
        return per_pixel.mean()
    if identity is not None:
        errors = torch.minimum(errors, identity)
    if used is None:
        return errors.mean(dim=(0, 2, 3)).sum()
    weight = used.float()
    per_source = errors.mean(dim=(2, 3)) * weight  # (B, S); a left-out source adds 0
    count = float(errors.shape[1])
    return (per_source.sum(dim=1) * count / weight.sum(dim=1)).mean()


class PhotometricLoss(nn.Module):
    """Module form of `photometric_loss` with its switches fixed."""

    def __init__(
        self, ssim_weight: float = 0.85, auto_mask: bool = False, min_reprojection: bool = False
    ) -> None:
        super().__init__()
        self.ssim_weight = ssim_weight
        self.auto_mask = auto_mask
        self.min_reprojection = min_reprojection

    def forward(
        self,
        target: torch.Tensor,
        warped: Sequence[torch.Tensor],
        sources: Sequence[torch.Tensor] | None = None,
        source_used: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Return the scalar loss (see `photometric_loss`)."""
        return photometric_loss(
            target,
            warped,
            sources,
            self.ssim_weight,
            self.auto_mask,
            self.min_reprojection,
            source_used,
        )
