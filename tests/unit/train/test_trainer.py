"""The training loop: both variants train, resume is exact, signals save, NaN stops cleanly."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
from pathlib import Path

import numpy as np
import pytest
import torch
from trainkit import tiny_train_config

from selftof.errors import CheckpointError, UsageError
from selftof.io.checkpoint import load_checkpoint
from selftof.models.loading import load_depth_model
from selftof.train.config import TrainConfig
from selftof.train.errors import TrainError
from selftof.train.start import load_train_config
from selftof.train.trainer import StepReport, train


def _cfg(variant: str = "selftof", **changes: object) -> TrainConfig:
    settings: dict[str, object] = {"max_steps": 2, "log_every_steps": 1}
    return tiny_train_config(variant, **{**settings, **changes})


@pytest.mark.parametrize("variant", ["selftof", "selftof-star"])
def test_two_steps_train_and_write_a_run(tiny_dataset: Path, tmp_path: Path, variant: str) -> None:
    run = tmp_path / "run"
    summary = train([tiny_dataset], run, _cfg(variant, drop_rate=0.3))
    assert summary.steps == 2 and not summary.interrupted
    assert load_train_config(run).model.name == variant
    records = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    steps = [r for r in records if r["kind"] == "step"]
    assert [r["step"] for r in steps] == [1, 2]
    assert all(np.isfinite(r["total"]) for r in steps)
    assert summary.last_val is not None and 0 < summary.last_val["abs_rel"] < 10
    loaded = load_depth_model(run)
    assert loaded.config.name == variant and loaded.step == 2


def _params(path: Path) -> dict[str, torch.Tensor]:
    return load_checkpoint(path)["model"]


def test_interrupt_then_resume_equals_an_uninterrupted_run(
    tiny_dataset: Path, tmp_path: Path
) -> None:
    cfg = _cfg(max_steps=4, hflip_p=0.5, drop_rate=0.2)
    straight = train([tiny_dataset], tmp_path / "straight", cfg)
    assert straight.steps == 4

    def interrupt_at_two(report: StepReport) -> None:
        if report.step == 2:
            os.kill(os.getpid(), signal.SIGINT)

    run = tmp_path / "interrupted"
    stopped = train([tiny_dataset], run, cfg, progress=interrupt_at_two)
    assert stopped.interrupted and stopped.steps == 2
    assert stopped.model_file is None and stopped.checkpoint is not None
    resumed = train([tiny_dataset], run, load_train_config(run), resume=True)
    assert resumed.steps == 4
    a = _params(straight.model_file)  # type: ignore[arg-type]
    b = _params(resumed.model_file)  # type: ignore[arg-type]
    assert a.keys() == b.keys()
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0, msg=key)


def test_init_fine_tunes_from_another_run(tiny_dataset: Path, tmp_path: Path) -> None:
    first = train([tiny_dataset], tmp_path / "a", _cfg(max_steps=1))
    second = train([tiny_dataset], tmp_path / "b", _cfg(max_steps=1), init=first.model_file)
    assert second.steps == 1
    star = _cfg("selftof-star", max_steps=1)
    with pytest.raises(CheckpointError, match="does not fit"):
        train([tiny_dataset], tmp_path / "c", star, init=first.model_file)


def test_nan_loss_stops_with_a_clear_error(tiny_dataset: Path, tmp_path: Path) -> None:
    # A learning rate this large blows the weights up within a few steps.
    cfg = _cfg(max_steps=6, optim=dataclasses.replace(_cfg().optim, lr=1e30, lr_final=1e30))
    with pytest.raises(TrainError, match=r"loss became (nan|inf)"):
        train([tiny_dataset], tmp_path / "nan", cfg)


def test_batch_larger_than_the_data_is_refused(tiny_dataset: Path, tmp_path: Path) -> None:
    with pytest.raises(TrainError, match="fewer than one batch"):
        train([tiny_dataset], tmp_path / "big", _cfg(batch_size=512))


def test_bad_sizes_are_usage_errors() -> None:
    with pytest.raises(UsageError, match="multiples of 32"):
        _cfg(height=100)
    with pytest.raises(UsageError, match="learning rate"):
        _cfg(optim=dataclasses.replace(_cfg().optim, lr=float("nan")))
