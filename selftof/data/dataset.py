"""The training dataset: triplets (or single frames) read lazily from an ingested dataset folder.

Arrays are memory-mapped on first access in each process, never pickled, so a DataLoader with
many workers (fork or spawn) and several DDP ranks share the page cache instead of copies.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
import torch
from torch.utils.data import Dataset

from selftof.data.store import read_manifest
from selftof.data.triplets import SPLIT_CODES, val_frames
from selftof.errors import DatasetError

__all__ = ["SAMPLES", "Samples", "Split", "TripletDataset"]

Split = Literal["train", "val", "all"]
Samples = Literal["triplets", "frames", "zone_frames"]
SAMPLES: tuple[Samples, ...] = ("triplets", "frames", "zone_frames")
_FRAME_ARRAYS = ("images", "K", "tof_depth_m", "tof_sigma_m", "tof_valid", "gt_index")


class TripletDataset(Dataset[dict[str, torch.Tensor]]):
    """Triplets of an ingested dataset as dicts of tensors (interface 4 of the project).

    Item keys: `images` (3, 3, H, W) float32 in [0, 1], frames [t-k, t, t+k]; `tof_depth_m`,
    `tof_sigma_m` (3, R, C) float32 (0 where invalid); `tof_valid` (3, R, C) bool; `K` (3, 3)
    float32 of the target at the model input size; `gt_depth_m` (1, H, W) float32 of the
    target, 0 where invalid (only when the dataset has ground truth); `index` int64, the
    triplet's row in the dataset's `triplets.npy`; `frame_rows` (3,) int64, the dataset rows of
    the three frames. With `poses` (for pose evaluation; the
    dataset must have them): `world_T_cam` (3, 4, 4) float64 of the three frames, NaN for a
    frame without a pose; training leaves it out, since augmentation does not mirror it.

    With `samples="frames"` (supervised training: every frame with ground truth is a sample,
    not only triplet targets) an item is one frame: the same keys with a frame axis of 1
    (`images` (1, 3, H, W), zones (1, R, C)) and `index` the frame's row; the frames are those
    with ground truth and at least one valid zone, split by time as evaluation splits them
    (`selftof.data.triplets.val_frames`). With `samples="zone_frames"` (the zone hold-out of a
    fine-tune) an item is one frame likewise, for every frame with at least one valid zone,
    ground truth or not; `split` is ignored (every such frame).
    """

    def __init__(
        self,
        root: str | os.PathLike[str],
        split: Split | str = "train",
        poses: bool = False,
        samples: Samples | str = "triplets",
    ) -> None:
        self.root = Path(root)
        self.manifest = read_manifest(self.root)
        if split not in ("train", "val", "all"):
            raise DatasetError(f"unknown split {split!r}; choose train, val or all")
        self.split = split
        triplets = self._load("triplets")
        codes = self._load("split")
        if triplets.ndim != 2 or triplets.shape[1] != 3 or codes.shape != triplets.shape[:1]:
            raise DatasetError(f"{self.root}: triplets.npy and split.npy do not match")
        if samples not in SAMPLES:
            raise DatasetError(
                f"unknown samples {samples!r}; choose triplets, frames or zone_frames"
            )
        self.samples = samples
        frames = int(self.manifest["frames"])
        if triplets.size and (np.min(triplets) < 0 or np.max(triplets) >= frames):
            raise DatasetError(f"{self.root}: triplets point outside the {frames} frames")
        self.has_gt = bool(self.manifest.get("has_gt"))
        if samples == "zone_frames":
            if poses:
                raise DatasetError("poses are read with triplets, not with samples='zone_frames'")
            any_zone = np.asarray(self._load("tof_valid")).reshape(frames, -1).any(axis=1)
            self._index = np.flatnonzero(any_zone).astype(np.int64)
            self._triplets = self._index[:, None]
        elif samples == "frames":
            if poses:
                raise DatasetError("poses are read with triplets, not with samples='frames'")
            if not self.has_gt:
                raise DatasetError(f"{self.root} has no ground-truth depth to train frames on")
            val = val_frames(
                np.asarray(self._load("stamp_ns"), np.int64),
                np.asarray(self._load("sequence"), np.int32),
                np.asarray(triplets, np.int64),
                np.asarray(codes, np.uint8),
            )
            usable = (np.asarray(self._load("gt_index")) >= 0) & np.asarray(
                self._load("tof_valid")
            ).reshape(frames, -1).any(axis=1)
            keep = usable & (np.ones(frames, bool) if split == "all" else val == (split == "val"))
            self._index = np.flatnonzero(keep).astype(np.int64)
            self._triplets = self._index[:, None]
        else:
            keep = np.ones(len(codes), bool) if split == "all" else codes == SPLIT_CODES[split]
            self._index = np.flatnonzero(keep).astype(np.int64)
            self._triplets = np.asarray(triplets[keep], np.int64)
        self.has_sigma = bool(self.manifest.get("has_sigma"))
        self.has_pose = bool(self.manifest.get("has_pose"))
        if poses and not self.has_pose:
            raise DatasetError(
                f"{self.root} has no ground-truth poses: ingest a log with a pose topic "
                "(--pose-topic)"
            )
        self.poses = poses
        self._arrays: dict[str, npt.NDArray[Any]] | None = None

    def _load(self, name: str) -> npt.NDArray[Any]:
        """Memory-map one array of the dataset, checking it against the manifest."""
        path = self.root / f"{name}.npy"
        try:
            array: npt.NDArray[Any] = np.load(path, mmap_mode="r", allow_pickle=False)
        except (OSError, ValueError) as err:
            raise DatasetError(f"{self.root}: cannot read {path.name}: {err}") from err
        expected = self.manifest.get("arrays", {}).get(name)
        if expected is None or list(array.shape) != expected["shape"]:
            raise DatasetError(f"{self.root}: {path.name} does not match the manifest")
        return array

    def _open(self) -> dict[str, npt.NDArray[Any]]:
        if self._arrays is None:
            names = _FRAME_ARRAYS + (("gt_depth_m",) if self.has_gt else ())
            names += ("world_T_cam",) if self.poses else ()
            self._arrays = {name: self._load(name) for name in names}
        return self._arrays

    def __getstate__(self) -> dict[str, Any]:
        # Memory maps pickle as whole arrays: leave them to be reopened in the worker.
        state = self.__dict__.copy()
        state["_arrays"] = None
        return state

    @property
    def frame_rows(self) -> npt.NDArray[np.int64]:
        """Return (M, 3) the dataset frame rows [t-k, t, t+k] of this split's triplets ((M, 1)
        with samples='frames')."""
        return self._triplets.copy()

    def frame_poses(self, rows: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Return (len(rows), 4, 4) the ground-truth world_T_cam of these dataset frame rows,
        NaN where a frame has none (the dataset must have poses)."""
        if not self.poses:
            raise DatasetError(f"{self.root}: open the dataset with poses=True to read poses")
        return np.array(self._open()["world_T_cam"][np.asarray(rows, np.int64)], np.float64)

    def __len__(self) -> int:
        return len(self._triplets)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        if not 0 <= i < len(self._triplets):
            raise IndexError(i)
        arrays = self._open()
        rows = self._triplets[i]
        target = int(rows[len(rows) // 2])
        images = np.stack([arrays["images"][r] for r in rows])
        item = {
            "images": torch.from_numpy(images).permute(0, 3, 1, 2).float().div_(255.0),
            "tof_depth_m": torch.from_numpy(np.array(arrays["tof_depth_m"][rows], np.float32)),
            "tof_sigma_m": torch.from_numpy(np.array(arrays["tof_sigma_m"][rows], np.float32)),
            "tof_valid": torch.from_numpy(np.array(arrays["tof_valid"][rows], np.bool_)),
            "K": torch.from_numpy(np.array(arrays["K"][target], np.float32)),
            "index": torch.tensor(int(self._index[i]), dtype=torch.int64),
            "frame_rows": torch.from_numpy(np.array(rows, np.int64)),
        }
        if self.has_gt:
            gt_row = int(arrays["gt_index"][target])
            height, width = images.shape[1:3]
            gt = (
                np.array(arrays["gt_depth_m"][gt_row], np.float32)
                if gt_row >= 0
                else np.zeros((height, width), np.float32)
            )
            item["gt_depth_m"] = torch.from_numpy(gt)[None]
        if self.poses:
            poses = np.array(arrays["world_T_cam"][rows], np.float64)
            item["world_T_cam"] = torch.from_numpy(poses)
        return item
