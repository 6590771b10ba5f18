"""Validation during training: depth against ground truth, or the PoseNet against true poses,
and the ground-truth-free signals a keep-best run chooses by (`selftof.train.selection`)."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader

from selftof.evaluation.metrics import depth_metrics, mean_metrics
from selftof.evaluation.pose import pose_errors
from selftof.models.predict import metric_depth
from selftof.train.batches import to_device
from selftof.train.config import TrainConfig
from selftof.train.selection import BestKeeper, SignalPoint
from selftof.train.system import SOURCE_OFFSETS, SelfToFSystem

__all__ = ["final_validation", "signal_values", "validate", "validate_pose"]


def validate(
    system: SelfToFSystem,
    loader: DataLoader[dict[str, Any]],
    cfg: TrainConfig,
    device: torch.device,
    autocast: torch.dtype | None,
) -> dict[str, float] | None:
    """Evaluate the MMS-scaled depth of the target frames against ground truth (scale-aware);
    for supervised_pose, the PoseNet's relative poses against the true ones."""
    if cfg.objective == "supervised_pose":
        return validate_pose(system, loader, cfg, device, autocast)
    rows: list[dict[str, float] | None] = []
    system.eval()
    with torch.no_grad():
        for batch in loader:
            if "gt_depth_m" not in batch:
                return None
            batch = to_device(batch, device, (cfg.height, cfg.width), False)
            mid = batch["images"].shape[1] // 2  # triplets or single frames
            target = batch["images"][:, mid]
            zones = batch["tof_depth_m"][:, mid : mid + 1]
            valid = batch["tof_valid"][:, mid : mid + 1]
            with torch.autocast(
                device.type, dtype=autocast or torch.float32, enabled=bool(autocast)
            ):
                depth_m, _, _ = metric_depth(system.depth_net, target, zones, valid)
            gt = batch["gt_depth_m"].float().cpu().numpy()
            pred = depth_m.float().cpu().numpy()
            rows.extend(depth_metrics(p[0], g[0]) for p, g in zip(pred, gt, strict=True))
            if cfg.val_max_frames and len(rows) >= cfg.val_max_frames:
                break
    system.train()
    if not any(r is not None for r in rows):
        return None
    return mean_metrics(rows)


def validate_pose(
    system: SelfToFSystem,
    loader: DataLoader[dict[str, Any]],
    cfg: TrainConfig,
    device: torch.device,
    autocast: torch.dtype | None,
) -> dict[str, float] | None:
    """Score both source pairs of the validation triplets: rotation and translation direction
    errors in degrees (selftof.evaluation.pose), translation error in metres."""
    preds: list[np.ndarray] = []
    truths: list[np.ndarray] = []
    system.eval()
    with torch.no_grad():
        for batch in loader:
            world_T_cam = batch["world_T_cam"].double()
            batch = to_device(batch, device, (cfg.height, cfg.width), False)
            zones, valid = batch["tof_depth_m"].unsqueeze(2), batch["tof_valid"].unsqueeze(2)
            with torch.autocast(
                device.type, dtype=autocast or torch.float32, enabled=bool(autocast)
            ):
                poses = system.source_poses(batch["images"], zones, valid)
            for off, pred in zip(SOURCE_OFFSETS, poses, strict=True):
                preds.append(pred.double().cpu().numpy())
                truths.append(
                    (torch.linalg.inv(world_T_cam[:, 1 + off]) @ world_T_cam[:, 1]).numpy()
                )
            if cfg.val_max_frames and 2 * sum(len(p) for p in preds) >= cfg.val_max_frames:
                break
    system.train()
    pred_T, gt_T = np.concatenate(preds), np.concatenate(truths)
    known = np.isfinite(gt_T).reshape(len(gt_T), -1).all(axis=1)
    summary = pose_errors(pred_T[known], gt_T[known]).summary() if known.any() else None
    if summary is None:
        return None
    error_m = np.linalg.norm(pred_T[known, :3, 3] - gt_T[known, :3, 3], axis=1)
    return {**summary, "translation_m": float(np.mean(error_m)), "count": float(known.sum())}


def final_validation(
    system: SelfToFSystem,
    val_loader: DataLoader[dict[str, Any]] | None,
    cfg: TrainConfig,
    device: torch.device,
    autocast: torch.dtype | None,
    keeper: BestKeeper | None,
    last_val: dict[str, float] | None,
    step: int,
) -> dict[str, float] | None:
    """Validate once more at the end when no validation has run yet, and measure the signals
    when the last measurement is older than the last step (a run keeping its best weights)."""
    if val_loader is None:
        return last_val
    measured = keeper is not None and keeper.points and keeper.points[-1].step == step
    if keeper is not None and not measured:
        last_val = validate(system, val_loader, cfg, device, autocast)
        return {**(last_val or {}), **signal_values(keeper.measure(step))}
    if last_val is None:
        return validate(system, val_loader, cfg, device, autocast)
    return last_val


def signal_values(point: SignalPoint) -> dict[str, float]:
    """The measurable ground-truth-free signals of a point, for the metrics log."""
    values = {
        "holdout_abs_rel": point.holdout_abs_rel,
        "holdout_mae_m": point.holdout_mae_m,
        "photometric_val": point.photometric,
    }
    return {k: v for k, v in values.items() if v is not None}
