"""`selftof ingest`: options, the summary, one-line refusals."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from click.testing import CliRunner
from unit.io import logmaker as lm

from selftof_cli.main import cli


def test_ingest_writes_a_dataset_and_summarises(tmp_path: Path) -> None:
    log = lm.write_log(tmp_path / "a.mcap", lm.LogSpec(frames=20, camera="jpeg", corrupt=(4,)))
    out = tmp_path / "ds"
    args = ["ingest", str(log), "-o", str(out), "--stride", "2", "--offset-s", "0.1"]
    result = CliRunner().invoke(cli, [*args, "--size", "128x64", "--transpose-zones"])
    assert result.exit_code == 0, result.output
    assert "19 camera frames read" in result.output and "1 corrupt camera frames" in result.output
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["image_size"] == {"width": 128, "height": 64}
    assert manifest["config"]["layout"]["transpose"] is True
    assert np.load(out / "images.npy", mmap_mode="r").shape == (19, 64, 128, 3)
    again = CliRunner().invoke(cli, args)
    assert again.exit_code == 2 and "--force" in again.output


def test_ingest_of_a_foreign_bag_fails_in_one_line(shared_dir: Path, tmp_path: Path) -> None:
    bag = shared_dir / "fixtures" / "rosbag2" / "sqlite3_talker"
    result = CliRunner().invoke(cli, ["ingest", str(bag), "-o", str(tmp_path / "ds")])
    assert result.exit_code == 1
    (line,) = result.output.strip().splitlines()
    assert (
        line.startswith("error: no camera topic found") and "/topic (std_msgs/msg/String)" in line
    )
    assert not (tmp_path / "ds").exists()


def test_ingest_option_errors_are_usage_errors(tmp_path: Path) -> None:
    log = lm.write_log(tmp_path / "a.mcap", lm.LogSpec(frames=4, camera_info=False))
    out = str(tmp_path / "ds")
    for extra, text in (
        ([], "--intrinsics"),
        (["--intrinsics", "1,2,3"], "takes 4 numbers"),
        (["--intrinsics", "160,160,79.5,59.5", "--size", "250"], "equal zones"),
        (["--intrinsics", "160,160,79.5,59.5", "--layout", "nofile.json"], "--layout"),
        (["--intrinsics", "160,160,79.5,59.5", "--tof-topic", "/x"], "no such topic"),
    ):
        result = CliRunner().invoke(cli, ["ingest", str(log), "-o", out, *extra])
        assert result.exit_code == 2, (extra, result.output)
        assert text in result.output and len(result.output.strip().splitlines()) == 1
