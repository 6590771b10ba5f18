"""Shared helpers of the benchmark scripts: a simulated, ingested dataset and timing."""

from __future__ import annotations

import dataclasses
import platform
import statistics
from pathlib import Path

import torch


def machine() -> str:
    """Describe the machine the figures come from."""
    threads = torch.get_num_threads()
    cpu = platform.processor() or platform.machine()
    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no GPU"
    return f"{cpu}, {threads} torch threads, torch {torch.__version__}, {gpu}"


def simulated_dataset(root: Path, seed: int, frames: int, size: int) -> Path:
    """Simulate one session (default camera) and ingest it at `size` x `size`; return the folder."""
    from selftof.data.config import IngestConfig
    from selftof.data.ingest import ingest_logs
    from selftof.sim.config import SimConfig
    from selftof.sim.session import simulate_session

    log = root / f"session-{seed}.mcap"
    if not log.exists():
        simulate_session(SimConfig(seed=seed, frames=frames), log)
    out = root / f"ds-{seed}-{size}"
    if not out.exists():
        base = IngestConfig()
        cfg = dataclasses.replace(
            base, layout=dataclasses.replace(base.layout, width=size, height=size)
        )
        ingest_logs([log], out, cfg)
    return out


def median(values: list[float]) -> float:
    """Return the median of a list of figures."""
    return statistics.median(values)
