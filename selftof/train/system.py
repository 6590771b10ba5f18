"""The DepthNet and PoseNet together, as one module whose forward is the training objective.

One module (rather than two) so that DistributedDataParallel wraps a single forward that runs
every trainable parameter, and so a checkpoint holds both nets under stable names. The
supervised objective does not use the PoseNet: it is frozen (DDP then ignores it) but kept, so
checkpoints of both objectives hold the same weights and either can start the other. The
supervised_pose objective is the converse: the PoseNet learns ground-truth relative poses (the
simulator writes them) with the DepthNet frozen, so that a fine-tune starts from poses that are
already good. With `pose_source="dataset"` the self-supervised warp takes the recorded camera
poses of each triplet instead of the PoseNet's (which is then frozen, as for the supervised one);
`pose_source="aligned"` takes poses found by alignment before the run, as the same per-triplet
`world_T_cam` (selftof.train.pose_alignment).
"""

from __future__ import annotations

from typing import Any, Literal

import torch
from torch import nn

from selftof.geometry import ShapeError
from selftof.geometry.pose import compose, invert_se3
from selftof.losses.config import LossConfig
from selftof.losses.pose import relative_pose_loss
from selftof.losses.supervised import supervised_depth_loss
from selftof.losses.total import self_supervised_loss
from selftof.models.config import ModelConfig
from selftof.models.depth_net import build_depth_net
from selftof.models.pose_net import build_pose_net
from selftof.models.predict import metric_depth
from selftof.train.config import POSE_SOURCES, PoseSource

__all__ = [
    "OBJECTIVES",
    "SOURCE_OFFSETS",
    "SOURCE_USED",
    "Objective",
    "SelfToFSystem",
    "recorded_source_poses",
]

Objective = Literal["self_supervised", "supervised", "supervised_pose"]
OBJECTIVES: tuple[Objective, ...] = ("self_supervised", "supervised", "supervised_pose")

SOURCE_OFFSETS: tuple[int, int] = (-1, 1)
"""Offsets of the two source frames in a sample's frame order [t-k, t, t+k], relative to t."""
SOURCE_USED = "source_used"
"""The batch key of an optional (B, 2) bool, in SOURCE_OFFSETS order: which sources the
self-supervised photometric term warps (False: a camera motion the images do not pin down,
left out; `selftof.losses.photometric.photometric_loss`). Absent: both."""


class SelfToFSystem(nn.Module):
    """DepthNet + PoseNet; `forward(batch)` returns the loss terms of a batch of triplets."""

    def __init__(
        self,
        model_cfg: ModelConfig,
        loss_cfg: LossConfig,
        objective: Objective = "self_supervised",
        pose_source: PoseSource = "posenet",
    ) -> None:
        super().__init__()
        if objective not in OBJECTIVES:
            raise ValueError(f"unknown objective {objective!r}; choose from {OBJECTIVES}")
        if pose_source not in POSE_SOURCES:
            raise ValueError(f"unknown pose source {pose_source!r}; choose from {POSE_SOURCES}")
        if pose_source != "posenet" and objective != "self_supervised":
            raise ValueError(f"pose_source={pose_source!r} needs the self_supervised objective")
        self.pose_source = pose_source
        self.model_cfg = model_cfg
        self.loss_cfg = loss_cfg
        self.objective = objective
        self.depth_net = build_depth_net(model_cfg)
        self.pose_net = build_pose_net(model_cfg)
        if objective == "supervised" or pose_source != "posenet":
            self.pose_net.requires_grad_(False)
        if objective == "supervised_pose":
            self.depth_net.requires_grad_(False)

    def train(self, mode: bool = True) -> SelfToFSystem:
        """Set training mode; a frozen DepthNet (supervised_pose) stays in eval mode, so its
        BatchNorm statistics are not moved by batches it does not learn from."""
        super().train(mode)
        if self.objective == "supervised_pose":
            self.depth_net.eval()
        return self

    def forward(
        self, batch: dict[str, Any], loss_cfg: LossConfig | None = None
    ) -> dict[str, torch.Tensor]:
        """Return the loss terms: {"total", "photometric", "smoothness", "depth_consistency",
        "no_scale"} self-supervised, {"total", "l1", "no_scale"} supervised, {"total",
        "rotation_rad", "translation_m"} supervised_pose.

        `batch` holds `images` (B, 3, 3, H, W) in frame order [t-k, t, t+k] (supervised: or
        single frames, (B, 1, 3, H, W)), zones
        `tof_depth_m`, `tof_sigma_m` (B, 3, R, C), `tof_valid` (B, 3, R, C), `K` (B, 3, 3) and,
        for the supervised objective, `gt_depth_m` (B, 1, H, W) of the target, 0 where invalid;
        for supervised_pose and pose_source="dataset", `world_T_cam` (B, 3, 4, 4) of the three
        frames (NaN: no pose); optionally `SOURCE_USED`. `loss_cfg` replaces the system's loss
        settings for this call (a validation signal measured with other losses than the run
        trains with).
        """
        images = batch["images"]
        tof = batch["tof_depth_m"].unsqueeze(2)  # (B, 3, 1, R, C)
        valid = batch["tof_valid"].unsqueeze(2)
        if self.objective == "supervised_pose":
            return self._pose_terms(batch, images, tof, valid)
        if self.objective == "supervised":
            # Triplets or single frames (B, 1, 3, H, W): the target is the middle frame.
            mid = images.shape[1] // 2
            depth_m, _, no_scale = metric_depth(
                self.depth_net, images[:, mid], tof[:, mid], valid[:, mid]
            )
            if "gt_depth_m" not in batch:
                raise ShapeError("the supervised objective needs gt_depth_m in every batch")
            l1 = supervised_depth_loss(depth_m, batch["gt_depth_m"])
            return {"total": l1, "l1": l1.detach(), "no_scale": no_scale.float().mean()}
        if images.shape[1] != 3:
            raise ShapeError(
                f"the self-supervised objective needs triplets, got {images.shape[1]} frames"
            )
        target = images[:, 1]
        depth_m, disp, no_scale = metric_depth(self.depth_net, target, tof[:, 1], valid[:, 1])
        sources = [images[:, 1 + off] for off in SOURCE_OFFSETS]
        if self.pose_source != "posenet":
            if "world_T_cam" not in batch:
                raise ShapeError(
                    f"pose_source={self.pose_source!r} needs world_T_cam in every batch"
                )
            poses = recorded_source_poses(batch["world_T_cam"])
        else:
            poses = self.source_poses(images, tof, valid)
        uses_tof = self.model_cfg.uses_tof
        terms = self_supervised_loss(
            target,
            sources,
            poses,
            depth_m,
            disp,
            batch["K"],
            batch["tof_depth_m"][:, 1] if uses_tof else None,
            batch["tof_sigma_m"][:, 1] if uses_tof else None,
            batch["tof_valid"][:, 1] if uses_tof else None,
            self.loss_cfg if loss_cfg is None else loss_cfg,
            batch.get(SOURCE_USED),
        )
        return {
            "total": terms.total,
            "photometric": terms.photometric.detach(),
            "smoothness": terms.smoothness.detach(),
            "depth_consistency": terms.depth_consistency.detach(),
            "no_scale": no_scale.float().mean(),
        }

    def source_poses(
        self, images: torch.Tensor, tof: torch.Tensor, valid: torch.Tensor
    ) -> list[torch.Tensor]:
        """Return src_T_tgt (B, 4, 4) of each source of triplets `images` (B, 3, 3, H, W), in
        SOURCE_OFFSETS order, from the PoseNet with the zones `tof`, `valid` (B, 3, 1, R, C)."""
        return [
            self.pose_net.src_T_tgt(
                images[:, 1],
                images[:, 1 + off],
                off,
                tof[:, 1],
                tof[:, 1 + off],
                valid[:, 1],
                valid[:, 1 + off],
            )
            for off in SOURCE_OFFSETS
        ]

    def _pose_terms(
        self,
        batch: dict[str, Any],
        images: torch.Tensor,
        tof: torch.Tensor,
        valid: torch.Tensor,
    ) -> dict[str, torch.Tensor]:
        """The supervised_pose objective: both source pairs of each triplet against the truth."""
        if images.shape[1] != 3 or "world_T_cam" not in batch:
            raise ShapeError("the supervised_pose objective needs triplets with world_T_cam")
        world_T_cam = batch["world_T_cam"].double()  # relative poses of large coordinates
        preds = self.source_poses(images, tof, valid)
        truths = _relative_poses(world_T_cam)
        terms = relative_pose_loss(
            torch.cat(preds), torch.cat(truths), self.loss_cfg.pose_translation_weight
        )
        return {
            "total": terms.total,
            "rotation_rad": terms.rotation_rad.detach(),
            "translation_m": terms.translation_m.detach(),
        }


def _relative_poses(world_T_cam: torch.Tensor) -> list[torch.Tensor]:
    """Return float32 src_T_tgt (B, 4, 4) of each source, in SOURCE_OFFSETS order, from the
    triplets' float64 `world_T_cam` (B, 3, 4, 4) (composed in float64: large coordinates)."""
    return [
        compose(invert_se3(world_T_cam[:, 1 + off]), world_T_cam[:, 1]).float()
        for off in SOURCE_OFFSETS
    ]


def recorded_source_poses(world_T_cam: torch.Tensor) -> list[torch.Tensor]:
    """Return src_T_tgt (B, 4, 4) of each source from the recorded poses of the triplets'
    frames (B, 3, 4, 4); refuse a triplet with a frame that has no pose (NaN)."""
    if world_T_cam.ndim != 4 or world_T_cam.shape[1:] != (3, 4, 4):
        raise ShapeError(f"world_T_cam must be (B, 3, 4, 4), got {tuple(world_T_cam.shape)}")
    missing = ~torch.isfinite(world_T_cam).flatten(1).all(dim=1)
    if bool(missing.any()):
        raise ShapeError(
            f"{int(missing.sum())} of {len(missing)} triplets in a batch have a frame without a "
            "camera pose, which pose_source=dataset warps with; ingest a log whose pose topic "
            "covers every camera frame, or train with pose_source=posenet"
        )
    return _relative_poses(world_T_cam.double())
