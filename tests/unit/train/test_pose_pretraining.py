"""supervised_pose trains the PoseNet alone on ground-truth poses; a fine-tune keeps the weights
best by the zone hold-out and says what the signals did."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import torch
from trainkit import tiny_train_config

from selftof.io.checkpoint import load_checkpoint
from selftof.models.loading import init_pose_trained
from selftof.train.trainer import TrainError, train


def _weights(state: dict[str, torch.Tensor], prefix: str) -> dict[str, torch.Tensor]:
    return {k: v for k, v in state.items() if k.startswith(prefix) and v.is_floating_point()}


def test_supervised_pose_trains_the_pose_net_and_holds_the_depth_net(
    tiny_dataset: Path, init_run: Path, tmp_path: Path
) -> None:
    assert not init_pose_trained(init_run)  # a supervised run's PoseNet is untrained
    cfg = tiny_train_config(max_steps=2, objective="supervised_pose", log_every_steps=1)
    summary = train([tiny_dataset], tmp_path / "pose", cfg, init=init_run)
    assert summary.steps == 2 and summary.model_file is not None
    val = summary.last_val
    assert val is not None and val["count"] > 0 and 0 <= val["rot_deg"] < 180
    assert val["translation_m"] > 0
    records = [
        json.loads(x) for x in (tmp_path / "pose" / "metrics.jsonl").read_text().split("\n") if x
    ]
    steps = [r for r in records if r["kind"] == "step"]
    assert all(r["rotation_rad"] > 0 and r["translation_m"] > 0 for r in steps)
    start = load_checkpoint(init_run)["model"]
    after = load_checkpoint(summary.model_file)["model"]
    for key, value in _weights(start, "depth_net.").items():
        assert after[key].equal(value), key
    for key in ("running_mean", "running_var"):  # the frozen DepthNet's BatchNorm did not move
        stats = [k for k in start if k.startswith("depth_net.") and k.endswith(key)]
        assert stats and all(after[k].equal(start[k]) for k in stats)
    moved = [k for k, v in _weights(start, "pose_net.").items() if not after[k].equal(v)]
    assert len(moved) > 10
    assert init_pose_trained(summary.model_file)


@pytest.mark.parametrize("pose_init", ["depth", "fresh"])
def test_pose_init_says_where_an_untrained_pose_net_starts(
    tiny_dataset: Path, init_run: Path, tmp_path: Path, pose_init: str
) -> None:
    from selftof.models.loading import init_pose_from_depth
    from selftof.train.start import start_weights
    from selftof.train.system import SelfToFSystem

    cfg = tiny_train_config(objective="supervised_pose", pose_init=pose_init)
    system = SelfToFSystem(cfg.model, cfg.loss, objective="supervised_pose")
    start_weights(system, cfg, tmp_path / "last.pt", False, init_run)
    spread = SelfToFSystem(cfg.model, cfg.loss, objective="supervised_pose")
    spread.load_state_dict(system.state_dict())
    init_pose_from_depth(spread.pose_net, spread.depth_net)
    after = system.pose_net.state_dict()
    first_conv = "encoder.conv1.weight"
    untrained = load_checkpoint(init_run)["model"][f"pose_net.{first_conv}"]
    spread_conv = spread.pose_net.state_dict()[first_conv]
    assert not untrained.equal(spread_conv)
    # fresh: the init file's untrained (random) PoseNet; depth: the DepthNet's conv, spread
    assert after[first_conv].equal(untrained if pose_init == "fresh" else spread_conv)


@pytest.mark.parametrize(
    "setting", [{"objective": "supervised_pose"}, {"pose_source": "dataset"}], ids=str
)
def test_a_run_on_poses_refuses_a_dataset_without_them(
    tiny_dataset: Path, tmp_path: Path, setting: dict[str, str]
) -> None:
    copy = tmp_path / "no-pose"
    shutil.copytree(tiny_dataset, copy)
    manifest = json.loads((copy / "manifest.json").read_text())
    manifest["has_pose"] = False
    (copy / "manifest.json").write_text(json.dumps(manifest))
    cfg = tiny_train_config(max_steps=1, **setting)
    ((key, value),) = setting.items()
    with pytest.raises(TrainError, match=f"no camera poses, which {key}={value} needs"):
        train([copy], tmp_path / "run", cfg)
    assert not (tmp_path / "run").exists()


def test_a_fine_tune_keeps_the_weights_best_by_the_zone_holdout(
    tiny_dataset: Path, init_run: Path, tmp_path: Path
) -> None:
    cfg = tiny_train_config(max_steps=2, keep_best="on", log_every_steps=1)
    summary = train([tiny_dataset], tmp_path / "ft", cfg, init=init_run)
    selection = summary.selection
    assert selection is not None and selection["kept"]
    start, best, last = selection["start"], selection["best"], selection["last"]
    assert (start["step"], last["step"]) == (0, 2)
    assert best["holdout_abs_rel"] == min(start["holdout_abs_rel"], last["holdout_abs_rel"])
    assert start["photometric"] > 0 and last["photometric"] > 0
    saved = load_checkpoint(summary.model_file)  # type: ignore[arg-type]
    assert saved["selection"] == selection and saved["step"] == best["step"]
    expected = (
        load_checkpoint(init_run)["model"]
        if best["step"] == 0
        else load_checkpoint(tmp_path / "ft" / "checkpoints" / "last.pt")["model"]
    )
    for key, value in _weights(expected, "depth_net.").items():
        assert saved["model"][key].equal(value.float()), key
    records = [
        json.loads(x) for x in (tmp_path / "ft" / "metrics.jsonl").read_text().split("\n") if x
    ]
    assert [r["step"] for r in records if r["kind"] == "signal"] == [0]
    assert any(r["kind"] == "val" and "holdout_abs_rel" in r for r in records)


def test_an_export_carries_a_trained_pose_net_and_says_so(
    tiny_dataset: Path, init_run: Path, tmp_path: Path
) -> None:
    from selftof.errors import CheckpointError
    from selftof.models.export import export_depth_model
    from selftof.train.system import SelfToFSystem

    cfg = tiny_train_config(max_steps=1, objective="supervised_pose")
    pose_run = train([tiny_dataset], tmp_path / "pose", cfg, init=init_run).model_file
    assert pose_run is not None
    depth_only = export_depth_model(init_run, tmp_path / "depth.pt")
    assert depth_only.pose_source is None and not init_pose_trained(depth_only.output)
    both = export_depth_model(init_run, tmp_path / "both.pt", pose_source=pose_run)
    assert both.pose_source == pose_run and init_pose_trained(both.output)
    assert both.bytes > 1.5 * depth_only.bytes
    saved = load_checkpoint(both.output)["model"]
    pose_state = load_checkpoint(pose_run)["model"]
    for key, value in _weights(pose_state, "pose_net.").items():
        torch.testing.assert_close(saved[key].float(), value, atol=1e-2, rtol=1e-3)
    # The export starts a fine-tune whole: DepthNet and PoseNet.
    system = SelfToFSystem(cfg.model, cfg.loss)
    from selftof.models.loading import load_init_weights

    assert load_init_weights(system, both.output).pose == "checkpoint"
    with pytest.raises(CheckpointError, match="no trained PoseNet"):
        export_depth_model(init_run, tmp_path / "bad.pt", pose_source=init_run)
    assert not (tmp_path / "bad.pt").exists()


@pytest.mark.parametrize("from_posenet", [True, False])
def test_an_aligned_fine_tune_starts_from_the_init_pose_nets_motions(
    tiny_dataset: Path, init_run: Path, tmp_path: Path, from_posenet: bool
) -> None:
    from selftof.train.config import finetune_settings

    pose_cfg = tiny_train_config(max_steps=1, objective="supervised_pose")
    pose_run = train([tiny_dataset], tmp_path / "pose", pose_cfg, init=init_run).model_file
    assert pose_run is not None and init_pose_trained(pose_run)
    cfg = tiny_train_config(
        max_steps=1, align_steps=2, align_max_ambiguity=0.0, align_from_posenet=from_posenet
    )
    cfg, applied = finetune_settings(cfg, {"align_from_posenet"}, pose_trained=True)
    assert cfg.pose_source == "aligned" and "pose_source=aligned" in applied
    notices: list[str] = []
    train([tiny_dataset], tmp_path / "ft", cfg, init=pose_run, notice=notices.append)
    aligning = [n for n in notices if n.startswith("aligning the camera poses")]
    assert aligning and all(
        ("from the init PoseNet's motion" in n) == from_posenet for n in aligning
    )
