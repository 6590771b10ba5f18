"""The click group: help, version, error reporting."""

from __future__ import annotations

import subprocess
import sys

import click
import pytest
from click.testing import CliRunner

from selftof import __version__
from selftof.errors import InputError, UsageError
from selftof_cli.main import cli


def test_version() -> None:
    result = CliRunner().invoke(cli, ["--version"])
    assert result.exit_code == 0
    assert __version__ in result.output


def test_every_command_has_help_with_an_example() -> None:
    runner = CliRunner()
    top = runner.invoke(cli, ["--help"])
    assert top.exit_code == 0
    ctx = click.Context(cli)
    for name in cli.list_commands(ctx):
        assert name in top.output
        result = runner.invoke(cli, [name, "--help"])
        assert result.exit_code == 0, (name, result.output)
        assert "Example" in result.output, f"`selftof {name} --help` has no Example"


@pytest.mark.parametrize(("error", "code"), [(InputError("bad log"), 1), (UsageError("which?"), 2)])
def test_selftof_error_is_one_line_and_exit_code(error: Exception, code: int) -> None:
    @click.command("boom")
    def boom() -> None:
        raise error

    cli.add_command(boom)
    try:
        result = CliRunner().invoke(cli, ["boom"])
        assert result.exit_code == code
        assert result.output.strip().splitlines() == [f"error: {error}"]
        # --verbose adds the traceback, and keeps the message and the exit code.
        verbose = CliRunner().invoke(cli, ["-v", "boom"])
        assert verbose.exit_code == code
        assert "Traceback" in verbose.output
        assert verbose.output.strip().splitlines()[-1] == f"error: {error}"
    finally:
        cli.commands.pop("boom")


@pytest.mark.parametrize("verbose", [[], ["-v"]])
def test_ctrl_c_is_one_line_and_exit_130(verbose: list[str]) -> None:
    @click.command("stop")
    def stop() -> None:
        raise KeyboardInterrupt

    cli.add_command(stop)
    try:
        result = CliRunner().invoke(cli, [*verbose, "stop"])
        assert result.exit_code == 130
        assert result.output.strip().splitlines()[-1].startswith("error: interrupted")
    finally:
        cli.commands.pop("stop")


@pytest.mark.parametrize("verbose", [[], ["-v"]])
def test_a_bad_option_is_one_line_and_exit_2(verbose: list[str]) -> None:
    result = CliRunner().invoke(cli, [*verbose, "simulate", "-o", "x.mcap", "--frames", "zero"])
    assert result.exit_code == 2
    (line,) = result.output.strip().splitlines()
    assert line.startswith("error: Invalid value for '--frames'")
    assert "selftof simulate --help" in line or "cli simulate --help" in line


def test_console_script_runs() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "selftof_cli", "--help"], capture_output=True, text=True, check=True
    )
    assert "Usage" in out.stdout


def test_a_refused_write_is_one_line_naming_the_file_and_exit_1() -> None:
    import errno

    @click.command("full")
    def full() -> None:
        raise OSError(errno.ENOSPC, "No space left on device", "/data/out.mcap")

    @click.command("other")
    def other() -> None:
        raise OSError(errno.ECONNREFUSED, "Connection refused")

    cli.add_command(full)
    cli.add_command(other)
    try:
        result = CliRunner().invoke(cli, ["full"])
        assert result.exit_code == 1
        (line,) = result.output.strip().splitlines()
        assert line.startswith("error: No space left on device: /data/out.mcap.")
        assert "no existing file was replaced" in line
        verbose = CliRunner().invoke(cli, ["-v", "full"])
        assert verbose.exit_code == 1 and "Traceback" in verbose.output
        # Other OS errors are not the file system refusing a write: they stay tracebacks.
        assert isinstance(CliRunner().invoke(cli, ["other"]).exception, OSError)
    finally:
        cli.commands.pop("full")
        cli.commands.pop("other")
