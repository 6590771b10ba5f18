"""The supervised objective: trains the DepthNet on ground truth, leaves the PoseNet, refuses
datasets without ground truth, resumes, and flips the ground truth with the images."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from torch.utils.data import Dataset
from trainkit import tiny_train_config

from selftof.data.dataset import TripletDataset
from selftof.io.checkpoint import load_checkpoint
from selftof.train.augment import hflip_sample
from selftof.train.config import TrainConfig, train_preset
from selftof.train.start import load_train_config
from selftof.train.system import SelfToFSystem
from selftof.train.trainer import TrainError, train


def _cfg(**changes: Any) -> TrainConfig:
    settings: dict[str, Any] = {"max_steps": 2, "log_every_steps": 1, "objective": "supervised"}
    return tiny_train_config(**{**settings, **changes})


def _split(state: dict[str, torch.Tensor], prefix: str) -> dict[str, torch.Tensor]:
    return {k: v for k, v in state.items() if k.startswith(prefix)}


def test_supervised_steps_train_the_depth_net_and_leave_the_pose_net(
    tiny_dataset: Path, tmp_path: Path
) -> None:
    cfg = _cfg(max_steps=1)
    run = tmp_path / "sup"
    first = train([tiny_dataset], run, cfg)
    assert first.steps == 1
    # Resuming restores an optimiser over the DepthNet alone.
    resumed = train([tiny_dataset], run, dataclasses.replace(cfg, max_steps=2), resume=True)
    assert resumed.steps == 2 and resumed.last_val is not None
    assert load_train_config(run).objective == "supervised"
    records = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    steps = [r for r in records if r["kind"] == "step"]
    assert [r["step"] for r in steps] == [1, 2]
    assert all(np.isfinite(r["l1"]) and r["l1"] > 0 and "photometric" not in r for r in steps)

    torch.manual_seed(cfg.seed)  # the trainer seeds torch with cfg.seed before building nets
    fresh = SelfToFSystem(cfg.model, cfg.loss, "supervised").state_dict()
    saved = load_checkpoint(resumed.model_file)["model"]  # type: ignore[arg-type]
    for key, value in _split(fresh, "pose_net.").items():
        torch.testing.assert_close(saved[key], value, rtol=0, atol=0, msg=key)
    changed = [
        key
        for key, value in _split(fresh, "depth_net.").items()
        if value.is_floating_point() and not torch.equal(saved[key], value)
    ]
    assert any(key.startswith("depth_net.decoder.") for key in changed)
    assert any(key.startswith("depth_net.encoder.") for key in changed)


def test_the_pose_net_is_frozen_and_unused() -> None:
    system = SelfToFSystem(train_preset("cpu").model, train_preset("cpu").loss, "supervised")
    assert not any(p.requires_grad for p in system.pose_net.parameters())
    assert all(p.requires_grad for p in system.depth_net.parameters())
    with pytest.raises(ValueError, match="unknown objective"):
        SelfToFSystem(train_preset("cpu").model, train_preset("cpu").loss, "semi")  # type: ignore[arg-type]


def test_a_dataset_without_ground_truth_is_refused_before_anything_is_written(
    tiny_dataset: Path, tmp_path: Path
) -> None:
    no_gt = tmp_path / "no-gt"
    shutil.copytree(tiny_dataset, no_gt)
    manifest = json.loads((no_gt / "manifest.json").read_text())
    manifest["has_gt"] = False
    (no_gt / "manifest.json").write_text(json.dumps(manifest))
    run = tmp_path / "run"
    with pytest.raises(TrainError, match=r"no-gt has no ground-truth depth.*objective=supervised"):
        train([tiny_dataset, no_gt], run, _cfg())
    assert not run.exists()

    class WithoutGroundTruth(Dataset[dict[str, Any]]):
        def __init__(self) -> None:
            self.base = TripletDataset(tiny_dataset)

        def __len__(self) -> int:
            return len(self.base)

        def __getitem__(self, i: int) -> dict[str, Any]:
            item = dict(self.base[i])
            del item["gt_depth_m"]
            return item

    with pytest.raises(TrainError, match="WithoutGroundTruth has no ground-truth depth"):
        train([WithoutGroundTruth()], run, _cfg())
    assert not run.exists()


def test_ground_truth_is_flipped_with_the_images() -> None:
    images = torch.arange(3 * 3 * 2 * 4, dtype=torch.float32).reshape(3, 3, 2, 4)
    gt = torch.tensor([[[1.0, 2.0, 0.0, 4.0], [5.0, 6.0, 7.0, 8.0]]])
    sample = {"images": images, "gt_depth_m": gt, "K": torch.eye(3)}
    flipped = hflip_sample(sample)
    assert flipped["gt_depth_m"].tolist() == [[[4.0, 0.0, 2.0, 1.0], [8.0, 7.0, 6.0, 5.0]]]
    torch.testing.assert_close(flipped["images"], images.flip(-1))


def test_supervised_runs_train_on_every_frame_with_ground_truth(
    tiny_dataset: Path, tmp_path: Path
) -> None:
    frames = TripletDataset(tiny_dataset, "train", samples="frames")
    triplets = TripletDataset(tiny_dataset, "train")
    assert len(frames) > len(triplets)
    cfg = _cfg(max_steps=0, epochs=1, batch_size=4)
    assert cfg.sample_kind == "frames"
    summary = train([tiny_dataset], tmp_path / "frames", cfg)
    # One epoch is a pass over the frames, not the triplets.
    assert summary.steps == len(frames) // 4
    assert summary.last_val is not None
    old = train([tiny_dataset], tmp_path / "triplets", dataclasses.replace(cfg, samples="triplets"))
    assert old.steps == len(triplets) // 4


def test_frame_samples_refuse_self_supervision() -> None:
    from selftof.errors import UsageError

    with pytest.raises(UsageError, match="needs triplets"):
        _cfg(objective="self_supervised", samples="frames")
