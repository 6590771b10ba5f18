"""`selftof export`: a slim inference file, and the manifest that bundles it."""

from __future__ import annotations

import json
from pathlib import Path

from click.testing import CliRunner
from unit.inference.enhancelogs import tiny_checkpoint

from selftof.io.checkpoint import file_sha256, load_checkpoint
from selftof.models.bundled import MANIFEST_FILE, read_manifest
from selftof_cli.main import cli


def test_export_a_run_in_half_and_full_precision(tmp_path: Path) -> None:
    source = tiny_checkpoint(tmp_path / "run" / "model.pt", "selftof-star")
    runner = CliRunner()
    half = runner.invoke(cli, ["export", str(tmp_path / "run"), "-o", str(tmp_path / "h.pt")])
    assert half.exit_code == 0, half.output
    digest = file_sha256(tmp_path / "h.pt")
    assert f"sha256 {digest[:12]}): selftof-star DepthNet, 18.7 M parameters in fp16" in half.output
    assert f"from {source} (sha256 {file_sha256(source)[:12]})" in half.output
    full = runner.invoke(cli, ["export", str(source), "-o", str(tmp_path / "f.pt"), "--fp32"])
    assert full.exit_code == 0 and "in fp32" in full.output
    weights = load_checkpoint(tmp_path / "f.pt")["model"]
    assert weights["depth_net.encoder.conv1.weight"].dtype.is_floating_point
    assert str(weights["depth_net.encoder.conv1.weight"].dtype) == "torch.float32"
    assert not (tmp_path / MANIFEST_FILE).exists()
    assert "flip-averaged" not in half.output


def test_export_sets_flip_averaging_for_inference(tmp_path: Path) -> None:
    from selftof.models.loading import load_depth_model

    source = tiny_checkpoint(tmp_path / "m.pt", "selftof-star")
    runner = CliRunner()
    on = runner.invoke(
        cli, ["export", str(source), "-o", str(tmp_path / "on.pt"), "--flip-average"]
    )
    assert on.exit_code == 0 and ", flip-averaged at inference" in on.output, on.output
    model = load_depth_model(tmp_path / "on.pt")
    assert model.config.flip_average and "flip-averaged, sha256" in model.describe()
    assert "flip-averaged" not in model.describe(flip_average=False)
    back = [str(tmp_path / "on.pt"), "-o", str(tmp_path / "off.pt"), "--no-flip-average"]
    off = runner.invoke(cli, ["export", *back])
    assert off.exit_code == 0 and "flip-averaged" not in off.output
    assert not load_depth_model(tmp_path / "off.pt").config.flip_average
    same = load_checkpoint(tmp_path / "off.pt")["model"]
    assert all(
        (same[k] == v).all() for k, v in load_checkpoint(tmp_path / "on.pt")["model"].items()
    )


def test_manifest_bundles_the_export(tmp_path: Path) -> None:
    tiny_checkpoint(tmp_path / "run" / "model.pt", "selftof-star")
    folder = tmp_path / "default"
    folder.mkdir()
    out = folder / "star.pt"
    args = ["export", str(tmp_path / "run"), "-o", str(out), "--manifest"]
    result = CliRunner().invoke(cli, [*args, "--description", "SelfToF*, tiny"])
    assert result.exit_code == 0, result.output
    assert f"manifest: {folder / MANIFEST_FILE}" in result.output
    manifest = read_manifest(folder)
    assert manifest.bundled and manifest.file == "star.pt" and manifest.name == "star"
    assert manifest.sha256 == file_sha256(out) and manifest.description == "SelfToF*, tiny"
    assert json.loads((folder / MANIFEST_FILE).read_text())["input_size"] == [64, 64]


def test_refusals_are_one_line(tmp_path: Path) -> None:
    source = tiny_checkpoint(tmp_path / "m.pt")
    taken = tmp_path / "taken.pt"
    taken.write_bytes(b"a user's file")
    runner = CliRunner()
    cases = [
        (["export", str(tmp_path / "none.pt"), "-o", str(tmp_path / "o.pt")], 2, "does not exist"),
        (["export", str(source), "-o", str(source), "--force"], 2, "is the input"),
        (["export", str(source), "-o", str(taken), "--force"], 2, "is not a selftof checkpoint"),
        (["export", str(source), "-o", str(tmp_path)], 2, "is a folder"),
        (["export", str(source), "-o", str(tmp_path / "o.pt"), "--description", "x"], 2,
         "--description is for --manifest"),
    ]  # fmt: skip
    for args, code, message in cases:
        result = runner.invoke(cli, args)
        (line,) = result.output.strip().splitlines()
        assert result.exit_code == code and line.startswith("error: ") and message in line, args
    assert not (tmp_path / "o.pt").exists() and taken.read_bytes() == b"a user's file"
