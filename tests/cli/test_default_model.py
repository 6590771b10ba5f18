"""The bundled default model from the command line: fine-tuning from it with `--init default`."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner, Result
from unit.models.defaultkit import bundle_tiny_default, unbundled_dir, use_default_dir

from selftof.io.checkpoint import load_checkpoint
from selftof.models.loading import load_depth_model
from selftof_cli.main import cli

SMALL = ["--preset", "cpu", "--size", "64x64", "--batch-size", "2", "--workers", "0"]


def _fine_tune_default(
    tiny_dataset: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, *extra: str
) -> tuple[Path, Path, Result]:
    """Bundle a tiny default, train 2 steps from `--init default`; return file, run, result."""
    file = bundle_tiny_default(tmp_path / "default")
    use_default_dir(monkeypatch, file.parent)
    run = tmp_path / "ft"
    args = ["train", str(tiny_dataset), "-o", str(run), *SMALL, "--max-steps", "2"]
    result = CliRunner().invoke(cli, [*args, "--init", "default", "--precision", "fp32", *extra])
    assert result.exit_code == 0, result.output
    return file, run, result


def test_init_default_fine_tunes_the_bundled_network(
    tiny_dataset: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The bundle has no trained PoseNet, so the fine-tune aligns its poses on the bundled
    # DepthNet's depth (few alignment steps here, which pin no motion down: the gate on that is
    # off); model.pt is the last weights (the default keeps the best, which may be the start).
    quick = ["--set", "align_steps=2", "--set", "keep_best=off", "--set", "align_max_ambiguity=0"]
    file, run, result = _fine_tune_default(tiny_dataset, tmp_path, monkeypatch, *quick)
    # The other fine-tuning defaults still apply, and are said.
    said = "(pose_source=aligned): val_every_steps=25 pose_source=aligned "
    said += "optim.freeze_depth_steps=0"
    assert said in result.output and "reserve_holdout_zones=true" in result.output
    saved = json.loads((run / "config.json").read_text())
    assert saved["pose_source"] == "aligned" and saved["reserve_holdout_zones"] is True
    assert saved["optim"]["depth_lr_scale"] == 1.0 and saved["keep_best"] == "off"
    assert (run / "aligned_poses.npz").is_file()
    # The network is the bundled one (SelfToF*), though --variant's default is selftof.
    assert "training selftof-star" in result.output
    assert saved["model"]["name"] == "selftof-star"
    tuned = load_depth_model(run)
    assert tuned.step == 2 and tuned.config.name == "selftof-star"
    start = load_checkpoint(file)["model"]
    moved = load_checkpoint(run / "model.pt")["model"]
    key = "depth_net.decoder.head.conv.weight"
    assert not moved[key].equal(start[key].float())  # it trained from there


def test_init_default_without_a_bundle_names_the_fix(
    tiny_dataset: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    use_default_dir(monkeypatch, unbundled_dir(tmp_path / "none"))
    run = tmp_path / "ft"
    args = ["train", str(tiny_dataset), "-o", str(run), *SMALL, "--init", "default"]
    result = CliRunner().invoke(cli, args)
    (line,) = result.output.strip().splitlines()
    assert result.exit_code == 1 and "no default model is bundled" in line and "--init" in line
    assert not run.exists()


def test_init_default_holds_the_depth_net_while_the_fresh_pose_net_catches_up(
    tiny_dataset: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from selftof.train.config import FRESH_POSE_FINETUNE

    posenet = ["--set", "pose_source=posenet"]  # the PoseNet, as the user asked, not aligned
    file, run, result = _fine_tune_default(tiny_dataset, tmp_path, monkeypatch, *posenet)
    assert "an untrained PoseNet" in result.output
    saved = json.loads((run / "config.json").read_text())
    for key, value in FRESH_POSE_FINETUNE.items():
        section, field = key.split(".")
        assert saved[section][field] == float(value)
        assert f"{key}={value}" in result.output
    start = load_checkpoint(file)["model"]
    after = load_checkpoint(run / "model.pt")["model"]
    weights = [k for k in start if k.startswith("depth_net.") and k.endswith(".weight")]
    assert len(weights) > 20
    assert all(after[k].equal(start[k].float()) for k in weights), "the DepthNet was held"
    assert any(k.startswith("pose_net.") for k in after)
