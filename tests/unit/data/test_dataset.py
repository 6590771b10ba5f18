"""TripletDataset: items of the agreed shapes, lazy memory maps, refusal of bad folders."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader
from unit.io import logmaker as lm

from selftof.data.config import IngestConfig, LayoutConfig, TripletConfig
from selftof.data.dataset import TripletDataset
from selftof.data.ingest import ingest_logs
from selftof.errors import DatasetError

CFG = IngestConfig(
    layout=LayoutConfig(width=64, height=64),
    triplets=TripletConfig(stride=1, offset_s=0.1, val_fraction=0.25),
)


@pytest.fixture(scope="module")
def dataset_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("ds")
    log = lm.write_log(root / "log.mcap", lm.LogSpec(frames=24, gt=True))
    ingest_logs([log], root / "ds", CFG)
    return root / "ds"


def test_items_have_the_agreed_shapes(dataset_dir: Path) -> None:
    ds = TripletDataset(dataset_dir, "train")
    item = ds[0]
    assert item["images"].shape == (3, 3, 64, 64) and item["images"].dtype == torch.float32
    assert float(item["images"].min()) >= 0.0 and float(item["images"].max()) <= 1.0
    for key in ("tof_depth_m", "tof_sigma_m"):
        assert item[key].shape == (3, 8, 8) and item[key].dtype == torch.float32
    assert item["tof_valid"].shape == (3, 8, 8) and item["tof_valid"].dtype == torch.bool
    assert item["K"].shape == (3, 3) and item["K"].dtype == torch.float32
    assert item["gt_depth_m"].shape == (1, 64, 64)
    assert item["index"].dtype == torch.int64
    # The middle frame is the target: its image is the one the triplet's second row names.
    rows = np.load(dataset_dir / "triplets.npy")[int(item["index"])]
    assert item["frame_rows"].dtype == torch.int64 and item["frame_rows"].tolist() == list(rows)
    images = np.load(dataset_dir / "images.npy", mmap_mode="r")
    np.testing.assert_allclose(
        item["images"][1].permute(1, 2, 0).numpy() * 255, images[rows[1]], atol=1e-3
    )
    assert float(item["tof_depth_m"][1][item["tof_valid"][1]].min()) > 0


def test_splits_partition_the_triplets(dataset_dir: Path) -> None:
    train, val, everything = (TripletDataset(dataset_dir, s) for s in ("train", "val", "all"))
    assert len(train) > 0 and len(val) > 0 and len(train) + len(val) == len(everything)
    indices = {int(train[i]["index"]) for i in range(len(train))}
    assert indices.isdisjoint(int(val[i]["index"]) for i in range(len(val)))
    with pytest.raises(DatasetError, match="unknown split"):
        TripletDataset(dataset_dir, "test")


def test_pickles_without_its_arrays_and_loads_in_workers(dataset_dir: Path) -> None:
    ds = TripletDataset(dataset_dir)
    ds[0]  # opens the memory maps here
    assert len(pickle.dumps(ds)) < 20_000
    loader = DataLoader(ds, batch_size=2, num_workers=2)
    batch = next(iter(loader))
    assert batch["images"].shape == (2, 3, 3, 64, 64)
    torch.testing.assert_close(batch["images"][0], ds[0]["images"])


def test_refuses_incomplete_or_tampered_folders(dataset_dir: Path, tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="did not finish"):
        TripletDataset(tmp_path)
    copy = tmp_path / "copy"
    copy.mkdir()
    for f in dataset_dir.iterdir():
        (copy / f.name).write_bytes(f.read_bytes())
    np.save(copy / "images.npy", np.zeros((1, 64, 64, 3), np.uint8))
    ds = TripletDataset(copy)
    with pytest.raises(DatasetError, match="does not match the manifest"):
        ds[0]
    manifest = json.loads((copy / "manifest.json").read_text())
    manifest["version"] = 99
    (copy / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(DatasetError, match="format version 99"):
        TripletDataset(copy)


def test_frame_samples_are_every_frame_with_ground_truth_split_by_time(dataset_dir: Path) -> None:
    train, val, everything = (
        TripletDataset(dataset_dir, s, samples="frames") for s in ("train", "val", "all")
    )
    gt_index = np.load(dataset_dir / "gt_index.npy")
    valid = np.load(dataset_dir / "tof_valid.npy").reshape(len(gt_index), -1).any(axis=1)
    assert len(everything) == int(np.count_nonzero((gt_index >= 0) & valid))
    # More samples than triplet targets: every frame with ground truth counts.
    assert len(everything) > len(TripletDataset(dataset_dir, "all"))
    assert len(train) + len(val) == len(everything) and len(val) > 0
    item = train[0]
    assert item["images"].shape == (1, 3, 64, 64) and item["tof_valid"].shape == (1, 8, 8)
    assert item["gt_depth_m"].shape == (1, 64, 64)
    # No training frame is used by a validation triplet, and validation frames come later.
    triplets = np.load(dataset_dir / "triplets.npy")
    split = np.load(dataset_dir / "split.npy")
    val_rows = set(triplets[split == 1].reshape(-1).tolist())
    train_rows = {int(train[i]["index"]) for i in range(len(train))}
    assert train_rows.isdisjoint(val_rows)
    stamps = np.load(dataset_dir / "stamp_ns.npy")
    val_first = min(stamps[int(val[i]["index"])] for i in range(len(val)))
    assert all(stamps[r] < val_first for r in train_rows)
    images = np.load(dataset_dir / "images.npy", mmap_mode="r")
    np.testing.assert_allclose(
        item["images"][0].permute(1, 2, 0).numpy() * 255, images[int(item["index"])], atol=1e-3
    )


def test_frame_samples_need_ground_truth(tmp_path: Path) -> None:
    log = lm.write_log(tmp_path / "log.mcap", lm.LogSpec(frames=12, gt=False))
    ingest_logs([log], tmp_path / "ds", CFG)
    with pytest.raises(DatasetError, match="no ground-truth depth"):
        TripletDataset(tmp_path / "ds", "train", samples="frames")
    with pytest.raises(DatasetError, match="unknown samples"):
        TripletDataset(tmp_path / "ds", "train", samples="pairs")
