"""Issue #12's levers from the command line: supervised pretraining of the residual head on
simulated ground truth, self-supervised fine-tuning from it, and the result loads and scores."""

from __future__ import annotations

import json
from pathlib import Path

import torch
from click.testing import CliRunner

from selftof.io.checkpoint import load_checkpoint
from selftof.models.loading import load_depth_model
from selftof_cli.main import cli

SMALL = ["--preset", "cpu", "--size", "64x64", "--batch-size", "2", "--workers", "0"]


def _steps(run: Path) -> list[dict[str, float]]:
    lines = (run / "metrics.jsonl").read_text().splitlines()
    return [r for r in map(json.loads, lines) if r["kind"] == "step"]


def test_pretrain_supervised_then_fine_tune_then_evaluate(
    tiny_dataset: Path, tmp_path: Path
) -> None:
    runner = CliRunner()
    pre, ft = tmp_path / "pre", tmp_path / "ft"
    levers = ["--set", "objective=supervised", "--set", "model.head=residual"]
    args = ["train", str(tiny_dataset), "-o", str(pre), *SMALL, "--max-steps", "2", *levers]
    result = runner.invoke(cli, args)
    assert result.exit_code == 0, result.output
    config = json.loads((pre / "config.json").read_text())
    assert config["objective"] == "supervised" and config["model"]["head"] == "residual"
    assert all("l1" in r and "photometric" not in r for r in _steps(pre))

    # Fine-tune from the run: the network (residual head) comes with the checkpoint, the
    # objective is the default self-supervised one; its PoseNet was never trained, so the poses
    # are aligned on the pretrained depth instead (few alignment steps here, which pin no
    # motion down: the gate on that is off).
    args = ["train", str(tiny_dataset), "-o", str(ft), *SMALL, "--max-steps", "2", "--init"]
    quick = ["--set", "align_steps=3", "--set", "keep_best=off", "--set", "align_max_ambiguity=0"]
    result = runner.invoke(cli, [*args, str(pre), *quick])
    assert result.exit_code == 0, result.output
    config = json.loads((ft / "config.json").read_text())
    assert config["objective"] == "self_supervised" and config["model"]["head"] == "residual"
    assert config["pose_source"] == "aligned"
    assert all("photometric" in r and "l1" not in r for r in _steps(ft))
    before = load_checkpoint(pre / "model.pt")["model"]
    after = load_checkpoint(ft / "model.pt")["model"]
    depth = [k for k in before if k.startswith("depth_net.") and k.endswith(".weight")]
    assert any(not torch.equal(before[k], after[k]) for k in depth)  # the DepthNet trained

    loaded = load_depth_model(ft)
    assert loaded.config.head == "residual" and loaded.step == 2

    out = tmp_path / "eval"
    args = ["evaluate", str(tiny_dataset), "--model", str(ft), "-o", str(out)]
    more = ["--methods", "selftof,bilinear", "--max-frames", "2", "--figure-frames", "0"]
    result = runner.invoke(cli, [*args, *more])
    assert result.exit_code == 0, result.output
    data = json.loads((out / "metrics.json").read_text())
    scored = {r["method"] for r in data["results"] if r["abs_rel"] is not None}
    assert {"selftof", "bilinear"} <= scored


def test_supervised_training_without_ground_truth_is_a_one_line_error(
    tiny_dataset: Path, tmp_path: Path
) -> None:
    no_gt = tmp_path / "no-gt"
    no_gt.mkdir()
    for path in tiny_dataset.iterdir():
        (no_gt / path.name).symlink_to(path)
    manifest = json.loads((tiny_dataset / "manifest.json").read_text())
    (no_gt / "manifest.json").unlink()
    (no_gt / "manifest.json").write_text(json.dumps({**manifest, "has_gt": False}))
    run = tmp_path / "run"
    args = ["train", str(no_gt), "-o", str(run), *SMALL, "--set", "objective=supervised"]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 1, result.output
    (line,) = [x for x in result.output.splitlines() if x.startswith("error:")]
    assert "no ground-truth depth" in line
    assert not run.exists()
