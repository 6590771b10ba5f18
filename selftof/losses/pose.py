"""Supervised relative-pose loss: the PoseNet against ground-truth camera motion.

For a predicted and a true src_T_tgt (4x4), the rotation term is the angle of R_pred^T R_gt,
taken from the chord ||R_pred - R_gt||_F = 2 sqrt(2) sin(theta / 2) ~ sqrt(2) theta (smooth,
no arccos at 0), and the translation term the Euclidean error of t in metres. Both are means
over the pairs whose true pose is finite (a frame without a pose gives NaN).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from selftof.geometry import ShapeError

__all__ = ["PoseLossTerms", "relative_pose_loss"]

SQRT_EPS = 1e-12
"""Added under the square roots: a finite gradient at zero error."""


@dataclass(frozen=True)
class PoseLossTerms:
    """The loss and its two parts (means over the pairs that have a true pose)."""

    total: torch.Tensor
    rotation_rad: torch.Tensor
    translation_m: torch.Tensor


def relative_pose_loss(
    pred_src_T_tgt: torch.Tensor, gt_src_T_tgt: torch.Tensor, translation_weight: float = 1.0
) -> PoseLossTerms:
    """Return rotation (rad) + translation_weight * translation (m) error of (B, 4, 4) poses.

    Pairs whose true pose has a NaN are left out; with none left the loss is 0, still attached
    to the graph. Computed in float32.
    """
    if pred_src_T_tgt.shape != gt_src_T_tgt.shape or pred_src_T_tgt.shape[-2:] != (4, 4):
        raise ShapeError(
            f"poses must both be (B, 4, 4), got {tuple(pred_src_T_tgt.shape)} and "
            f"{tuple(gt_src_T_tgt.shape)}"
        )
    pred = pred_src_T_tgt.float()
    gt = gt_src_T_tgt.to(pred.dtype)
    known = torch.isfinite(gt).flatten(1).all(dim=1)
    gt = torch.where(known[:, None, None], gt, torch.eye(4, dtype=pred.dtype, device=pred.device))
    chord_sq = ((pred[:, :3, :3] - gt[:, :3, :3]) ** 2).sum(dim=(1, 2))
    rotation = torch.sqrt(chord_sq + SQRT_EPS) / (2.0**0.5)
    translation = torch.sqrt(((pred[:, :3, 3] - gt[:, :3, 3]) ** 2).sum(dim=1) + SQRT_EPS)
    weight = known.to(pred.dtype)
    count = weight.sum().clamp_min(1.0)
    rotation_rad = (rotation * weight).sum() / count
    translation_m = (translation * weight).sum() / count
    return PoseLossTerms(
        rotation_rad + translation_weight * translation_m, rotation_rad, translation_m
    )
