"""Relative-pose errors against ground truth: rotation angle and translation direction angle.

The protocol of the ScanNet pose evaluations the paper follows (Table III; DeepV2D's evaluation,
as SC-DepthV2 and MonoIndoor report it): for each frame pair, the rotation error is the angle of
R_pred^T R_gt, and the translation error is the angle between the predicted and the true
translation vectors, in degrees. The angle ignores the translation's length, which a monocular
PoseNet cannot know. A pair whose true or predicted translation is (numerically) zero has no
direction: its translation error is NaN and it is left out of the translation statistics.

Poses are 4x4 rigid transforms; `relative_pose(world_T_tgt, world_T_src)` gives the `src_T_tgt`
the PoseNet predicts (points of the target camera expressed in the source camera).
"""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from selftof.evaluation.report import rate_text
from selftof.geometry.errors import ShapeError

__all__ = [
    "POSE_METRIC_NAMES",
    "PoseErrors",
    "PoseRow",
    "format_pose_table",
    "pose_errors",
    "pose_rows_to_csv",
    "relative_pose",
    "rotation_error_deg",
    "source_relative_poses",
    "translation_direction_error_deg",
]

FloatArray = npt.NDArray[np.float64]

MIN_TRANSLATION = 1e-9
"""A translation shorter than this (in the poses' units) has no direction."""
POSE_METRIC_NAMES: tuple[str, ...] = ("rot_deg", "rot_deg_median", "tr_deg", "tr_deg_median")
"""Mean and median rotation error, mean and median translation direction error (degrees)."""
_DECIMALS = 3


def _as_poses(poses: npt.ArrayLike, name: str) -> FloatArray:
    array = np.asarray(poses, np.float64)
    if array.ndim == 2:
        array = array[None]
    if array.ndim != 3 or array.shape[1:] != (4, 4):
        raise ShapeError(f"{name} must be (4, 4) or (N, 4, 4) transforms, got {array.shape}")
    return array


def relative_pose(world_T_tgt: npt.ArrayLike, world_T_src: npt.ArrayLike) -> FloatArray:
    """Return src_T_tgt = inv(world_T_src) @ world_T_tgt, (N, 4, 4), from two camera poses."""
    tgt = _as_poses(world_T_tgt, "world_T_tgt")
    src = _as_poses(world_T_src, "world_T_src")
    rot_t = np.transpose(src[:, :3, :3], (0, 2, 1))
    src_T_world = np.zeros_like(src)
    src_T_world[:, :3, :3] = rot_t
    src_T_world[:, :3, 3] = -np.einsum("nij,nj->ni", rot_t, src[:, :3, 3])
    src_T_world[:, 3, 3] = 1.0
    out: FloatArray = src_T_world @ tgt
    return out


def source_relative_poses(world_T_cam: npt.ArrayLike) -> FloatArray:
    """Return (2N, 4, 4) the src_T_tgt of both sources of N triplets' camera poses
    `world_T_cam` (N, 3, 4, 4) ([t-k, t, t+k]): every t-k source, then every t+k one."""
    poses = np.asarray(world_T_cam, np.float64)
    if poses.ndim != 4 or poses.shape[1:] != (3, 4, 4):
        raise ShapeError(f"world_T_cam must be (N, 3, 4, 4), got {poses.shape}")
    return np.concatenate([relative_pose(poses[:, 1], poses[:, slot]) for slot in (0, 2)])


def rotation_error_deg(pred_T: npt.ArrayLike, gt_T: npt.ArrayLike) -> FloatArray:
    """Return (N,) the angle of R_pred^T R_gt in degrees, in [0, 180]."""
    pred = _as_poses(pred_T, "pred_T")[:, :3, :3]
    gt = _as_poses(gt_T, "gt_T")[:, :3, :3]
    # trace(R_pred^T R_gt) = sum of the element-wise product; clip rounding beyond [-1, 1].
    cos = (np.einsum("nij,nij->n", pred, gt) - 1.0) / 2.0
    out: FloatArray = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    return out


def translation_direction_error_deg(pred_t: npt.ArrayLike, gt_t: npt.ArrayLike) -> FloatArray:
    """Return (N,) the angle between translation vectors (N, 3) in degrees, NaN where either has
    no direction (shorter than MIN_TRANSLATION)."""
    pred = np.asarray(pred_t, np.float64).reshape(-1, 3)
    gt = np.asarray(gt_t, np.float64).reshape(-1, 3)
    if pred.shape != gt.shape:
        raise ShapeError(f"translations differ in shape: {pred.shape} vs {gt.shape}")
    norms = np.linalg.norm(pred, axis=1) * np.linalg.norm(gt, axis=1)
    has_direction = norms > MIN_TRANSLATION**2
    cos = np.einsum("ni,ni->n", pred, gt) / np.where(has_direction, norms, 1.0)
    angle = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    out: FloatArray = np.where(has_direction, angle, np.nan)
    return out


@dataclass(frozen=True)
class PoseErrors:
    """Per-pair errors of a set of predicted relative poses."""

    rot_deg: FloatArray
    """(N,) rotation errors."""
    tr_deg: FloatArray
    """(N,) translation direction errors, NaN where a translation has no direction."""

    def summary(self) -> dict[str, float] | None:
        """Return the mean and median of each (POSE_METRIC_NAMES), None without any pair."""
        tr = self.tr_deg[np.isfinite(self.tr_deg)]
        if not len(self.rot_deg):
            return None
        return {
            "rot_deg": float(np.mean(self.rot_deg)),
            "rot_deg_median": float(np.median(self.rot_deg)),
            "tr_deg": float(np.mean(tr)) if len(tr) else float("nan"),
            "tr_deg_median": float(np.median(tr)) if len(tr) else float("nan"),
        }


def pose_errors(pred_T: npt.ArrayLike, gt_T: npt.ArrayLike) -> PoseErrors:
    """Return the rotation and translation direction errors of predicted against true relative
    poses, both (N, 4, 4) in the same convention (e.g. src_T_tgt)."""
    pred = _as_poses(pred_T, "pred_T")
    gt = _as_poses(gt_T, "gt_T")
    if pred.shape != gt.shape:
        raise ShapeError(f"predicted and true poses differ in shape: {pred.shape} vs {gt.shape}")
    return PoseErrors(
        rotation_error_deg(pred, gt), translation_direction_error_deg(pred[:, :3, 3], gt[:, :3, 3])
    )


@dataclass(frozen=True)
class PoseRow:
    """The pose errors of one model at one zone drop rate."""

    method: str
    label: str
    drop_rate: float
    triplets: int
    """Triplets whose three frames have a ground-truth pose."""
    pairs: int
    """Frame pairs scored: two per triplet (the earlier and the later source against the target)."""
    metrics: Mapping[str, float] | None
    """POSE_METRIC_NAMES to values (degrees); None without pairs."""

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-ready dict (null for missing values)."""
        out: dict[str, Any] = {
            "method": self.method,
            "label": self.label,
            "drop_rate": self.drop_rate,
            "triplets": self.triplets,
            "pairs": self.pairs,
        }
        for name in POSE_METRIC_NAMES:
            value = None if self.metrics is None else self.metrics.get(name)
            out[name] = None if value is None or not np.isfinite(value) else float(value)
        return out


def format_pose_table(rows: list[PoseRow], title: str = "") -> str:
    """Return the rows as a text table: method, SR, pairs, then the errors in degrees."""
    label_w = max([len("method"), *(len(r.label) for r in rows)])
    metric_w = max(len(n) for n in POSE_METRIC_NAMES) + 1
    head = f"{'method':<{label_w}}  {'SR':>4}  {'pairs':>6}"
    names = head + "".join(f" {n:>{metric_w}}" for n in POSE_METRIC_NAMES)
    lines = [title] if title else []
    lines += [names, "-" * len(names)]
    for r in rows:
        values = r.to_dict()
        cells = "".join(
            f" {'-' if values[n] is None else f'{values[n]:.{_DECIMALS}f}':>{metric_w}}"
            for n in POSE_METRIC_NAMES
        )
        lines.append(f"{r.label:<{label_w}}  {rate_text(r.drop_rate):>4}  {r.pairs:>6}" + cells)
    return "\n".join(lines)


def pose_rows_to_csv(rows: list[PoseRow]) -> str:
    """Return the rows as CSV text with a header; missing values are empty cells."""
    buffer = io.StringIO()
    fields = ["method", "label", "drop_rate", "triplets", "pairs", *POSE_METRIC_NAMES]
    writer = csv.DictWriter(buffer, fieldnames=fields, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        record = row.to_dict()
        writer.writerow({k: "" if record[k] is None else record[k] for k in fields})
    return buffer.getvalue()
