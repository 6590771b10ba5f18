"""Fixtures of the training tests."""

from __future__ import annotations

from pathlib import Path

import pytest
from trainkit import tiny_train_config

from selftof.train.trainer import train


@pytest.fixture(scope="session")
def init_run(tiny_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Return the model.pt of a 1-step supervised run on `tiny_dataset`: a trained-looking init
    checkpoint (its PoseNet untrained) for the fine-tuning tests. Tests must not change it."""
    run = tmp_path_factory.mktemp("init") / "sup"
    train([tiny_dataset], run, tiny_train_config(max_steps=1, objective="supervised"))
    return run / "model.pt"
