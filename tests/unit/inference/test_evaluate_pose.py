"""Pose evaluation: the conventions end to end (an oracle PoseNet scores 0, a known perturbation
its angle), and `run_evaluation`'s pose rows, files and notes."""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn
from unit.inference.evalkit import tiny_model

from selftof.data.dataset import TripletDataset
from selftof.evaluation.pose import relative_pose
from selftof.inference.evaluate import EvaluateConfig
from selftof.inference.evaluate_pose import evaluate_poses, pose_triplets
from selftof.inference.evaluate_run import run_evaluation
from selftof.io.checkpoint import load_checkpoint, save_checkpoint
from selftof.models.config import model_preset
from selftof.models.loading import LoadedPoseNet, load_pose_net


@pytest.fixture(scope="module")
def model_run(tmp_path_factory: pytest.TempPathFactory, tiny_dataset: Path) -> Path:
    return tiny_model(tmp_path_factory, tiny_dataset)


class OraclePoseNet(nn.Module):
    """Answer src_T_tgt from the dataset's own poses (each image is looked up by its pixels),
    turned by `error_deg` about x: a PoseNet that is right, or off by a known angle."""

    def __init__(self, dataset: Path, error_deg: float = 0.0) -> None:
        super().__init__()
        self.anchor = nn.Parameter(torch.zeros(1))  # gives the evaluation a device
        images = np.load(dataset / "images.npy")
        self.rows = {images[r].tobytes(): r for r in range(len(images))}
        self.poses = np.load(dataset / "world_T_cam.npy")
        a = math.radians(error_deg)
        self.turn = np.eye(4)
        self.turn[1:3, 1:3] = [[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]
        self.offsets: list[int] = []

    def _row(self, image: torch.Tensor) -> int:
        pixels = (image.permute(1, 2, 0) * 255).round().to(torch.uint8).numpy()
        return self.rows[pixels.tobytes()]

    def src_T_tgt(
        self, target: torch.Tensor, source: torch.Tensor, offset: int, *zones: torch.Tensor
    ) -> torch.Tensor:
        self.offsets.append(offset)
        out = []
        for tgt, src in zip(target, source, strict=True):
            truth = relative_pose(self.poses[self._row(tgt)], self.poses[self._row(src)])[0]
            out.append(truth @ self.turn)
        return torch.from_numpy(np.stack(out)).float()


def _oracle(dataset: Path, error_deg: float = 0.0) -> LoadedPoseNet:
    size = np.load(dataset / "images.npy", mmap_mode="r").shape[1:3]
    net = OraclePoseNet(dataset, error_deg)
    return LoadedPoseNet(net, model_preset("selftof"), (int(size[0]), int(size[1])), dataset)  # type: ignore[arg-type]


def test_the_truth_scores_zero_and_a_known_error_its_angle(tiny_dataset: Path) -> None:
    right = evaluate_poses(tiny_dataset, _oracle(tiny_dataset), method="m", label="oracle")
    (row,) = right
    triplets = len(pose_triplets(TripletDataset(tiny_dataset, "all", poses=True)))
    assert row.triplets == triplets > 0 and row.pairs == 2 * triplets
    assert row.metrics is not None
    assert row.metrics["rot_deg"] == pytest.approx(0.0, abs=0.02)
    assert row.metrics["tr_deg"] == pytest.approx(0.0, abs=0.05)
    oracle = _oracle(tiny_dataset, error_deg=2.0)
    (off,) = evaluate_poses(tiny_dataset, oracle, method="m", label="off", max_triplets=3)
    assert off.triplets == 3 and off.pairs == 6
    assert off.metrics is not None
    assert off.metrics["rot_deg"] == pytest.approx(2.0, abs=0.02)
    assert off.metrics["rot_deg_median"] == pytest.approx(2.0, abs=0.02)
    assert sorted(set(oracle.net.offsets)) == [-1, 1]  # type: ignore[union-attr]


def test_a_trained_run_gets_pose_rows_in_every_output(
    tiny_dataset: Path, model_run: Path, tmp_path: Path
) -> None:
    cfg = EvaluateConfig(methods=("selftof",), drop_rates=(0.0, 0.4), max_frames=4, figure_frames=0)
    summary = run_evaluation(tiny_dataset, cfg, out_dir=tmp_path / "eval", model=model_run)
    assert [r.drop_rate for r in summary.pose_rows] == [0.0, 0.4]
    assert all(r.pairs == 8 and r.metrics is not None for r in summary.pose_rows)
    assert summary.pose_note is None
    assert "relative pose (8 frame pairs of 4 triplets" in summary.table
    data = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    results = data["pose"]["results"]
    assert [r["drop_rate"] for r in results] == [0.0, 0.4]
    assert all(0.0 <= r["rot_deg"] <= 180.0 and 0.0 <= r["tr_deg"] <= 180.0 for r in results)
    assert "R_pred^T R_gt" in data["pose"]["protocol"]
    rows = list(csv.DictReader(io.StringIO((tmp_path / "eval" / "pose.csv").read_text())))
    assert [float(r["rot_deg"]) for r in rows] == [r["rot_deg"] for r in results]


def test_a_depth_net_only_checkpoint_says_it_has_no_pose_net(
    tiny_dataset: Path, model_run: Path, tmp_path: Path
) -> None:
    state = load_checkpoint(model_run / "model.pt")
    depth_only = {k: v for k, v in state["model"].items() if k.startswith("depth_net.")}
    export = save_checkpoint(tmp_path / "depth.pt", {**state, "model": depth_only})
    assert load_pose_net(export) is None
    assert load_pose_net(model_run) is not None
    cfg = EvaluateConfig(methods=("selftof",), max_frames=2, figure_frames=0)
    summary = run_evaluation(tiny_dataset, cfg, out_dir=tmp_path / "eval", model=export)
    assert summary.pose_rows == ()
    assert summary.pose_note is not None and "holds no PoseNet" in summary.pose_note
    assert "pose: depth.pt holds no PoseNet" in summary.table
    data = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    assert data["pose"]["results"] == [] and "no PoseNet" in data["pose"]["note"]
    assert not (tmp_path / "eval" / "pose.csv").exists()


def test_baselines_alone_write_no_pose_section(tiny_dataset: Path, tmp_path: Path) -> None:
    cfg = EvaluateConfig(methods=("nearest",), max_frames=2, figure_frames=0)
    summary = run_evaluation(tiny_dataset, cfg, out_dir=tmp_path / "eval")
    assert summary.pose_rows == () and summary.pose_note is None
    assert json.loads((tmp_path / "eval" / "metrics.json").read_text())["pose"] is None
