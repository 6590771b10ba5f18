"""Shared fixtures."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import pytest

# OpenMP threads that spin while they wait make torch several times slower on a loaded 2-core
# machine (two-step trainings measured 31 s spinning, 11 s sleeping); sleep instead, as the CLI
# does (selftof_cli.main, docs/enhance.md). Set before any test module loads torch.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
# Under pytest-xdist (`-n auto`, pyproject.toml) each worker gets its share of the cores, so the
# workers' torch threads do not outnumber them; a test that sets threads itself still does.
if "PYTEST_XDIST_WORKER_COUNT" in os.environ and "OMP_NUM_THREADS" not in os.environ:
    _workers = max(1, int(os.environ["PYTEST_XDIST_WORKER_COUNT"]))
    os.environ["OMP_NUM_THREADS"] = str(max(1, (os.cpu_count() or 1) // _workers))

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"


@pytest.fixture
def shared_dir() -> Path:
    """Return ../shared, or skip when it is absent (a user's clone has no shared/)."""
    if not SHARED.is_dir():
        pytest.skip("../shared is not beside this checkout")
    return SHARED


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Return a dataset of a 2 s simulated session at 64x64 model input with ground truth."""
    from selftof.data.config import IngestConfig
    from selftof.data.ingest import ingest_logs
    from selftof.sim.config import CameraConfig, SimConfig
    from selftof.sim.session import simulate_session

    root = tmp_path_factory.mktemp("train-data")
    sim = SimConfig(
        seed=3, frames=60, camera=CameraConfig(width=160, height=120, fx=131.0, fy=131.0)
    )
    log = root / "session.mcap"
    simulate_session(sim, log)
    base = IngestConfig()
    cfg = dataclasses.replace(
        base,
        layout=dataclasses.replace(base.layout, width=64, height=64),
        triplets=dataclasses.replace(base.triplets, stride=2, min_motion=0.0),
    )
    ingest_logs([log], root / "ds", cfg)
    return root / "ds"
