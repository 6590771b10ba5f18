"""Single frames of an ingested dataset, for evaluation: every frame with ground truth.

Training reads triplets (`selftof.data.dataset`); evaluation reads frames, one at a time or in
batches, as plain numpy arrays at the model input resolution. Arrays are memory-mapped, so a
large dataset costs only the frames a batch touches.

Splits are by time, as the dataset's triplet split is: within each source log, the frames from
the first frame of a validation triplet on are `val`, the earlier ones `train`; a log without
validation triplets is all `train`.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from selftof.data.store import read_manifest
from selftof.data.triplets import val_frames
from selftof.errors import DatasetError

__all__ = ["FRAME_SPLITS", "FrameBatch", "GroundTruthFrames"]

FRAME_SPLITS: tuple[str, ...] = ("all", "train", "val")
"""The frame selections `GroundTruthFrames` understands."""


@dataclass(frozen=True)
class FrameBatch:
    """B frames of a dataset, at the model input size (H, W) with an R x C zone grid."""

    rows: npt.NDArray[np.int64]
    """(B,) the frames' rows in the dataset."""
    images: npt.NDArray[np.uint8]
    """(B, H, W, 3) RGB."""
    K: npt.NDArray[np.float32]
    """(B, 3, 3) intrinsics at the model input size."""
    tof_depth_m: npt.NDArray[np.float32]
    """(B, R, C) zone mean depth, 0 where invalid."""
    tof_valid: npt.NDArray[np.bool_]
    """(B, R, C) zone validity."""
    gt_depth_m: npt.NDArray[np.float32]
    """(B, H, W) ground-truth depth, 0 where invalid."""

    def __len__(self) -> int:
        return len(self.rows)

    def with_zones(
        self, tof_depth_m: npt.NDArray[np.float32], tof_valid: npt.NDArray[np.bool_]
    ) -> FrameBatch:
        """Return the batch with other zones (e.g. after a zone drop)."""
        if tof_depth_m.shape != self.tof_depth_m.shape or tof_valid.shape != self.tof_valid.shape:
            raise ValueError("new zones must keep the batch's (B, R, C) shape")
        return FrameBatch(self.rows, self.images, self.K, tof_depth_m, tof_valid, self.gt_depth_m)


def _load(root: Path, manifest: dict[str, Any], name: str) -> npt.NDArray[Any]:
    """Memory-map one array of the dataset, checking its shape against the manifest."""
    path = root / f"{name}.npy"
    try:
        array: npt.NDArray[Any] = np.load(path, mmap_mode="r", allow_pickle=False)
    except (OSError, ValueError) as err:
        raise DatasetError(f"{root}: cannot read {path.name}: {err}") from err
    expected = manifest.get("arrays", {}).get(name)
    if expected is None or list(array.shape) != expected["shape"]:
        raise DatasetError(f"{root}: {path.name} does not match the manifest")
    return array


class GroundTruthFrames:
    """The frames of a dataset folder that have ground truth, optionally one split's.

    With `require_gt=False` (the zone hold-out, which needs no ground truth) every frame of the
    split is selected, with or without ground truth; a frame without has a zero (invalid)
    `gt_depth_m` in its batch, and `has_gt` says whether the dataset has any.
    """

    def __init__(
        self, root: str | os.PathLike[str], split: str = "all", require_gt: bool = True
    ) -> None:
        self.root = Path(root)
        self.manifest = read_manifest(self.root)
        if split not in FRAME_SPLITS:
            raise DatasetError(f"unknown split {split!r}; choose {', '.join(FRAME_SPLITS)}")
        self.has_gt = bool(self.manifest.get("has_gt"))
        if require_gt and not self.has_gt:
            raise DatasetError(
                f"{self.root} has no ground-truth depth: ingest a log with a depth topic "
                "(--gt-topic) to evaluate"
            )
        self.split = split
        m = self.manifest
        names = ["images", "K", "tof_depth_m", "tof_valid", "gt_index"]
        self._arrays = {
            name: _load(self.root, m, name)
            for name in (*names, "gt_depth_m")
            if name != "gt_depth_m" or self.has_gt
        }
        has_gt = np.asarray(self._arrays["gt_index"]) >= 0
        if not require_gt:
            has_gt = np.ones_like(has_gt)
        if split != "all":
            val = val_frames(
                np.asarray(_load(self.root, m, "stamp_ns"), np.int64),
                np.asarray(_load(self.root, m, "sequence"), np.int32),
                np.asarray(_load(self.root, m, "triplets"), np.int64),
                np.asarray(_load(self.root, m, "split"), np.uint8),
            )
            has_gt &= val if split == "val" else ~val
        self.rows: npt.NDArray[np.int64] = np.flatnonzero(has_gt).astype(np.int64)
        """Dataset rows of the selected frames, in order."""
        if not len(self.rows):
            what = "with ground truth " if require_gt else ""
            raise DatasetError(f"{self.root}: no frame {what}in split {split!r}")
        self.require_gt = require_gt
        _, height, width, _ = self._arrays["images"].shape
        self.image_size: tuple[int, int] = (int(height), int(width))
        """(H, W) of the model input the dataset was made for."""
        rows, cols = self._arrays["tof_depth_m"].shape[1:]
        self.grid: tuple[int, int] = (int(rows), int(cols))
        """(R, C) zone grid."""

    def __len__(self) -> int:
        return len(self.rows)

    def zone_valid(self, rows: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """Return (len(rows), R, C) the zone validity of these dataset rows (no image read)."""
        return np.array(self._arrays["tof_valid"][np.asarray(rows, np.int64)], np.bool_)

    def batch(self, rows: npt.ArrayLike) -> FrameBatch:
        """Read the frames at these dataset rows (a sorted selection reads fastest)."""
        r = np.asarray(rows, np.int64)
        a = self._arrays
        gt_rows = np.asarray(a["gt_index"][r], np.int64)
        if self.require_gt and (gt_rows < 0).any():
            raise DatasetError(f"{self.root}: a requested frame has no ground truth")
        images = np.array(a["images"][r], np.uint8)
        gt = np.zeros(images.shape[:3], np.float32)
        if self.has_gt and (gt_rows >= 0).any():
            gt[gt_rows >= 0] = a["gt_depth_m"][gt_rows[gt_rows >= 0]]
        return FrameBatch(
            rows=r,
            images=images,
            K=np.array(a["K"][r], np.float32),
            tof_depth_m=np.array(a["tof_depth_m"][r], np.float32),
            tof_valid=np.array(a["tof_valid"][r], np.bool_),
            gt_depth_m=gt,
        )

    def batches(self, size: int, rows: npt.ArrayLike | None = None) -> Iterator[FrameBatch]:
        """Yield the selected frames (or the given rows) in batches of `size`."""
        if size < 1:
            raise ValueError(f"batch size must be >= 1, got {size}")
        todo = self.rows if rows is None else np.asarray(rows, np.int64)
        for start in range(0, len(todo), size):
            yield self.batch(todo[start : start + size])
