"""The bundled default model from the command line: fine-tuning from it with `--init default`."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner
from unit.models.defaultkit import bundle_tiny_default, unbundled_dir, use_default_dir

from selftof.io.checkpoint import load_checkpoint
from selftof.models.loading import load_depth_model
from selftof_cli.main import cli

SMALL = ["--preset", "cpu", "--size", "64x64", "--batch-size", "2", "--workers", "0"]


def test_init_default_fine_tunes_the_bundled_network(
    tiny_dataset: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    file = bundle_tiny_default(tmp_path / "default")
    use_default_dir(monkeypatch, file.parent)
    run = tmp_path / "ft"
    args = ["train", str(tiny_dataset), "-o", str(run), *SMALL, "--max-steps", "2"]
    result = CliRunner().invoke(cli, [*args, "--init", "default", "--precision", "fp32"])
    assert result.exit_code == 0, result.output
    # The network is the bundled one (SelfToF*), though --variant's default is selftof.
    assert "training selftof-star" in result.output
    assert json.loads((run / "config.json").read_text())["model"]["name"] == "selftof-star"
    tuned = load_depth_model(run)
    assert tuned.step == 2 and tuned.config.name == "selftof-star"
    start = load_checkpoint(file)["model"]
    moved = load_checkpoint(run / "model.pt")["model"]
    key = "depth_net.decoder.head.conv.weight"
    assert not moved[key].equal(start[key].float())  # it trained from there


def test_init_default_without_a_bundle_names_the_fix(
    tiny_dataset: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    use_default_dir(monkeypatch, unbundled_dir(tmp_path / "none"))
    run = tmp_path / "ft"
    args = ["train", str(tiny_dataset), "-o", str(run), *SMALL, "--init", "default"]
    result = CliRunner().invoke(cli, args)
    (line,) = result.output.strip().splitlines()
    assert result.exit_code == 1 and "no default model is bundled" in line and "--init" in line
    assert not run.exists()
