"""Evaluation frames of a dataset: ground-truth frames, splits by time, batches."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from selftof.data.frames import GroundTruthFrames
from selftof.errors import DatasetError


def test_every_frame_with_ground_truth_in_batches(tiny_dataset: Path) -> None:
    frames = GroundTruthFrames(tiny_dataset)
    gt_index = np.load(tiny_dataset / "gt_index.npy")
    assert list(frames.rows) == list(np.flatnonzero(gt_index >= 0))
    assert frames.image_size == (64, 64) and frames.grid == (8, 8)
    batches = list(frames.batches(7))
    assert [len(b) for b in batches[:-1]] == [7] * (len(batches) - 1)
    assert sum(len(b) for b in batches) == len(frames)
    b = batches[1]
    assert b.images.shape == (7, 64, 64, 3) and b.images.dtype == np.uint8
    assert b.gt_depth_m.shape == (7, 64, 64) and b.tof_valid.shape == (7, 8, 8)
    gt = np.load(tiny_dataset / "gt_depth_m.npy")
    np.testing.assert_array_equal(b.gt_depth_m[0], gt[gt_index[b.rows[0]]])
    with pytest.raises(ValueError, match="shape"):
        b.with_zones(b.tof_depth_m[:, :4], b.tof_valid)


def test_splits_are_by_time_and_partition_the_frames(tiny_dataset: Path) -> None:
    every = GroundTruthFrames(tiny_dataset, "all")
    train = GroundTruthFrames(tiny_dataset, "train")
    val = GroundTruthFrames(tiny_dataset, "val")
    assert len(val) > 0 and len(train) > len(val)
    assert sorted([*train.rows, *val.rows]) == list(every.rows)
    stamps = np.load(tiny_dataset / "stamp_ns.npy")
    assert stamps[train.rows].max() < stamps[val.rows].min()
    triplets, split = np.load(tiny_dataset / "triplets.npy"), np.load(tiny_dataset / "split.npy")
    assert set(triplets[split == 1].ravel()) <= set(val.rows)
    with pytest.raises(DatasetError, match="unknown split"):
        GroundTruthFrames(tiny_dataset, "test")


def test_a_dataset_without_ground_truth_is_refused(tiny_dataset: Path, tmp_path: Path) -> None:
    from selftof.data.config import IngestConfig
    from selftof.data.ingest import ingest_logs

    base = IngestConfig()
    cfg = dataclasses.replace(
        base,
        topics=dataclasses.replace(base.topics, gt="none"),
        layout=dataclasses.replace(base.layout, width=64, height=64),
    )
    ingest_logs([tiny_dataset.parent / "session.mcap"], tmp_path / "ds", cfg)
    with pytest.raises(DatasetError, match="no ground-truth depth"):
        GroundTruthFrames(tmp_path / "ds")
