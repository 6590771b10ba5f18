"""pose_source=dataset: the self-supervised warp takes the recorded camera poses, the PoseNet
stays as it was, and a dataset or triplet without poses is refused with a clear message."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from trainkit import tiny_train_config

from selftof.data.dataset import TripletDataset
from selftof.errors import UsageError
from selftof.geometry import ShapeError
from selftof.geometry.pose import compose, invert_se3
from selftof.io.checkpoint import load_checkpoint
from selftof.losses.total import self_supervised_loss
from selftof.models.predict import metric_depth
from selftof.train.config import finetune_settings
from selftof.train.system import SelfToFSystem, recorded_source_poses
from selftof.train.trainer import TrainError, train


def _batch(dataset: Path, count: int = 2) -> dict[str, torch.Tensor]:
    data = TripletDataset(dataset, "train", poses=True)
    items = [data[i] for i in range(count)]
    return {key: torch.stack([item[key] for item in items]) for key in items[0]}


def test_the_warp_takes_the_recorded_poses_and_the_pose_net_gets_no_gradient(
    tiny_dataset: Path,
) -> None:
    torch.manual_seed(0)
    cfg = tiny_train_config()
    system = SelfToFSystem(cfg.model, cfg.loss, pose_source="dataset")
    system.eval()  # BatchNorm statistics fixed: the two computations below see the same net
    batch = _batch(tiny_dataset)
    terms = system(batch)
    terms["total"].backward()
    assert all(p.grad is None for p in system.pose_net.parameters())
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in system.depth_net.parameters())

    # The same loss by hand, with the relative poses composed from world_T_cam.
    images, w = batch["images"], batch["world_T_cam"].double()
    truth = [compose(invert_se3(w[:, 1 + off]), w[:, 1]).float() for off in (-1, 1)]
    with torch.no_grad():
        depth_m, disp, _ = metric_depth(
            system.depth_net,
            images[:, 1],
            batch["tof_depth_m"][:, 1:2],
            batch["tof_valid"][:, 1:2],
        )
        expected = self_supervised_loss(
            images[:, 1],
            [images[:, 0], images[:, 2]],
            truth,
            depth_m,
            disp,
            batch["K"],
            batch["tof_depth_m"][:, 1],
            batch["tof_sigma_m"][:, 1],
            batch["tof_valid"][:, 1],
            cfg.loss,
        )
    assert math.isclose(float(terms["total"].detach()), float(expected.total), rel_tol=1e-5)
    # ... and not the loss of the (untrained) PoseNet's poses.
    with torch.no_grad():
        posenet_terms = SelfToFSystem(cfg.model, cfg.loss).eval()
        posenet_terms.load_state_dict(system.state_dict())
        other = posenet_terms(batch)
    assert not math.isclose(float(other["total"]), float(terms["total"].detach()), rel_tol=1e-4)


def test_a_triplet_without_a_pose_is_refused() -> None:
    poses = torch.eye(4, dtype=torch.float64).repeat(2, 3, 1, 1)
    assert [p.shape for p in recorded_source_poses(poses)] == [(2, 4, 4), (2, 4, 4)]
    poses[1, 2, 0, 3] = float("nan")
    with pytest.raises(ShapeError, match=r"1 of 2 triplets .* without a camera pose"):
        recorded_source_poses(poses)
    with pytest.raises(ShapeError, match=r"\(B, 3, 4, 4\)"):
        recorded_source_poses(poses[:, :2])


def test_settings_that_cannot_use_recorded_poses_are_refused() -> None:
    cfg = tiny_train_config()
    with pytest.raises(UsageError, match="one of posenet, dataset, aligned"):
        dataclasses.replace(cfg, pose_source="odometry")
    with pytest.raises(UsageError, match="does not warp"):
        dataclasses.replace(cfg, pose_source="dataset", objective="supervised")
    held = dataclasses.replace(cfg.optim, freeze_depth_steps=10)
    with pytest.raises(UsageError, match="hold would train nothing"):
        dataclasses.replace(cfg, pose_source="dataset", optim=held)


def test_a_fine_tune_with_recorded_poses_gets_its_own_settings() -> None:
    cfg = tiny_train_config(pose_source="dataset")
    tuned, applied = finetune_settings(cfg, {"loss.smoothness_weight"}, pose_trained=False)
    assert tuned.optim.freeze_depth_steps == 0 and tuned.optim.depth_lr_scale == 1.0
    assert tuned.loss.min_reprojection and tuned.loss.auto_mask and tuned.drop_rate == 0.2
    assert tuned.keep_best == "off" and "keep_best=off" in applied
    assert tuned.loss.smoothness_weight == cfg.loss.smoothness_weight  # the user's own kept
    assert not any(a.startswith("loss.smoothness_weight") for a in applied)
    # A blind PoseNet the user asked for gets the hold; unasked, the poses are aligned instead.
    fresh, _ = finetune_settings(tiny_train_config(), {"pose_source"}, pose_trained=False)
    assert fresh.pose_source == "posenet" and fresh.optim.freeze_depth_steps > 0
    assert fresh.keep_best == "on" and not fresh.reserve_holdout_zones
    aligned, applied = finetune_settings(tiny_train_config(), set(), pose_trained=False)
    assert aligned.pose_source == "aligned" and "pose_source=aligned" in applied
    assert aligned.optim.freeze_depth_steps == 0 and aligned.optim.depth_lr_scale == 1.0
    assert aligned.keep_best == "start_or_last" and aligned.reserve_holdout_zones
    # A trained PoseNet in the init: still aligned unasked (its motions start the alignment);
    # asked for, it trains with no hold.
    unasked, _ = finetune_settings(tiny_train_config(), set(), pose_trained=True)
    assert unasked.pose_source == "aligned" and unasked.align_from_posenet
    trained, _ = finetune_settings(tiny_train_config(), {"pose_source"}, pose_trained=True)
    assert trained.pose_source == "posenet" and trained.optim.freeze_depth_steps == 0


def test_training_with_recorded_poses_moves_the_depth_net_only(
    tiny_dataset: Path, init_run: Path, tmp_path: Path
) -> None:
    cfg = tiny_train_config(max_steps=2, pose_source="dataset", log_every_steps=1)
    summary = train([tiny_dataset], tmp_path / "run", cfg, init=init_run)
    assert summary.steps == 2 and summary.model_file is not None
    before = load_checkpoint(init_run)["model"]
    after = load_checkpoint(summary.model_file)["model"]

    def floats(prefix: str) -> list[str]:
        return [k for k, v in after.items() if k.startswith(prefix) and v.is_floating_point()]

    assert floats("pose_net.") and all(after[k].equal(before[k]) for k in floats("pose_net."))
    assert any(not after[k].equal(before[k]) for k in floats("depth_net."))
    lines = (tmp_path / "run" / "metrics.jsonl").read_text().split("\n")
    steps = [r for r in map(json.loads, filter(None, lines)) if r["kind"] == "step"]
    assert steps and all(math.isfinite(r["photometric"]) for r in steps)


def test_a_dataset_with_a_frame_without_a_pose_is_refused_before_the_run(
    tiny_dataset: Path, tmp_path: Path
) -> None:
    copy = tmp_path / "gap"
    shutil.copytree(tiny_dataset, copy)
    rows = TripletDataset(copy, "train", poses=True).frame_rows
    poses = np.load(copy / "world_T_cam.npy")
    poses[int(rows[0, 2])] = np.nan  # a source frame of the first training triplet
    np.save(copy / "world_T_cam.npy", poses)
    cfg = tiny_train_config(max_steps=1, pose_source="dataset")
    with pytest.raises(TrainError, match="frames of its train triplets have no camera pose"):
        train([copy], tmp_path / "run", cfg)
    assert not (tmp_path / "run").exists()
