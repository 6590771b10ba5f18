"""Fine-tuning a residual-head run from an absolute-head checkpoint starts at the base."""

from __future__ import annotations

import dataclasses
import logging
import math
from pathlib import Path

import pytest
import torch
from trainkit import tiny_train_config

from selftof.data.dataset import TripletDataset
from selftof.geometry import bilinear_zones
from selftof.models.loading import load_depth_model
from selftof.train.config import TrainConfig, train_preset
from selftof.train.trainer import train


def _cfg(head: str, lr: float) -> TrainConfig:
    cfg = train_preset("cpu")
    return tiny_train_config(
        model=dataclasses.replace(cfg.model, head=head),
        optim=dataclasses.replace(cfg.optim, lr=lr, lr_final=lr),
        max_steps=1,
        val_max_frames=1,
    )


def test_an_absolute_checkpoint_into_a_residual_run_starts_at_the_base(
    tiny_dataset: Path, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    absolute = train([tiny_dataset], tmp_path / "abs", _cfg("absolute", 1e-4))
    # A learning rate this small leaves the weights as they started (to float precision).
    with caplog.at_level(logging.WARNING, logger="selftof.train"):
        residual = train(
            [tiny_dataset], tmp_path / "res", _cfg("residual", 1e-30), init=absolute.model_file
        )
    assert "residual head starts at zero" in caplog.text
    loaded = load_depth_model(residual.run_dir)
    item = TripletDataset(tiny_dataset)[0]
    image = item["images"][1:2]
    zones, valid = item["tof_depth_m"][1:2, None], item["tof_valid"][1:2, None]
    with torch.no_grad():
        depth = loaded.net.disp_to_depth(loaded.net(image, zones, valid))
    torch.testing.assert_close(depth, bilinear_zones(zones, valid, (64, 64)), rtol=1e-5, atol=0)


def test_a_guided_checkpoint_starts_a_blend_run_with_its_weights_and_a_fresh_gate(
    tiny_dataset: Path, tmp_path: Path
) -> None:
    def cfg(base: str, lr: float) -> TrainConfig:
        run = _cfg("residual", lr)
        model = dataclasses.replace(run.model, residual_base=base, residual_blend_start=0.9)
        return dataclasses.replace(run, model=model)

    guided = train([tiny_dataset], tmp_path / "guided", cfg("guided", 1e-3))
    blend = train([tiny_dataset], tmp_path / "blend", cfg("blend", 1e-30), init=guided.model_file)
    before = load_depth_model(guided.run_dir).net.state_dict()
    after = load_depth_model(blend.run_dir).net.state_dict()
    assert set(after) - set(before) == {"decoder.gate.conv.weight", "decoder.gate.conv.bias"}
    for key, value in before.items():
        if value.is_floating_point() and "running" not in key:
            torch.testing.assert_close(after[key], value, msg=key)
    assert after["decoder.gate.conv.weight"].abs().max() < 1e-20
    torch.testing.assert_close(after["decoder.gate.conv.bias"], torch.tensor([math.log(9.0)]))
