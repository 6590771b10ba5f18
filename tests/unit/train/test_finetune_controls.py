"""Fine-tuning controls: the DepthNet held for the first steps while the PoseNet trains, and the
DepthNet's own learning-rate share; both validated, both honoured by the optimiser."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import pytest
import torch
from torch.utils.data import Subset
from trainkit import tiny_train_config

from selftof.data.dataset import TripletDataset
from selftof.errors import UsageError
from selftof.io.checkpoint import load_checkpoint
from selftof.train.config import OptimConfig, TrainConfig
from selftof.train.schedule import group_lr_scale, param_groups
from selftof.train.system import SelfToFSystem
from selftof.train.trainer import train


def _cfg(**optim: Any) -> TrainConfig:
    return tiny_train_config(
        max_steps=2, log_every_steps=1, optim=dataclasses.replace(OptimConfig(), **optim)
    )


def _changed(before: dict[str, torch.Tensor], after: dict[str, torch.Tensor], prefix: str) -> int:
    return sum(
        1
        for key, value in before.items()
        if key.startswith(prefix)
        and value.is_floating_point()
        and "running_" not in key
        and not torch.equal(after[key], value)
    )


def test_the_depth_net_is_held_for_freeze_depth_steps_and_the_pose_net_trains(
    tiny_dataset: Path, tmp_path: Path
) -> None:
    cfg = _cfg(freeze_depth_steps=2)
    summary = train([tiny_dataset], tmp_path / "run", cfg)
    assert summary.steps == 2
    torch.manual_seed(cfg.seed)  # the trainer seeds torch with cfg.seed before building nets
    fresh = SelfToFSystem(cfg.model, cfg.loss, cfg.objective).state_dict()
    saved = load_checkpoint(summary.model_file)["model"]  # type: ignore[arg-type]
    assert _changed(fresh, saved, "depth_net.") == 0
    assert _changed(fresh, saved, "pose_net.") > 10


def test_after_the_hold_the_depth_net_trains(tiny_dataset: Path, tmp_path: Path) -> None:
    cfg = _cfg(freeze_depth_steps=1)
    summary = train([tiny_dataset], tmp_path / "run", cfg)
    torch.manual_seed(cfg.seed)
    fresh = SelfToFSystem(cfg.model, cfg.loss, cfg.objective).state_dict()
    saved = load_checkpoint(summary.model_file)["model"]  # type: ignore[arg-type]
    assert _changed(fresh, saved, "depth_net.") > 10


def test_group_learning_rates_follow_the_hold_and_the_share() -> None:
    cfg = _cfg(freeze_depth_steps=3, depth_lr_scale=0.1)
    assert [group_lr_scale(cfg, "depth", s) for s in (0, 2, 3, 10)] == [0.0, 0.0, 0.1, 0.1]
    assert [group_lr_scale(cfg, "pose", s) for s in (0, 3)] == [1.0, 1.0]
    system = SelfToFSystem(cfg.model, cfg.loss, cfg.objective)
    groups = param_groups(system)
    assert [g["name"] for g in groups] == ["depth", "pose"]
    counted = sum(len(g["params"]) for g in groups)
    assert counted == len(list(system.parameters()))
    # A supervised run's frozen PoseNet leaves only the depth group.
    supervised = SelfToFSystem(cfg.model, cfg.loss, "supervised")
    assert [g["name"] for g in param_groups(supervised)] == ["depth"]


@pytest.mark.parametrize(
    ("optim", "objective", "match"),
    [
        ({"depth_lr_scale": -0.1}, "self_supervised", "depth_lr_scale"),
        ({"depth_lr_scale": float("nan")}, "self_supervised", "depth_lr_scale"),
        ({"freeze_depth_steps": -1}, "self_supervised", "freeze_depth_steps"),
        ({"freeze_depth_steps": 5}, "supervised", "would train nothing"),
    ],
)
def test_bad_settings_are_refused(optim: dict[str, Any], objective: str, match: str) -> None:
    with pytest.raises(UsageError, match=match):
        tiny_train_config(objective=objective, optim=dataclasses.replace(OptimConfig(), **optim))


@pytest.mark.parametrize(("min_s", "saves_per_epoch"), [(0.0, 1), (float("inf"), 0)])
def test_epoch_ends_save_only_when_the_last_save_is_old_enough(
    tiny_dataset: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    min_s: float,
    saves_per_epoch: int,
) -> None:
    import selftof.train.trainer as trainer

    saved: list[str] = []
    real = trainer.save_checkpoint

    def counting(path: Path, data: dict[str, Any]) -> Path:
        saved.append(Path(path).name)
        return real(path, data)

    monkeypatch.setattr(trainer, "save_checkpoint", counting)
    monkeypatch.setattr(trainer, "EPOCH_SAVE_MIN_S", min_s)
    cfg = dataclasses.replace(_cfg(), max_steps=0, epochs=3)
    # Two triplets (a ready dataset, no validation split): one step an epoch.
    two = Subset(TripletDataset(tiny_dataset, "train"), [0, 1])
    summary = train([two], tmp_path / "run", cfg)
    assert summary.epochs_done == 3 and summary.checkpoint is not None
    # Every epoch end saves when due; otherwise the first one (no save yet) and the run's end.
    expected = 3 if saves_per_epoch else 2
    assert saved.count("last.pt") == expected and saved.count("model.pt") == 1
