"""reserve_holdout_zones: training never uses the zones the zone hold-out hides, and keep-best
measures the hold-out on exactly those zones over the whole dataset."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from trainkit import tiny_train_config

from selftof.data.dataset import TripletDataset
from selftof.evaluation.holdout import HoldoutConfig, hidden_zones
from selftof.train import selection
from selftof.train.augment import reserved_zones, withhold_reserved_zones
from selftof.train.batches import Augmented, holdout_frames
from selftof.train.trainer import train


def test_the_reserved_zones_are_the_hold_outs_of_each_frame(tiny_dataset: Path) -> None:
    data = TripletDataset(tiny_dataset, "train")
    item = data[3]
    reserved = reserved_zones(item["tof_valid"], item["frame_rows"]).numpy()
    cfg = HoldoutConfig()
    expected = hidden_zones(item["tof_valid"].numpy(), item["frame_rows"].numpy(), cfg.share, 0)
    assert np.array_equal(reserved, expected)
    assert reserved.any(axis=(1, 2)).all()  # every frame of the session has zones to hide
    # The same frame reserves the same zones as the target of one triplet or a source of another.
    rows = data.frame_rows
    target = int(rows[3, 1])
    where = np.argwhere(rows == target)
    other = next((i, j) for i, j in where if (i, j) != (3, 1))
    again = data[int(other[0])]
    assert np.array_equal(
        reserved_zones(again["tof_valid"], again["frame_rows"])[other[1]].numpy(), reserved[1]
    )


def test_withheld_zones_are_invalid_and_zero_everywhere(tiny_dataset: Path) -> None:
    item = TripletDataset(tiny_dataset, "train")[0]
    out = withhold_reserved_zones(item)
    reserved = reserved_zones(item["tof_valid"], item["frame_rows"])
    assert not out["tof_valid"][reserved].any()
    assert (out["tof_depth_m"][reserved] == 0).all() and (out["tof_sigma_m"][reserved] == 0).all()
    kept = item["tof_valid"] & ~reserved
    assert torch.equal(out["tof_valid"], kept)
    assert torch.equal(out["tof_depth_m"][kept], item["tof_depth_m"][kept])
    with pytest.raises(KeyError, match="frame_rows"):
        withhold_reserved_zones({k: v for k, v in item.items() if k != "frame_rows"})


def test_training_samples_never_carry_a_reserved_zone(tiny_dataset: Path) -> None:
    data = TripletDataset(tiny_dataset, "train")
    cfg = tiny_train_config(reserve_holdout_zones=True, drop_rate=0.0, hflip_p=1.0)
    augmented = Augmented(data, cfg)
    plain = Augmented(data, tiny_train_config(drop_rate=0.0, hflip_p=1.0))
    for index in range(len(data)):
        original = data[index]
        reserved = reserved_zones(original["tof_valid"], original["frame_rows"]).flip(-1)
        sample, control = augmented[(0, index)], plain[(0, index)]  # both mirrored
        assert not sample["tof_valid"][reserved].any()
        assert torch.equal(sample["tof_valid"], control["tof_valid"] & ~reserved)


def test_the_hold_out_set_is_every_frame_with_zones_spread(tiny_dataset: Path) -> None:
    frames = TripletDataset(tiny_dataset, samples="zone_frames")
    valid = np.load(tiny_dataset / "tof_valid.npy")
    assert len(frames) == int(valid.reshape(len(valid), -1).any(axis=1).sum())
    assert len(frames) > len(TripletDataset(tiny_dataset, "all"))  # not only triplet targets
    item = frames[0]
    assert item["images"].shape[0] == 1 and item["frame_rows"].shape == (1,)
    every = holdout_frames([tiny_dataset], 0)
    assert every is not None and len(every) == len(frames)
    spread = holdout_frames([tiny_dataset], 5)
    assert spread is not None and len(spread) == 5
    rows = [int(spread[i]["frame_rows"][0]) for i in range(5)]
    assert rows[0] == int(frames[0]["frame_rows"][0])
    assert rows[-1] == int(frames[len(frames) - 1]["frame_rows"][0])


def test_keep_best_hides_the_reserved_zones_on_the_whole_dataset(
    tiny_dataset: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    seen: list[tuple[list[int], Any]] = []
    real = selection.hidden_zones

    def spy(valid: Any, rows: Any, share: float, seed: int) -> Any:
        seen.append((list(np.asarray(rows)), (share, seed)))
        return real(valid, rows, share, seed)

    monkeypatch.setattr(selection, "hidden_zones", spy)
    cfg = tiny_train_config(
        max_steps=2, reserve_holdout_zones=True, keep_best="on", val_max_frames=0
    )
    summary = train([tiny_dataset], tmp_path / "run", cfg)
    assert summary.selection is not None and summary.selection["kept"]
    every = sorted(
        int(r) for r in TripletDataset(tiny_dataset, samples="zone_frames").frame_rows[:, 0]
    )
    batches = -(-len(every) // cfg.batch_size)
    assert len(seen) >= 2 * batches  # measured at the start and again at the end
    first = sorted(r for rows, _ in seen[:batches] for r in rows)
    assert first == every  # the start measurement: every frame with zones, keyed by its row
    assert {key for _, key in seen} == {(HoldoutConfig().share, HoldoutConfig().seed)}
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert config["reserve_holdout_zones"] is True
