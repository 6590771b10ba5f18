"""`selftof enhance LOG... --output-dir DIR`: a line per log, exit 1 when one failed, reruns
skip what is done, and the options that do not go together are refused in one line."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner
from unit.inference.enhancelogs import simulate

from selftof_cli.main import cli

SMALL = ["--method", "bilinear", "--size", "64", "--jobs", "1"]


@pytest.fixture(autouse=True)
def _restore_omp_policy(monkeypatch: pytest.MonkeyPatch) -> None:
    """The CLI group sets OMP_WAIT_POLICY for its process; keep it from outliving each test."""
    monkeypatch.setenv("OMP_WAIT_POLICY", os.environ.get("OMP_WAIT_POLICY", "PASSIVE"))


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    folder = tmp_path_factory.mktemp("many")
    first = simulate(folder / "a.mcap", frames=4, seed=1)
    shutil.copyfile(first, folder / "b.mcap")
    (folder / "broken.mcap").write_bytes(b"not a log")
    return [first, folder / "b.mcap", folder / "broken.mcap"]


def test_many_logs_into_a_folder(logs: list[Path], tmp_path: Path) -> None:
    runner = CliRunner()
    out = tmp_path / "enhanced"
    args = ["enhance", *map(str, logs), "--output-dir", str(out), *SMALL]
    first = runner.invoke(cli, args)
    assert first.exit_code == 1, first.output
    lines = first.output.strip().splitlines()
    assert lines[0].startswith("[1/3] done: ") and f"-> {out / 'a.mcap'}: 4 of 4" in lines[0]
    assert lines[2].startswith("[3/3] failed: ") and "not an MCAP file" in lines[2]
    assert "3 logs: 2 enhanced, 0 already done, 1 failed (1 process" in lines[3]
    assert lines[4].startswith("error: 1 of 3 logs failed")
    assert sorted(p.name for p in out.iterdir()) == ["a.mcap", "b.mcap"]
    again = runner.invoke(cli, args)  # the same settings: the done logs are skipped
    assert "2 already done" in again.output and again.exit_code == 1
    done = runner.invoke(cli, ["enhance", str(logs[0]), "--output-dir", str(out), *SMALL])
    assert done.exit_code == 0 and "[1/1] skipped: " in done.output, done.output


def test_options_that_do_not_go_together(logs: list[Path], tmp_path: Path) -> None:
    a, b = str(logs[0]), str(logs[1])
    o = str(tmp_path / "o.mcap")
    afile = tmp_path / "file.txt"
    afile.write_text("a user's file")
    cases = [
        (["enhance", a, b, "-o", o], "2 logs need --output-dir"),
        (["enhance", a], "name the output"),
        (["enhance", a, "-o", o, "--output-dir", str(tmp_path)], "not both"),
        (["enhance", a, "-o", o, "--jobs", "2"], "--jobs and --ray are for --output-dir"),
        (["enhance", a, "-o", o, "--ray"], "--jobs and --ray are for --output-dir"),
        (["enhance", a, "--output-dir", str(afile)], "is a file, not a folder"),
        (["enhance", a, "--output-dir", a], "is the input"),
    ]
    for args, message in cases:
        result = CliRunner().invoke(cli, [*args, "--method", "nearest"])
        (line,) = result.output.strip().splitlines()
        assert result.exit_code == 2 and line.startswith("error: ") and message in line, (
            args,
            result.output,
        )
    assert not (tmp_path / "o.mcap").exists()
