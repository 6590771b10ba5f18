"""Edge-aware smoothness of mean-normalised disparity (SelfToF eq. 4, after Godard et al.)."""

from __future__ import annotations

import torch
from torch import nn

from selftof.geometry import ShapeError

__all__ = ["SmoothnessLoss", "smoothness_loss"]

MEAN_NORM_EPS = 1e-7
"""Guards the division by the mean disparity (Monodepth2's value)."""


def smoothness_loss(disp: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
    """Return mean |dx d*| exp(-mean_c |dx I|) + mean |dy d*| exp(-mean_c |dy I|).

    `disp` (B, 1, H, W), `image` (B, 3, H, W); d* = disp / mean(disp) per image, so shrinking the
    disparity everywhere cannot lower the loss (Wang et al. 2018).
    """
    if disp.dim() != 4 or disp.shape[1] != 1 or image.shape[-2:] != disp.shape[-2:]:
        raise ShapeError(
            f"need disp (B, 1, H, W) and image (B, C, H, W), got {tuple(disp.shape)}, "
            f"{tuple(image.shape)}"
        )
    norm = disp / (disp.mean(dim=(2, 3), keepdim=True) + MEAN_NORM_EPS)
    grad_dx = (norm[..., :, :-1] - norm[..., :, 1:]).abs()
    grad_dy = (norm[..., :-1, :] - norm[..., 1:, :]).abs()
    img_dx = (image[..., :, :-1] - image[..., :, 1:]).abs().mean(dim=1, keepdim=True)
    img_dy = (image[..., :-1, :] - image[..., 1:, :]).abs().mean(dim=1, keepdim=True)
    return (grad_dx * torch.exp(-img_dx)).mean() + (grad_dy * torch.exp(-img_dy)).mean()


class SmoothnessLoss(nn.Module):
    """Module form of `smoothness_loss`."""

    def forward(self, disp: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
        """Return the scalar loss (see `smoothness_loss`)."""
        return smoothness_loss(disp, image)
