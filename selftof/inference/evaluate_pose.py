"""Pose evaluation: a trained PoseNet's relative poses against a dataset's ground-truth poses.

For every triplet [t-k, t, t+k] of the dataset whose three frames have a ground-truth pose, the
PoseNet predicts `src_T_tgt` for both sources as training does (`PoseNet.src_T_tgt`: the earlier
source's pair is fed in temporal order and inverted), with no flip, and each is scored against
inv(world_T_src) @ world_T_tgt (`selftof.evaluation.pose`: rotation angle, translation direction
angle). At a zone drop rate the three frames lose the zones of the target's mask, the mask the
depth evaluation uses for that frame (training too drops one mask for all frames of a sample).

Only a checkpoint written by training holds the PoseNet (`model.pt`, `checkpoints/last.pt`); an
exported DepthNet has none, which `selftof.models.loading.load_pose_net` answers with None.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
import torch
import torch.nn.functional as F
from torch.utils.data import default_collate

from selftof.data.dataset import TripletDataset
from selftof.evaluation.pose import PoseErrors, PoseRow, pose_errors, relative_pose
from selftof.evaluation.sparsity import drop_keep_mask
from selftof.models.loading import LoadedPoseNet
from selftof.types import ProgressCallback

__all__ = ["evaluate_poses", "pose_triplets"]

SOURCE_OFFSETS: tuple[int, int] = (-1, 1)
"""The sources of a triplet [t-k, t, t+k] relative to its target (as training pairs them)."""


def pose_triplets(dataset: TripletDataset, max_triplets: int | None = None) -> list[int]:
    """Return the indices of the dataset's triplets whose three frames all have a pose, evenly
    spaced down to `max_triplets` when given."""
    rows = dataset.frame_rows
    poses = dataset.frame_poses(rows.reshape(-1))
    finite = np.isfinite(poses).reshape(len(rows), -1).all(axis=1)
    picks = np.flatnonzero(finite)
    if max_triplets is not None and max_triplets < len(picks):
        spaced = np.unique(np.round(np.linspace(0, len(picks) - 1, max_triplets)).astype(int))
        picks = picks[spaced]
    return [int(i) for i in picks]


def _batch(dataset: TripletDataset, indices: Sequence[int]) -> dict[str, torch.Tensor]:
    batch: dict[str, torch.Tensor] = default_collate([dataset[i] for i in indices])
    return batch


def _drop(
    batch: dict[str, torch.Tensor], target_rows: npt.NDArray[np.int64], rate: float, seed: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Return the zones (B, 3, R, C) and validity after dropping each target's mask from all
    three frames."""
    depth, valid = batch["tof_depth_m"], batch["tof_valid"]
    if rate <= 0:
        return depth, valid
    target_valid = valid[:, 1].numpy()
    keep = np.stack(
        [drop_keep_mask(target_valid[i], rate, seed, int(row)) for i, row in enumerate(target_rows)]
    )
    kept = valid & torch.from_numpy(keep)[:, None]
    return torch.where(kept, depth, torch.zeros_like(depth)), kept


def evaluate_poses(
    root: str | os.PathLike[str],
    pose: LoadedPoseNet,
    *,
    method: str,
    label: str,
    drop_rates: Sequence[float] = (0.0,),
    seed: int = 0,
    split: str = "all",
    max_triplets: int | None = None,
    batch_size: int = 8,
    progress: ProgressCallback | None = None,
) -> list[PoseRow]:
    """Score the PoseNet on the dataset's triplets with poses, one row per drop rate.

    The dataset must have ground-truth poses (TripletDataset raises DatasetError otherwise).
    Images are resized to the model's input size as training resizes them (bilinear with
    antialiasing). Returns rows with no pairs (metrics None) when no triplet has three poses.
    """
    dataset = TripletDataset(root, split, poses=True)
    picks = pose_triplets(dataset, max_triplets)
    frame_rows = dataset.frame_rows
    device = next(pose.net.parameters()).device
    height, width = pose.input_size
    pred: dict[float, list[npt.NDArray[np.float64]]] = {r: [] for r in drop_rates}
    truth: list[npt.NDArray[np.float64]] = []
    done = 0
    for start in range(0, len(picks), batch_size):
        chunk = picks[start : start + batch_size]
        batch = _batch(dataset, chunk)
        world_T_cam = batch["world_T_cam"].numpy()
        for off in SOURCE_OFFSETS:
            truth.append(relative_pose(world_T_cam[:, 1], world_T_cam[:, 1 + off]))
        images = batch["images"]
        b, n, c, h, w = images.shape
        if (h, w) != (height, width):
            flat = F.interpolate(
                images.reshape(b * n, c, h, w),
                size=(height, width),
                mode="bilinear",
                align_corners=False,
                antialias=True,
            )
            images = flat.reshape(b, n, c, height, width)
        images = images.to(device)
        for rate in drop_rates:
            depth, valid = _drop(batch, frame_rows[chunk, 1], rate, seed)
            zones, masks = depth.to(device)[:, :, None], valid.to(device)[:, :, None]
            with torch.inference_mode():
                for off in SOURCE_OFFSETS:
                    src_T_tgt = pose.net.src_T_tgt(
                        images[:, 1],
                        images[:, 1 + off],
                        off,
                        zones[:, 1],
                        zones[:, 1 + off],
                        masks[:, 1],
                        masks[:, 1 + off],
                    )
                    pred[rate].append(src_T_tgt.double().cpu().numpy())
        done += len(chunk)
        if progress is not None:
            progress(done, len(picks))
    rows = []
    gt = np.concatenate(truth) if truth else np.zeros((0, 4, 4))
    for rate in drop_rates:
        errors = (
            pose_errors(np.concatenate(pred[rate]), gt)
            if pred[rate]
            else PoseErrors(np.zeros(0), np.zeros(0))
        )
        rows.append(PoseRow(method, label, rate, len(picks), len(gt), errors.summary()))
    return rows
