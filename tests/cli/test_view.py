"""`selftof view`: a simulated session with enhanced depth played into an `.rrd` recording.

Until `selftof enhance` exists the enhanced channels are made here as it will add them to a copy
of the log: `/selftof/depth` (32FC1 metres at the model input, the zone layout's crop) and
`/selftof/camera_info`, for every camera frame. Their depth is the ground truth through the
layout, 5 % too far, so the abs-rel the viewer reports is known.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from mcap.reader import make_reader

from selftof.data.config import LayoutConfig
from selftof.data.layout import make_layout
from selftof.io.decode import decode_depth, decode_intrinsics
from selftof.io.reader import open_log
from selftof.io.writer import LogWriter, camera_info_msg, image_msg
from selftof.sim.config import CameraConfig, SimConfig
from selftof.sim.session import simulate_session
from selftof_cli.main import cli

FRAMES = 20
SCALE = 1.05
MODEL_SIZE = 64


def _enhance_stand_in(log: Path, out: Path) -> None:
    """Copy `log` record by record and add enhanced depth for every ground-truth frame."""
    with open_log(log) as reader:
        k = decode_intrinsics(next(reader.messages(["/camera/color/camera_info"])))
        gt = [decode_depth(m) for m in reader.messages(["/ground_truth/depth"])]
    layout = make_layout(LayoutConfig(width=MODEL_SIZE, height=MODEL_SIZE), k, (8, 8))
    depth_k = layout.intrinsics(k)
    with log.open("rb") as f, LogWriter(out, "mcap") as writer:
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for schema, channel, message in make_reader(f).iter_messages():
            if schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(
                    schema.name, schema.encoding, schema.data
                )
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, schemas[schema.id], channel.metadata
                )
            writer.write_raw(channels[channel.id], message.data, message.log_time)
        for frame in gt:
            dense = layout.depth(frame.depth_m) * SCALE
            dense[dense == 0] = np.nan
            stamp, t = frame.stamp_ns, frame.log_time_ns
            writer.write("/selftof/depth", image_msg(stamp, "cam", dense, "32FC1"), t)
            writer.write("/selftof/camera_info", camera_info_msg(stamp, "cam", depth_k), t)


@pytest.fixture(scope="module")
def enhanced(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Return a small enhanced simulated session: 20 frames at 160x120."""
    folder = tmp_path_factory.mktemp("view")
    camera = CameraConfig(width=160, height=120, fx=131.25, fy=131.25)
    simulate_session(SimConfig(frames=FRAMES, camera=camera), folder / "sim.mcap")
    _enhance_stand_in(folder / "sim.mcap", folder / "enhanced.mcap")
    return folder / "enhanced.mcap"


def _headless_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    return env


def test_save_writes_a_recording_rerun_reads(enhanced: Path, tmp_path: Path) -> None:
    out = tmp_path / "out.rrd"
    # A headless run: no display in the environment, a separate process as a user runs it.
    run = subprocess.run(
        [sys.executable, "-m", "selftof_cli", "view", str(enhanced), "--save", str(out)],
        capture_output=True,
        text=True,
        env=_headless_env(),
        check=False,
    )
    assert run.returncode == 0, run.stderr
    assert f"logged {FRAMES} camera frames" in run.stdout
    assert f"{FRAMES} enhanced depth, {FRAMES} ground truth, {FRAMES} poses" in run.stdout
    assert "mean abs-rel 0.05" in run.stdout
    assert out.stat().st_size > 0

    rerun = Path(sys.executable).parent / "rerun"
    if not rerun.is_file():
        rerun = Path(shutil.which("rerun") or "")
    if not rerun.is_file():
        pytest.skip("the rerun CLI is not installed")
    printed = subprocess.run(
        [str(rerun), "rrd", "print", str(out)],
        capture_output=True,
        text=True,
        check=True,
        env={**_headless_env(), "RERUN_ANALYTICS": "0"},
    ).stdout
    expected = {
        # The simulated camera is raw RGB: stored as JPEG; depth as 16-bit PNG.
        "/world/camera/image": ("EncodedImage:blob", "Pinhole:image_from_camera"),
        "/world/camera/image/zones": ("Boxes2D:half_sizes",),
        "/tof/depth": ("DepthImage:buffer",),
        "/world/camera/depth": (
            "EncodedDepthImage:blob",
            "EncodedDepthImage:meter",
            "Pinhole:resolution",
        ),
        "/world/camera/points": ("Points3D:positions", "Points3D:colors"),
        "/world/camera": ("Transform3D:translation",),
        "/gt/depth": ("EncodedDepthImage:blob",),
        "/gt/abs_rel": ("EncodedImage:blob",),
    }
    lines = printed.splitlines()
    for entity, columns in expected.items():
        held = " ".join(line for line in lines if f"- {entity} - " in line)
        assert held, f"{entity} is not in the recording"
        for column in columns:
            assert column in held, f"{entity} has no {column}"


def test_storage_options_reach_the_recording(enhanced: Path, tmp_path: Path) -> None:
    from unit.viz.viewlogs import read_rrd

    out = tmp_path / "out.rrd"
    args = ["view", str(enhanced), "--save", str(out), "--end", "0.1"]
    args += ["--image-format", "raw", "--depth-format", "raw", "--max-points", "50"]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    rows = read_rrd(out)
    assert any(v is not None for v in rows["/world/camera/image"].columns["Image:buffer"])
    assert any(v is not None for v in rows["/gt/depth"].columns["DepthImage:buffer"])
    positions = [p for p in rows["/world/camera/points"].columns["Points3D:positions"] if p]
    assert positions and all(len(p) <= 50 for p in positions)
    png = CliRunner().invoke(cli, [*args[:6], "--image-format", "png", "--force"])
    assert png.exit_code == 0, png.output
    media = read_rrd(out)["/world/camera/image"].columns["EncodedImage:media_type"]
    assert {m[0] for m in media if m} == {"image/png"}


def test_stride_and_time_range(enhanced: Path, tmp_path: Path) -> None:
    out = tmp_path / "out.rrd"
    args = ["view", str(enhanced), "--save", str(out), "--stride", "4", "--end", "0.5"]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    # 30 Hz: frames 0..15 lie within 0.5 s of the start; every 4th: 0, 4, 8, 12.
    assert "logged 4 camera frames" in result.output
    assert "4 enhanced depth, 4 ground truth" in result.output


def test_refuses_to_overwrite_without_force(enhanced: Path, tmp_path: Path) -> None:
    out = tmp_path / "out.rrd"
    args = ["view", str(enhanced), "--save", str(out), "--end", "0.1"]
    assert CliRunner().invoke(cli, args).exit_code == 0
    first = out.read_bytes()
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 2
    assert "--force" in result.output
    assert out.read_bytes() == first
    assert CliRunner().invoke(cli, [*args, "--stride", "2", "--force"]).exit_code == 0
    assert out.read_bytes() != first
    # A file that is no recording, and the log itself, are never replaced.
    out.write_bytes(b"mine")
    for save in (out, enhanced):
        result = CliRunner().invoke(cli, ["view", str(enhanced), "--save", str(save), "--force"])
        assert result.exit_code == 2 and "refus" in result.output.lower(), result.output
    assert out.read_bytes() == b"mine"


def test_default_viewer_without_display_is_a_clear_error(enhanced: Path) -> None:
    if not sys.platform.startswith("linux"):
        pytest.skip("the display check is for Linux")
    run = subprocess.run(
        [sys.executable, "-m", "selftof_cli", "view", str(enhanced)],
        capture_output=True,
        text=True,
        env=_headless_env(),
        check=False,
    )
    assert run.returncode == 2
    assert run.stderr.strip().splitlines()[-1].startswith("error: no display")
    assert "Traceback" not in run.stderr


@pytest.mark.parametrize(
    "args",
    [
        ["--save", "{out}", "--serve"],
        ["--spawn", "--serve"],
        ["--force"],
        ["--depth-range", "1"],
        ["--save", "{out}", "--tof-fov", "wide"],
        ["--save", "{out}", "--intrinsics", "1,2,3"],
        ["--save", "{out}", "--stride", "0"],
    ],
)
def test_bad_options_exit_2(enhanced: Path, tmp_path: Path, args: list[str]) -> None:
    out = tmp_path / "x.rrd"
    result = CliRunner().invoke(cli, ["view", str(enhanced), *(a.format(out=out) for a in args)])
    assert result.exit_code == 2, result.output
    assert result.output.startswith("error: ")
    assert not out.exists()


def test_not_a_log_is_a_one_line_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not a log at all")
    result = CliRunner().invoke(cli, ["view", str(bad), "--save", str(tmp_path / "o.rrd")])
    assert result.exit_code == 1
    assert result.output.strip().splitlines() == [result.output.strip()]
    assert result.output.startswith("error: ")
