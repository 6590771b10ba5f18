"""`selftof train` from the command line, and under torchrun with two processes."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from click.testing import CliRunner

from selftof.io.checkpoint import load_checkpoint
from selftof_cli.main import cli

SMALL = ["--preset", "cpu", "--size", "64x64", "--batch-size", "2", "--workers", "0"]


def test_train_resume_and_refusals(tiny_dataset: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    runner = CliRunner()
    result = runner.invoke(
        cli, ["train", str(tiny_dataset), "-o", str(run), *SMALL, "--max-steps", "1"]
    )
    assert result.exit_code == 0, result.output
    assert "model:" in result.output and (run / "model.pt").is_file()

    again = runner.invoke(cli, ["train", str(tiny_dataset), "-o", str(run), *SMALL])
    assert again.exit_code == 2 and "already holds a run" in again.output

    resumed = runner.invoke(cli, ["train", "--resume", str(run), "--max-steps", "2"])
    assert resumed.exit_code == 0, resumed.output
    assert load_checkpoint(run / "model.pt")["step"] == 2

    bad = runner.invoke(
        cli, ["train", str(tiny_dataset), "-o", str(tmp_path / "x"), "--set", "optim.lr=fast"]
    )
    assert bad.exit_code == 2 and "expected a number" in bad.output


def test_torchrun_two_processes_on_cpu(tiny_dataset: Path, tmp_path: Path) -> None:
    run = tmp_path / "ddp"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--nproc_per_node",
        "2",
        "--master_port",
        "29517",
        "-m",
        "selftof_cli",
        "train",
        str(tiny_dataset),
        "-o",
        str(run),
        "--preset",
        "cpu",
        "--size",
        "64x64",
        "--batch-size",
        "4",
        "--workers",
        "0",
        "--max-steps",
        "2",
        "--device",
        "cpu",
    ]
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    checkpoints = list((run / "checkpoints").glob("*.pt"))
    assert [p.name for p in checkpoints] == ["last.pt"]
    state = load_checkpoint(run / "model.pt")
    assert state["step"] == 2
    # The saved weights keep the plain BatchNorm names.
    assert any(k.endswith("running_mean") for k in state["model"])


def test_max_steps_trains_that_many_steps_on_a_short_session(
    tiny_dataset: Path, tmp_path: Path
) -> None:
    import json

    from selftof.data.dataset import TripletDataset

    # One step an epoch, so the run's epochs bound its steps: without --epochs, --max-steps N
    # gives N epochs (the cpu preset's 20 would stop a 300-step fine-tune at 20 steps).
    batch = str(len(TripletDataset(tiny_dataset, "train")))
    run = tmp_path / "run"
    args = ["train", str(tiny_dataset), "-o", str(run), *SMALL, "--batch-size", batch]
    cheap = ["--precision", "fp32", "--set", "val_max_frames=1"]
    result = CliRunner().invoke(cli, [*args, "--max-steps", "3", *cheap])
    assert result.exit_code == 0, result.output
    assert "trained 3 steps (3 epochs)" in result.output
    saved = json.loads((run / "config.json").read_text())
    assert saved["epochs"] == 3 and saved["max_steps"] == 3 and saved["val_every_steps"] == 1
    # With --epochs, whichever ends first.
    again = tmp_path / "again"
    args = ["train", str(tiny_dataset), "-o", str(again), *SMALL, "--batch-size", batch]
    result = CliRunner().invoke(cli, [*args, "--max-steps", "5", "--epochs", "2", *cheap])
    assert result.exit_code == 0, result.output
    assert "trained 2 steps (2 epochs)" in result.output


def test_aligned_poses_without_init_are_refused_before_anything_is_made(
    tiny_dataset: Path, tmp_path: Path
) -> None:
    run = tmp_path / "run"
    args = ["train", str(tiny_dataset), "-o", str(run), *SMALL, "--set", "pose_source=aligned"]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 2
    assert "give --init" in result.output and "training " not in result.output
    assert not run.exists()
