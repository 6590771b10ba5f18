"""The one precision rule of training and inference, on faked CPU flags and GPUs."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from selftof.device import autocast_dtype, cpu_has_native_bf16, resolve_device
from selftof.errors import UsageError

CPU = torch.device("cpu")


def _fake_cpu(monkeypatch: pytest.MonkeyPatch, **flags: bool) -> None:
    monkeypatch.setattr(torch.cpu, "get_capabilities", lambda: dict(flags), raising=False)


@pytest.mark.parametrize(
    ("flags", "expected"),
    [
        ({"amx_bf16": True, "avx512": True}, torch.bfloat16),  # Sapphire Rapids
        ({"avx512_bf16": True, "avx512": True}, torch.bfloat16),  # Cooper Lake, Zen 4
        ({"avx512": True}, None),  # Skylake-SP, Ice Lake: AVX-512 but bf16 emulated
        ({"avx2": True}, None),  # Zen 2/3, laptops
        ({}, None),
    ],
)
def test_auto_picks_bf16_only_on_cpus_that_multiply_it_natively(
    monkeypatch: pytest.MonkeyPatch, flags: dict[str, bool], expected: torch.dtype | None
) -> None:
    _fake_cpu(monkeypatch, **flags)
    assert cpu_has_native_bf16() is (expected is not None)
    assert autocast_dtype("auto", CPU) is expected


def test_a_torch_without_capabilities_means_fp32(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delattr(torch.cpu, "get_capabilities", raising=False)
    assert autocast_dtype("auto", CPU) is None


@pytest.mark.parametrize("supported", [True, False])
def test_auto_on_cuda_follows_the_gpu(monkeypatch: pytest.MonkeyPatch, supported: bool) -> None:
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda *a, **k: supported)
    expected = torch.bfloat16 if supported else None
    assert autocast_dtype("auto", torch.device("cuda")) is expected


def test_fixed_precisions_and_unknown_ones(monkeypatch: pytest.MonkeyPatch) -> None:
    _fake_cpu(monkeypatch, avx2=True)
    assert autocast_dtype("fp32", CPU) is None
    assert autocast_dtype("bf16", CPU) is torch.bfloat16
    assert autocast_dtype("fp16", CPU) is torch.float16
    with pytest.raises(UsageError, match="unknown precision"):
        autocast_dtype("int8", CPU)


def test_training_uses_the_same_rule(
    monkeypatch: pytest.MonkeyPatch, tiny_dataset: Path, tmp_path: Path
) -> None:
    # Before: training picked bf16 on any AVX-512 CPU, inference only on AMX / AVX-512 BF16.
    from trainkit import tiny_train_config

    import selftof.train.trainer as trainer

    seen: list[torch.dtype | None] = []
    real = trainer.autocast_dtype

    def spy(precision: str, device: torch.device) -> torch.dtype | None:
        seen.append(real(precision, device))
        return seen[-1]

    _fake_cpu(monkeypatch, avx512=True)
    monkeypatch.setattr(trainer, "autocast_dtype", spy)
    cfg = tiny_train_config(max_steps=1, precision="auto")
    trainer.train([tiny_dataset], tmp_path / "run", cfg)
    assert seen == [None]


def test_devices_that_do_not_exist_are_usage_errors(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_device("auto") == CPU
    for name, text in (("banana", "unknown device"), ("cuda", "no CUDA GPU")):
        with pytest.raises(UsageError, match=text):
            resolve_device(name)
