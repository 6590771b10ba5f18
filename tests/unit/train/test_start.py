"""How a run starts (`selftof.train.start.plan_run`): the settings the options give, refusals."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from selftof.config import to_dict
from selftof.errors import UsageError
from selftof.train.start import plan_run


def test_max_steps_alone_sets_the_epochs_and_the_validation_interval(tmp_path: Path) -> None:
    start = plan_run([tmp_path / "ds"], tmp_path / "run", options={"max_steps": 40, "seed": 3})
    assert (start.cfg.max_steps, start.cfg.epochs, start.cfg.val_every_steps) == (40, 40, 2)
    assert start.cfg.seed == 3 and not start.resume and start.init_file is None
    assert start.finetune == () and start.inputs[0] == tmp_path / "ds"
    given = plan_run([tmp_path / "ds"], tmp_path / "run", options={"max_steps": 40, "epochs": 2})
    assert given.cfg.epochs == 2
    assert (
        given.cfg.val_every_steps == plan_run([tmp_path / "ds"], tmp_path / "r").cfg.val_every_steps
    )


def test_set_overrides_come_last_and_bad_settings_are_refused(tmp_path: Path) -> None:
    start = plan_run(
        [tmp_path / "ds"], tmp_path / "run", size="96x64", overrides=["optim.lr=0.5"], lr=0.1
    )
    assert (start.cfg.width, start.cfg.height, start.cfg.optim.lr) == (96, 64, 0.5)
    with pytest.raises(UsageError, match="seed must not be negative"):
        plan_run([tmp_path / "ds"], tmp_path / "run", options={"seed": -1})


def test_a_run_needs_its_directory_and_datasets_and_resume_keeps_its_own(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="-o RUN_DIR"):
        plan_run([tmp_path / "ds"], None)
    with pytest.raises(UsageError, match="at least one DATASET"):
        plan_run([], tmp_path / "run")
    with pytest.raises(UsageError, match="drop -o"):
        plan_run([], tmp_path / "other", resume=tmp_path / "run")
    with pytest.raises(UsageError, match=r"no config\.json"):
        plan_run([], None, resume=tmp_path / "run")


def test_a_resumed_run_keeps_its_config_and_seed(tmp_path: Path) -> None:
    first = plan_run([tmp_path / "ds"], tmp_path / "run", options={"seed": 5})
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps(to_dict(first.cfg)))
    (run / "datasets.json").write_text(json.dumps({"datasets": [str(tmp_path / "ds")]}))
    again = plan_run([], None, resume=run, options={"seed": 9, "max_steps": 7})
    assert again.resume and again.run_dir == run and again.datasets == (tmp_path / "ds",)
    assert again.cfg.seed == 5 and again.cfg.max_steps == 7
