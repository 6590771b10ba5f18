"""Config serialisation and overrides."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import pytest

from selftof.config import apply_overrides, from_dict, to_dict
from selftof.errors import UsageError


@dataclass(frozen=True)
class Inner:
    lr: float = 1e-4
    betas: tuple[float, float] = (0.9, 0.999)


@dataclass(frozen=True)
class Outer:
    name: Literal["selftof", "selftof-star"] = "selftof"
    epochs: int = 40
    flip: bool = True
    grid: tuple[int, ...] = (8, 8)
    device: str | None = None
    optim: Inner = field(default_factory=Inner)


def test_round_trip() -> None:
    cfg = Outer(epochs=3, optim=Inner(lr=0.5))
    data = to_dict(cfg)
    assert data["grid"] == [8, 8]
    assert from_dict(Outer, data) == cfg


def test_overrides_are_typed() -> None:
    cfg = apply_overrides(
        Outer(), ["epochs=5", "optim.lr=1e-3", "flip=false", "name=selftof-star", "device=cpu"]
    )
    assert cfg.epochs == 5 and cfg.optim.lr == 1e-3 and cfg.flip is False
    assert cfg.name == "selftof-star" and cfg.device == "cpu"
    assert apply_overrides(cfg, ["device=none"]).device is None
    assert apply_overrides(cfg, ["optim.betas=0.8,0.9"]).optim.betas == (0.8, 0.9)


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("epochs=many", "expected an integer"),
        ("name=monodepth3", "is not one of"),
        ("optim.momentum=1", "unknown config key"),
        ("nope.lr=1", "unknown config section"),
        ("epochs", "key=value"),
    ],
)
def test_bad_overrides_are_usage_errors(override: str, message: str) -> None:
    with pytest.raises(UsageError, match=message):
        apply_overrides(Outer(), [override])


def test_unknown_keys_in_saved_config_are_refused() -> None:
    with pytest.raises(UsageError, match="unknown key"):
        from_dict(Outer, {"epochs": 1, "colour": "red"})
