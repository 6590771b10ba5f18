"""What the training loop feeds on: the datasets opened, augmented and ordered for a run.

The augmentation of a sample and the order of the samples are pure functions of the seed, the
epoch and the index, so a resumed run sees what an uninterrupted one would.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.data import ConcatDataset, Dataset, DistributedSampler, Sampler, Subset

from selftof.data.store import read_manifest
from selftof.errors import UsageError
from selftof.geometry.camera import scale_intrinsics
from selftof.train.augment import (
    drop_zones,
    fixed_mask_generator,
    hflip_sample,
    photometric,
    withhold_reserved_zones,
)
from selftof.train.config import TrainConfig
from selftof.train.errors import TrainError

__all__ = [
    "Augmented",
    "DatasetSource",
    "EpochKeys",
    "holdout_frames",
    "loader_kwargs",
    "no_ground_truth",
    "open_datasets",
    "open_training_data",
    "require_ground_truth",
    "to_device",
]


class Augmented(Dataset[dict[str, Any]]):
    """Wrap a triplet dataset with flips and zone drops drawn from (seed, epoch, index) alone, so
    the data a step sees does not depend on workers, ranks or interruptions; with
    `reserve_holdout_zones` the hold-out's zones are withheld first."""

    def __init__(self, base: Dataset[dict[str, Any]], cfg: TrainConfig) -> None:
        self.base = base
        self.cfg = cfg

    def __len__(self) -> int:
        return len(self.base)  # type: ignore[arg-type]

    def __getitem__(self, key: tuple[int, int]) -> dict[str, Any]:
        """Return sample `index` augmented as for `epoch`; `key` is (epoch, index) (EpochKeys)."""
        epoch, index = key
        sample = self.base[index]
        if self.cfg.reserve_holdout_zones:
            sample = withhold_reserved_zones(sample)
        gen = torch.Generator().manual_seed(
            (self.cfg.seed * 1_000_003 + epoch) * 10_000_019 + index
        )
        if float(torch.rand((), generator=gen)) < self.cfg.hflip_p:
            sample = hflip_sample(sample)
        if self.cfg.photometric_aug > 0 and float(torch.rand((), generator=gen)) < (
            self.cfg.photometric_aug
        ):
            sample = photometric(sample, gen)
        if self.cfg.drop_mask == "fixed":
            gen = fixed_mask_generator(self.cfg.seed, index)
        return drop_zones(sample, self.cfg.drop_rate, gen)


class EpochKeys(Sampler[tuple[int, int]]):
    """The (epoch, index) keys of every remaining step of a run, epoch after epoch, in the order
    the DistributedSampler gives each epoch: one DataLoader (one set of worker processes) serves
    the whole run, where a loader per epoch paid the workers' start-up every epoch (4 s beside
    1.4 s steps, on 3-step epochs, measured on this machine)."""

    def __init__(
        self,
        sampler: DistributedSampler[Any],
        first_epoch: int,
        skip_steps: int,
        steps_per_epoch: int,
        per_rank_batch: int,
        epochs: int,
    ) -> None:
        self.sampler = sampler
        self.first_epoch = first_epoch
        self.skip = skip_steps * per_rank_batch
        self.per_epoch = steps_per_epoch * per_rank_batch
        self.epochs = epochs

    def __iter__(self) -> Iterator[tuple[int, int]]:
        for epoch in range(self.first_epoch, self.first_epoch + self.epochs):
            self.sampler.set_epoch(epoch)
            order: list[int] = list(iter(self.sampler))[: self.per_epoch]
            start = self.skip if epoch == self.first_epoch else 0
            yield from ((epoch, index) for index in order[start:])

    def __len__(self) -> int:
        return max(0, self.epochs * self.per_epoch - self.skip)


DatasetSource = Path | Dataset[dict[str, Any]]
"""A dataset folder written by ingest, or (for benchmarks and tests) a ready Dataset whose items
follow the same sample layout; a ready Dataset serves the training split only."""


def open_datasets(
    sources: Sequence[DatasetSource], split: str, samples: str = "triplets", poses: bool = False
) -> Dataset[dict[str, Any]] | None:
    """Return the non-empty `split` of the sources as one dataset (None when all are empty)."""
    from selftof.data.dataset import TripletDataset

    parts: list[Dataset[dict[str, Any]]] = []
    for source in sources:
        if isinstance(source, Dataset):
            if split == "train":
                parts.append(source)
        else:
            parts.append(TripletDataset(source, split=split, samples=samples, poses=poses))
    parts = [p for p in parts if len(p) > 0]  # type: ignore[arg-type]
    if not parts:
        return None
    return parts[0] if len(parts) == 1 else ConcatDataset(parts)


def require_triplet_poses(split: Dataset[dict[str, Any]] | None) -> None:
    """Raise unless every frame of every triplet of the split has a recorded pose
    (pose_source=dataset), before the run starts rather than at the first batch without one."""
    from selftof.data.dataset import TripletDataset

    parts = split.datasets if isinstance(split, ConcatDataset) else [split] if split else []
    for part in parts:
        if not isinstance(part, TripletDataset):
            continue  # a ready Dataset: its batches are checked as they come
        poses = part.frame_poses(part.frame_rows.ravel()).reshape(-1, 16)
        missing = int((~np.isfinite(poses).all(axis=1)).sum())
        if missing:
            raise TrainError(
                f"{part.root}: {missing} frames of its {part.split} triplets have no camera pose, "
                "which pose_source=dataset warps with; ingest a log whose pose topic covers "
                "every camera frame, or train with pose_source=posenet"
            )


def require_ground_truth(train_set: Dataset[dict[str, Any]]) -> None:
    """Raise unless every part of the training set has ground-truth depth (supervised runs)."""
    parts = train_set.datasets if isinstance(train_set, ConcatDataset) else [train_set]
    for part in parts:
        has_gt = getattr(part, "has_gt", None)
        if has_gt is None:  # a ready Dataset: look at an item
            has_gt = "gt_depth_m" in part[0]
        if not has_gt:
            raise no_ground_truth(getattr(part, "root", type(part).__name__))


def no_ground_truth(name: object) -> TrainError:
    """Return the error of a supervised run on a dataset without ground-truth depth."""
    return TrainError(
        f"{name} has no ground-truth depth, which objective=supervised trains on; "
        "train it self-supervised, or ingest a session with ground truth (simulated)"
    )


def open_training_data(
    datasets: Sequence[DatasetSource], cfg: TrainConfig, world_size: int = 1
) -> tuple[Dataset[dict[str, Any]], Dataset[dict[str, Any]] | None]:
    """Open a run's training and validation sets; say first what a dataset lacks for the
    objective, and refuse a batch that does not split over the processes or fill once."""
    if cfg.batch_size % world_size:
        raise UsageError(f"batch size {cfg.batch_size} does not split over {world_size} processes")
    samples = cfg.sample_kind
    poses = cfg.objective == "supervised_pose" or cfg.pose_source == "dataset"
    needs = "pose_source=dataset" if cfg.pose_source == "dataset" else "objective=supervised_pose"
    for source in datasets:
        # Say what is missing before the dataset does.
        if not isinstance(source, Path):
            continue
        manifest = read_manifest(source)
        if samples == "frames" and not manifest.get("has_gt"):
            raise no_ground_truth(source)
        if poses and not manifest.get("has_pose"):
            raise TrainError(
                f"{source} has no camera poses, which {needs} "
                "needs; ingest a log with a pose topic (a PoseStamped of the camera; simulated "
                "sessions have one)"
            )
    train_set = open_datasets(datasets, "train", samples, poses)
    if train_set is None:
        raise TrainError(f"the datasets hold no training {samples}")
    if cfg.objective == "supervised":
        require_ground_truth(train_set)
    val_set = open_datasets(datasets, "val", samples, poses)
    if cfg.pose_source == "dataset":
        for split in (train_set, val_set):
            require_triplet_poses(split)
    if len(train_set) < cfg.batch_size:  # type: ignore[arg-type]
        raise TrainError(
            f"{len(train_set)} training {samples} are fewer than one batch of "  # type: ignore[arg-type]
            f"{cfg.batch_size}; lower --batch-size or ingest more"
        )
    return train_set, val_set


def holdout_frames(
    sources: Sequence[DatasetSource], max_frames: int
) -> Dataset[dict[str, Any]] | None:
    """Return the frames a `reserve_holdout_zones` run measures the zone hold-out on: every
    frame of its dataset folders with a valid zone (triplet targets or not, either split; not
    augmented), evenly spread down to `max_frames` (0: all), so the signal covers the whole
    session rather than its last tenth. A ready Dataset source gives its own samples. None when
    there is nothing to measure."""
    from selftof.data.dataset import TripletDataset

    parts: list[Dataset[dict[str, Any]]] = [
        source if isinstance(source, Dataset) else TripletDataset(source, samples="zone_frames")
        for source in sources
    ]
    parts = [p for p in parts if len(p) > 0]  # type: ignore[arg-type]
    if not parts:
        return None
    every: Dataset[dict[str, Any]] = parts[0] if len(parts) == 1 else ConcatDataset(parts)
    count = len(every)  # type: ignore[arg-type]
    if not max_frames or count <= max_frames:
        return every
    picks = np.unique(np.round(np.linspace(0, count - 1, max_frames)).astype(np.int64))
    return Subset(every, picks.tolist())


def loader_kwargs(cfg: TrainConfig, per_rank_batch: int, device: torch.device) -> dict[str, Any]:
    """Return the training DataLoader's settings."""
    kwargs: dict[str, Any] = {
        "batch_size": per_rank_batch,
        "num_workers": cfg.num_workers,
        "pin_memory": device.type == "cuda",
        "drop_last": True,
    }
    if cfg.num_workers > 0:
        kwargs["persistent_workers"] = False
        kwargs["prefetch_factor"] = 4
    return kwargs


def to_device(
    batch: dict[str, Any], device: torch.device, size: tuple[int, int], channels_last: bool
) -> dict[str, Any]:
    """Move a batch to the device and resize it to the model input size if it differs."""
    out = {
        k: (v.to(device, non_blocking=True) if torch.is_tensor(v) else v) for k, v in batch.items()
    }
    images = out["images"]
    b, n, c, h, w = images.shape
    if (h, w) != size:
        flat = images.reshape(b * n, c, h, w)
        flat = F.interpolate(flat, size=size, mode="bilinear", align_corners=False, antialias=True)
        out["images"] = flat.reshape(b, n, c, *size)
        out["K"] = scale_intrinsics(out["K"], size[1] / w, size[0] / h)
        if "gt_depth_m" in out:
            out["gt_depth_m"] = F.interpolate(out["gt_depth_m"], size=size, mode="nearest")
    if channels_last:
        b, n, c, h, w = out["images"].shape
        flat = out["images"].reshape(b * n, c, h, w).contiguous(memory_format=torch.channels_last)
        out["images"] = flat.reshape(b, n, c, h, w)
    return out
