"""`selftof inspect` on our logs and the foreign fixtures."""

from __future__ import annotations

from pathlib import Path

from click.testing import CliRunner
from unit.io import logmaker as lm

from selftof_cli.main import cli


def test_inspect_prints_topics_roles_and_sync(tmp_path: Path) -> None:
    log = lm.write_log(tmp_path / "a.bag", lm.LogSpec(frames=8, camera="bgr8"), "ros1")
    result = CliRunner().invoke(cli, ["inspect", str(log)])
    assert result.exit_code == 0, result.output
    for piece in (lm.TOPICS["camera"], "bgr8 160x120", "8x8 zones", "fx 160.0", "sync:"):
        assert piece in result.output


def test_inspect_reads_every_foreign_fixture(shared_dir: Path) -> None:
    for bag in sorted((shared_dir / "fixtures" / "rosbag2").iterdir()):
        result = CliRunner().invoke(cli, ["inspect", str(bag)])
        assert result.exit_code == 0, (bag.name, result.output)
        assert "camera        none" in result.output


def test_inspect_rejects_a_file_that_is_no_log(tmp_path: Path) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_text("hello")
    result = CliRunner().invoke(cli, ["inspect", str(junk)])
    assert result.exit_code == 1
    assert result.output.strip().splitlines() == [
        f"error: {junk} is not an MCAP file, a ROS 1 bag or a ROS 2 sqlite3 file"
    ]
