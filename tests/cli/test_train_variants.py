"""`selftof train --variant` takes the registry's variants; `--list-variants` lists them."""

from __future__ import annotations

import json
from pathlib import Path

from click.testing import CliRunner

from selftof.train.variants import VARIANTS
from selftof_cli.main import cli

SMALL = ["--preset", "cpu", "--size", "64x64", "--batch-size", "2", "--workers", "0"]


def test_list_variants_names_every_preset_with_its_row() -> None:
    result = CliRunner().invoke(cli, ["train", "--list-variants"])
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    names = [line.split()[0] for line in lines]
    assert names == list(VARIANTS)
    assert names[:3] == ["selftof", "selftof-star", "monodepth2"]
    td_dc = lines[names.index("td-dc")]
    assert "+TD+DC" in td_dc and "depth-consistency" in td_dc


def test_an_ablation_variant_trains_its_row(tiny_dataset: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    args = ["train", str(tiny_dataset), "-o", str(run), *SMALL, "--max-steps", "1"]
    result = CliRunner().invoke(cli, [*args, "--variant", "td-dc-ms"])
    assert result.exit_code == 0, result.output
    config = json.loads((run / "config.json").read_text())
    assert config["model"]["name"] == "td-dc-ms"
    assert config["model"]["scale_recovery"] == "ms" and not config["model"]["pose_uses_tof"]
    bad = CliRunner().invoke(cli, [*args, "--variant", "td-x"])
    assert bad.exit_code == 2 and "td-x" in bad.output
