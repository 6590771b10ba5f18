"""benchmarks/pose_pretraining.py: a trained PoseNet scored on a session's triplets beside the
true motion's size and the aligned poses a fine-tune study recorded."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from trainkit import tiny_train_config

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import pose_pretraining

from selftof.errors import SelftofError
from selftof.models.export import export_depth_model
from selftof.train.trainer import train


def test_a_pose_run_is_scored_with_the_true_motion_and_the_aligned_poses(
    tiny_dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sup = train(
        [tiny_dataset], tmp_path / "sup", tiny_train_config(max_steps=1, objective="supervised")
    )
    pose_cfg = tiny_train_config(max_steps=1, objective="supervised_pose")
    pose = train([tiny_dataset], tmp_path / "pose", pose_cfg, init=sup.model_file).model_file
    study = tmp_path / "study" / tiny_dataset.name
    study.mkdir(parents=True)
    (study / "result.json").write_text(
        json.dumps({"aligned_pose": {"rot_deg": 0.5, "tr_deg": 9.0}})
    )
    out = tmp_path / "rows.json"
    args = [
        "--model",
        str(pose),
        "--session",
        str(tiny_dataset),
        "--aligned",
        str(tmp_path / "study"),
    ]
    assert pose_pretraining.main([*args, "--json", str(out)]) == 0
    (row,) = json.loads(out.read_text())
    assert row["pairs"] > 0 and 0 <= row["rot_deg"] <= 180 and 0 <= row["tr_deg"] <= 180
    assert row["true_rot_deg"] > 0 and row["aligned"] == {"rot_deg": 0.5, "tr_deg": 9.0}
    table = capsys.readouterr().out
    assert (
        f"| {tiny_dataset.name} |" in table and "| 0.50 / 9.0 |" in table and "mean of 1" in table
    )
    # An export without a PoseNet is refused in one sentence.
    depth_only = export_depth_model(sup.model_file, tmp_path / "depth.pt").output
    with pytest.raises(SelftofError, match="holds no PoseNet"):
        pose_pretraining.score(str(depth_only), tiny_dataset)
