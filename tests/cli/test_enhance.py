"""`selftof enhance`: the summary, the refusals, and what Rerun makes of the output."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner
from unit.inference.enhancelogs import read_mcap, simulate, tiny_checkpoint
from unit.models.defaultkit import MODEL_NAME, bundle_tiny_default, unbundled_dir, use_default_dir

from selftof_cli.main import cli

FRAMES = 20


@pytest.fixture(autouse=True)
def _restore_omp_policy(monkeypatch: pytest.MonkeyPatch) -> None:
    """The CLI group sets OMP_WAIT_POLICY for its process; keep it from outliving each test."""
    monkeypatch.setenv("OMP_WAIT_POLICY", os.environ.get("OMP_WAIT_POLICY", "PASSIVE"))


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulate(tmp_path_factory.mktemp("enhance-cli") / "sim.mcap", frames=FRAMES)


def test_enhance_writes_the_log_with_depth_and_summarises(session: Path, tmp_path: Path) -> None:
    out = tmp_path / "out.mcap"
    args = ["enhance", str(session), "-o", str(out), "--method", "bilinear", "--size", "64"]
    result = CliRunner().invoke(cli, [*args, "--points", "--output-size", "native"])
    assert result.exit_code == 0, result.output
    assert f"of {FRAMES} camera frames enhanced with bilinear" in result.output
    assert "/selftof/depth, /selftof/camera_info, /selftof/points: 109x109" in result.output
    assert "(byte for byte)" in result.output and "frames/s" in result.output
    content = read_mcap(out)
    assert len(content.messages["/selftof/depth"]) == FRAMES
    again = CliRunner().invoke(cli, args)
    assert again.exit_code == 2 and "--force" in again.output


def test_a_run_directory_is_a_model(session: Path, tmp_path: Path) -> None:
    ckpt = tiny_checkpoint(tmp_path / "run" / "model.pt")
    out = tmp_path / "out.mcap"
    args = ["enhance", str(session), "-o", str(out), "--model", str(tmp_path / "run")]
    result = CliRunner().invoke(cli, [*args, "--device", "cpu", "--batch-size", "16"])
    assert result.exit_code == 0, result.output
    digest = hashlib.sha256(ckpt.read_bytes()).hexdigest()
    assert f"sha256 {digest[:12]}" in result.output
    record = dict(read_mcap(out).metadata)["selftof.enhance"]
    assert record["model_sha256"] == digest and record["model_input_size"] == "64x64"


def test_without_model_the_bundled_default_is_used_and_named(
    session: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    file = bundle_tiny_default(tmp_path / "default")
    use_default_dir(monkeypatch, file.parent)
    digest = hashlib.sha256(file.read_bytes()).hexdigest()
    out = tmp_path / "out.mcap"
    result = CliRunner().invoke(cli, ["enhance", str(session), "-o", str(out), "--device", "cpu"])
    assert result.exit_code == 0, result.output
    first = result.output.splitlines()[0]
    assert first.startswith(f"model: bundled default model {MODEL_NAME} (selftof-star, 64x64")
    assert f"sha256 {digest[:12]})" in first
    assert f"enhanced with selftof, bundled default model {MODEL_NAME}" in result.output
    record = dict(read_mcap(out).metadata)["selftof.enhance"]
    assert record["model_bundled"] == MODEL_NAME and record["model_sha256"] == digest
    again = CliRunner().invoke(
        cli, ["enhance", str(session), "-o", str(tmp_path / "b.mcap"), "--model", "default"]
    )
    assert again.exit_code == 0 and first in again.output
    file.write_bytes(file.read_bytes()[:-1])
    broken = CliRunner().invoke(cli, ["enhance", str(session), "-o", str(tmp_path / "c.mcap")])
    (line,) = broken.output.strip().splitlines()
    assert broken.exit_code == 1 and "missing or damaged" in line and "--model" in line
    assert not (tmp_path / "c.mcap").exists()


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ([], "--model RUN_DIR_OR_CKPT"),
        (["--method", "nearest", "--model", "x"], "--model is for --method selftof"),
        (["--method", "nearest", "--output-size", "huge"], "--output-size takes"),
        (["--model", "nowhere"], "does not exist"),
        (["--method", "guided", "--device", "tpu"], "unknown device 'tpu'"),
    ],
)
def test_bad_options_fail_in_one_line(
    session: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    extra: list[str],
    message: str | None,
) -> None:
    use_default_dir(monkeypatch, unbundled_dir(tmp_path / "none"))
    out = tmp_path / "out.mcap"
    result = CliRunner().invoke(cli, ["enhance", str(session), "-o", str(out), *extra])
    if message is None:  # the baselines run where they run: the device is not looked at
        assert result.exit_code == 0, result.output
        return
    assert result.exit_code in (1, 2)
    (line,) = result.output.strip().splitlines()
    assert line.startswith("error: ") and message in line
    assert not out.exists()


def test_the_input_is_never_the_output(session: Path) -> None:
    result = CliRunner().invoke(
        cli, ["enhance", str(session), "-o", str(session), "--method", "nearest", "--force"]
    )
    assert result.exit_code == 2 and "input" in result.output


def _rerun() -> Path:
    rerun = Path(sys.executable).parent / "rerun"
    if not rerun.is_file():
        rerun = Path(shutil.which("rerun") or "")
    if not rerun.is_file():
        pytest.skip("the rerun CLI is not installed")
    return rerun


def test_rerun_shows_a_depth_image_and_a_pinhole(session: Path, tmp_path: Path) -> None:
    out = tmp_path / "out.mcap"
    command = ["enhance", str(session), "-o", str(out), "--method", "bilinear", "--size", "64"]
    enhance = subprocess.run(
        [sys.executable, "-m", "selftof_cli", *command],
        capture_output=True,
        text=True,
        check=False,
    )
    assert enhance.returncode == 0, enhance.stderr
    assert "enhancing" in enhance.stderr  # the progress line
    rerun = _rerun()
    env = {**os.environ, "RERUN_ANALYTICS": "0"}
    rrd = tmp_path / "out.rrd"
    subprocess.run(
        [str(rerun), "mcap", "convert", str(out), "-o", str(rrd)],
        capture_output=True,
        check=True,
        env=env,
    )
    printed = subprocess.run(
        [str(rerun), "rrd", "print", str(rrd)], capture_output=True, text=True, check=True, env=env
    ).stdout
    lines = printed.splitlines()
    for entity, column in (
        ("/selftof/depth", "DepthImage:buffer"),
        ("/selftof/camera_info", "Pinhole:image_from_camera"),
    ):
        held = " ".join(line for line in lines if f"- {entity} - " in line)
        assert column in held, f"{entity} has no {column}"
