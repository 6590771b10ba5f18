"""Photometric augmentation: images change as another camera's would, nothing else does."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import torch
from trainkit import tiny_train_config

from selftof.errors import UsageError
from selftof.train.augment import photometric
from selftof.train.trainer import train


def _sample(frames: int = 3) -> dict[str, torch.Tensor]:
    gen = torch.Generator().manual_seed(0)
    base = torch.rand(1, 3, 32, 32, generator=gen)
    return {
        "images": base.repeat(frames, 1, 1, 1),
        "tof_depth_m": torch.rand(frames, 8, 8, generator=gen) + 0.5,
        "tof_valid": torch.ones(frames, 8, 8, dtype=torch.bool),
        "K": torch.eye(3),
        "gt_depth_m": torch.rand(1, 32, 32, generator=gen),
    }


def test_it_changes_only_the_images_and_keeps_them_in_range() -> None:
    sample = _sample()
    changed = 0
    for seed in range(20):
        out = photometric(sample, torch.Generator().manual_seed(seed))
        images = out["images"]
        assert images.shape == sample["images"].shape and images.dtype == torch.float32
        assert float(images.min()) >= 0.0 and float(images.max()) <= 1.0
        changed += int(float((images - sample["images"]).abs().mean()) > 0.01)
        for key in ("tof_depth_m", "tof_valid", "K", "gt_depth_m"):
            assert out[key] is sample[key]
    assert changed >= 15


def test_every_frame_of_a_sample_gets_the_same_settings() -> None:
    sample = _sample()
    out = photometric(sample, torch.Generator().manual_seed(3))["images"]
    # Identical input frames stay alike up to the per-pixel noise and JPEG rounding.
    spread = (out[0] - out[1:]).abs().mean()
    shift = (out[0] - sample["images"][0]).abs().mean()
    assert float(spread) < 0.5 * float(shift) + 0.05


def test_it_is_seeded() -> None:
    sample = _sample()
    a = photometric(sample, torch.Generator().manual_seed(5))["images"]
    b = photometric(sample, torch.Generator().manual_seed(5))["images"]
    torch.testing.assert_close(a, b)


def test_a_run_trains_with_it_and_rejects_a_bad_probability(
    tiny_dataset: Path, tmp_path: Path
) -> None:
    cfg = tiny_train_config(max_steps=1, objective="supervised", photometric_aug=1.0)
    assert train([tiny_dataset], tmp_path / "run", cfg).steps == 1
    with pytest.raises(UsageError, match="photometric_aug"):
        dataclasses.replace(cfg, photometric_aug=1.5)
