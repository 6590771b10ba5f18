"""`selftof ingest` of published data sets and `selftof evaluate --protocol paper` on them."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

pytest.importorskip("h5py")
from published import write_nyu_mat, write_zjul5

from selftof_cli.main import cli


def _rows(folder: Path) -> dict[tuple[str, float, str], dict[str, float] | None]:
    """Return (method, drop rate, region) to its metrics (None without scored frames)."""
    results = json.loads((folder / "metrics.json").read_text())["results"]
    return {(r["method"], r["drop_rate"], r["region"]): r if r["frames"] else None for r in results}


def test_nyu_mat_to_paper_table(tmp_path: Path) -> None:
    mat = tmp_path / "nyu_depth_v2_labeled.mat"
    write_nyu_mat(mat, n=2, depth_m=2.02)
    ds = tmp_path / "nyu_ds"
    runner = CliRunner()
    ingested = runner.invoke(cli, ["ingest", str(mat), "-o", str(ds), "--layout", "full"])
    assert ingested.exit_code == 0, ingested.output
    assert "nyu-labelled" in ingested.output and "2 frames" in ingested.output
    args = ["evaluate", str(ds), "--protocol", "paper", "--methods", "nearest,guided"]
    result = runner.invoke(cli, [*args, "--drop-rate", "0,0.2", "--figure-frames", "0"])
    assert result.exit_code == 0, result.output
    assert "paper protocol nyu" in result.output and "608x448" in result.output
    rows = _rows(tmp_path / "nyu_ds.eval")
    # A flat wall at 2.02 m: every zone's peak is the bin centred on 2.02 m, so both baselines
    # give 2.02 m everywhere, also after the bilinear disparity resize to 608x448.
    for method in ("nearest", "guided"):
        for rate in (0.0, 0.2):
            metrics = rows[(method, rate, "all")]
            assert metrics is not None and metrics["abs_rel"] < 1e-5, (method, rate, metrics)
        assert rows[(method, 0.0, "out_of_zone")] is None  # every zone valid at rate 0
        assert rows[(method, 0.2, "out_of_zone")] is not None  # the fixed masks drop some
    settings = json.loads((tmp_path / "nyu_ds.eval" / "metrics.json").read_text())["settings"]
    assert settings["paper_protocol"] is True


def test_zjul5_to_paper_table(tmp_path: Path) -> None:
    folder = tmp_path / "ZJUL5"
    write_zjul5(folder, n=2)
    ds = tmp_path / "zju_ds"
    runner = CliRunner()
    assert runner.invoke(cli, ["ingest", str(folder), "-o", str(ds), "--test-split"]).exit_code == 0
    args = ["evaluate", str(ds), "--protocol", "paper", "--methods", "nearest", "--figure-frames"]
    result = runner.invoke(cli, [*args, "0"])
    assert result.exit_code == 0, result.output
    assert "paper protocol zjul5" in result.output
    metrics = _rows(tmp_path / "zju_ds.eval")[("nearest", 0.0, "all")]
    assert metrics is not None and metrics["abs_rel"] > 0


def test_paper_protocol_needs_a_published_dataset(tmp_path: Path) -> None:
    mat = tmp_path / "n.mat"
    write_nyu_mat(mat, n=1)
    ds = tmp_path / "ds"
    assert (
        CliRunner().invoke(cli, ["ingest", str(mat), "-o", str(ds), "--layout", "full"]).exit_code
        == 0
    )
    plain = tmp_path / "plain"
    shutil.copytree(ds, plain)
    (plain / "eval_depth_m.npy").unlink()
    before = sorted(p.name for p in tmp_path.iterdir())
    result = CliRunner().invoke(cli, ["evaluate", str(plain), "--protocol", "paper"])
    assert result.exit_code == 1
    assert result.output.startswith("error: ") and result.output.count("\n") == 1
    assert "--protocol paper needs a dataset ingested from NYU" in result.output
    again = CliRunner().invoke(cli, ["evaluate", str(ds), "--protocol", "paper", "--seed", "3"])
    assert again.exit_code == 2 and "--protocol paper fixes" in again.output
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    bad = CliRunner().invoke(cli, ["ingest", str(mat), "-o", str(tmp_path / "x")])
    assert bad.exit_code == 2 and "pass --layout full" in bad.output
    assert not (tmp_path / "x").exists()
