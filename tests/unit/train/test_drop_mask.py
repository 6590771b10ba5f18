"""Zone drops in training: a new mask each epoch (default) or one per sample all run."""

from __future__ import annotations

import pytest
import torch

from selftof.errors import UsageError
from selftof.train.batches import Augmented
from selftof.train.config import TrainConfig


def _samples(n: int) -> list[dict[str, torch.Tensor]]:
    return [
        {
            "images": torch.zeros(3, 3, 8, 8),
            "tof_depth_m": torch.ones(3, 8, 8),
            "tof_valid": torch.ones(3, 8, 8, dtype=torch.bool),
            "K": torch.eye(3),
        }
        for _ in range(n)
    ]


def _masks(cfg: TrainConfig, epochs: int, index: int) -> list[torch.Tensor]:
    data = Augmented(_samples(4), cfg)  # type: ignore[arg-type]
    return [data[(epoch, index)]["tof_valid"] for epoch in range(epochs)]


def test_the_default_draws_a_new_mask_each_epoch() -> None:
    cfg = TrainConfig(drop_rate=0.4, hflip_p=0.0, photometric_aug=0.0)
    assert cfg.drop_mask == "per_epoch"
    masks = _masks(cfg, 3, 1)
    assert not all(torch.equal(masks[0], m) for m in masks[1:])


def test_a_fixed_mask_is_the_same_every_epoch_and_differs_between_samples() -> None:
    cfg = TrainConfig(drop_rate=0.4, hflip_p=0.0, photometric_aug=0.0, drop_mask="fixed")
    masks = _masks(cfg, 3, 1)
    assert all(torch.equal(masks[0], m) for m in masks[1:])
    assert not torch.equal(masks[0], _masks(cfg, 1, 2)[0])
    # One mask for every frame of the sample, and some zones dropped.
    assert torch.equal(masks[0][0], masks[0][2]) and 0 < int(masks[0][0].sum()) < 64


def test_an_unknown_mask_mode_is_refused() -> None:
    with pytest.raises(UsageError, match="drop_mask"):
        TrainConfig(drop_mask="sometimes")  # type: ignore[arg-type]
