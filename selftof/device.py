"""Choose where and in what precision a network runs: the one rule training and inference use.

`resolve_device` turns a device name into a torch device that exists; `autocast_dtype` turns a
precision setting into the autocast dtype for that device, from what the hardware really has:
bf16 on CUDA GPUs that support it; on a CPU bf16 only with AMX or AVX-512 BF16 (2-3x faster
than fp32 on Sapphire Rapids, this project's machines), fp32 everywhere else (an AVX-512 CPU
without native bf16 emulates it: 6x slower than fp32 measured on such a machine).
"""

from __future__ import annotations

import torch

from selftof.errors import UsageError

__all__ = ["PRECISIONS", "autocast_dtype", "cpu_has_native_bf16", "resolve_device"]

PRECISIONS: tuple[str, ...] = ("auto", "fp32", "bf16", "fp16")
"""Precision settings: auto (the rule above), or a fixed autocast dtype (fp32: none)."""


def resolve_device(name: str) -> torch.device:
    """Return the device `name` asks for: auto (a GPU when there is one), cpu, cuda or cuda:N."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except RuntimeError as err:
        raise UsageError(f"unknown device {name!r}; choose auto, cpu or cuda") from err
    if device.type not in ("cpu", "cuda"):
        raise UsageError(f"unsupported device {name!r}; choose auto, cpu or cuda")
    if device.type == "cuda" and not torch.cuda.is_available():
        raise UsageError(f"--device {name}: no CUDA GPU is available (torch sees none)")
    if device.type == "cuda" and device.index is not None:
        count = torch.cuda.device_count()
        if device.index >= count:
            raise UsageError(
                f"--device {name}: torch sees {count} CUDA GPU(s), cuda:0 to cuda:{count - 1}"
            )
    return device


def cpu_has_native_bf16() -> bool:
    """Return whether the CPU multiplies bf16 in hardware (AMX or AVX-512 BF16)."""
    capabilities = getattr(torch.cpu, "get_capabilities", None)
    if capabilities is None:
        return False
    found = capabilities()
    return bool(found.get("amx_bf16") or found.get("avx512_bf16"))


def autocast_dtype(precision: str, device: torch.device) -> torch.dtype | None:
    """Return the autocast dtype for `precision` on `device`, None for plain float32.

    auto picks bf16 where it is fast: GPUs that support it, and CPUs with AMX or AVX-512 BF16;
    float32 elsewhere, where bf16 would be emulated and slow. fp16 is meant for GPUs (training
    then scales its loss).
    """
    if precision not in PRECISIONS:
        raise UsageError(f"unknown precision {precision!r}; choose {', '.join(PRECISIONS)}")
    if precision == "fp32":
        return None
    if precision == "bf16":
        return torch.bfloat16
    if precision == "fp16":
        return torch.float16
    if device.type == "cuda":
        return torch.bfloat16 if torch.cuda.is_bf16_supported() else None
    if device.type == "cpu":
        return torch.bfloat16 if cpu_has_native_bf16() else None
    return None
