"""The example that reads a simulated log back runs and shows what it promises."""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

import pytest

from selftof.sim import CameraConfig, SimConfig, simulate_session

EXAMPLE = Path(__file__).resolve().parents[3] / "examples" / "read_simulated_log.py"


def test_read_simulated_log_example(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    log = tmp_path / "s.mcap"
    simulate_session(
        SimConfig(frames=8, camera=CameraConfig(width=64, height=48, fx=52.5, fy=52.5)), log
    )
    monkeypatch.setattr(sys, "argv", ["read_simulated_log.py", str(log)])
    runpy.run_path(str(EXAMPLE), run_name="__main__")
    out = capsys.readouterr().out
    assert "/camera/color/image_raw" in out and "30.00 Hz" in out
    assert "zone distance / GT median" in out
    assert len([line for line in out.splitlines() if line.count("/") == 8]) == 8
