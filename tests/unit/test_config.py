"""Config serialisation and overrides."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import pytest
from hypothesis import given
from hypothesis import strategies as st

from selftof.config import (
    apply_overrides,
    check_frame_memory,
    from_dict,
    parse_size,
    to_dict,
)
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


def test_one_size_grammar_width_first() -> None:
    assert parse_size("256") == (256, 256)
    assert parse_size("64x128") == (64, 128)  # width 64, height 128, as image tools write it
    assert parse_size(" 64 X 32 ") == (64, 32)
    for bad in ("", "x", "64x", "x64", "0", "64x0", "-5", "1.5", "64x64x3", "abc"):
        with pytest.raises(UsageError, match="--size"):
            parse_size(bad)


@given(st.integers(1, 10**6), st.integers(1, 10**6))
def test_a_size_reads_back_as_written(width: int, height: int) -> None:
    assert parse_size(f"{width}x{height}") == (width, height)
    assert parse_size(str(width)) == (width, width)


@given(st.text(max_size=12))
def test_any_text_is_a_size_or_one_usage_error(text: str) -> None:
    try:
        width, height = parse_size(text, "--output-size")
    except UsageError as err:
        assert "--output-size" in str(err) and "\n" not in str(err)
    else:
        assert width >= 1 and height >= 1


def test_a_size_whose_memory_cannot_fit_is_refused() -> None:
    check_frame_memory(256, 256, 16, "--size")
    with pytest.raises(UsageError, match=r"--size 100000x100000 needs about .* GB of memory"):
        check_frame_memory(100_000, 100_000, 16, "--size")
