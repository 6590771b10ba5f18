"""`selftof simulate`: help, a small run, overwrite protection, overrides, bad input."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from click.testing import CliRunner
from rosbags.highlevel import AnyReader

from selftof.io.msgdefs import typestore
from selftof_cli.main import cli

SMALL = ["--frames", "6", "--width", "64", "--height", "48", "--workers", "1"]


def _counts(path: Path) -> dict[str, int]:
    with AnyReader([path], default_typestore=typestore()) as reader:
        return {c.topic: c.msgcount for c in reader.connections}


def test_help_explains_every_option_with_examples() -> None:
    result = CliRunner().invoke(cli, ["simulate", "--help"])
    assert result.exit_code == 0
    for option in (
        "--output",
        "--scene",
        "--seed",
        "--frames",
        "--width",
        "--height",
        "--fx",
        "--fy",
        "--tof-grid",
        "--drop-rate",
        "--range-noise / --no-range-noise",
        "--image-format",
        "--tof-format",
        "--format",
        "--workers",
        "--set",
        "--force",
    ):
        assert option in result.output, option
    assert "Example:" in result.output
    assert "selftof simulate -o demo.mcap\n" in result.output


def test_writes_a_log_and_refuses_to_overwrite_without_force(tmp_path: Path) -> None:
    out = tmp_path / "s.mcap"
    runner = CliRunner()
    result = runner.invoke(cli, ["simulate", "-o", str(out), *SMALL])
    assert result.exit_code == 0, result.output
    assert "6 camera frames" in result.output and "/tof/zones" in result.output
    counts = _counts(out)
    assert counts["/camera/color/image_raw"] == 6 and counts["/ground_truth/pose"] == 6
    before = out.read_bytes()
    again = runner.invoke(cli, ["simulate", "-o", str(out), *SMALL, "--seed", "1"])
    assert again.exit_code == 2 and "--force" in again.output
    assert out.read_bytes() == before
    forced = runner.invoke(cli, ["simulate", "-o", str(out), *SMALL, "--seed", "1", "--force"])
    assert forced.exit_code == 0, forced.output
    assert out.read_bytes() != before


def test_formats_and_overrides(tmp_path: Path) -> None:
    out = tmp_path / "bag"
    args = ["--format", "sqlite3", "--tof-format", "image", "--image-format", "jpeg"]
    result = CliRunner().invoke(
        cli, ["simulate", "-o", str(out), *SMALL, *args, "--set", "tof.rate_hz=30"]
    )
    assert result.exit_code == 0, result.output
    counts = _counts(out)
    assert counts["/camera/color/image_raw/compressed"] == 6
    assert counts["/tof/depth/image_raw"] in (5, 6)  # 30 Hz now, on its own clock
    assert counts["/tof/depth/camera_info"] == counts["/tof/depth/image_raw"]


def test_bad_input_is_one_line_and_exit_2(tmp_path: Path) -> None:
    runner = CliRunner()
    for extra, message in (
        (["--set", "tof.nope=1"], "unknown config key"),
        (["--set", "tof.grid=6"], "4 or 8"),
        (["--frames", "0"], "--frames"),
        (["--set", "frames=0"], "frames must be at least 1"),
    ):
        result = runner.invoke(cli, ["simulate", "-o", str(tmp_path / "x.mcap"), *SMALL, *extra])
        assert result.exit_code == 2, (extra, result.output)
        (line,) = result.output.strip().splitlines()
        assert line.startswith("error: ") and message in line
        assert "Traceback" not in result.output
    assert not (tmp_path / "x.mcap").exists()


def _sim_config(path: Path) -> dict[str, Any]:
    from mcap.reader import make_reader

    with path.open("rb") as f:
        (record,) = [m for m in make_reader(f).iter_metadata() if m.name == "selftof.sim"]
    config: dict[str, Any] = json.loads(record.metadata["config"])
    return config


def test_scene_presets_and_inspect(tmp_path: Path) -> None:
    runner = CliRunner()
    default, simple = tmp_path / "d.mcap", tmp_path / "s.mcap"
    for out, extra in ((default, []), (simple, ["--scene", "simple"])):
        result = runner.invoke(cli, ["simulate", "-o", str(out), *SMALL, *extra])
        assert result.exit_code == 0, result.output
    realistic, clean = _sim_config(default), _sim_config(simple)
    assert realistic["tof"]["mounted_offset"] and realistic["camera"]["motion_blur"]
    assert realistic["tof"]["range_noise"]
    assert not clean["tof"]["mounted_offset"] and not clean["camera"]["motion_blur"]
    assert not clean["tof"]["range_noise"]  # the preset's, since --range-noise was not given
    noisy = tmp_path / "n.mcap"
    result = runner.invoke(
        cli, ["simulate", "-o", str(noisy), *SMALL, "--scene", "simple", "--range-noise"]
    )
    assert result.exit_code == 0 and _sim_config(noisy)["tof"]["range_noise"]
    # The realistic log still reads as a camera + ToF log.
    inspected = runner.invoke(cli, ["inspect", str(default)])
    assert inspected.exit_code == 0, inspected.output
    assert "/tof/zones" in inspected.output and "8x8 zones" in inspected.output
