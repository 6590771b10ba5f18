"""The `selftof` click group: discovers subcommands, sets logging, turns errors into exit codes."""

from __future__ import annotations

import errno
import importlib
import logging
import os
import pkgutil
import sys
import traceback
from typing import Any

import click

import selftof_cli.commands
from selftof import __version__
from selftof.errors import SelftofError

__all__ = ["cli", "main"]

_HELP = """\
Dense metric depth from an RGB camera and an 8x8 ToF sensor (SelfToF / SelfToF*).

A typical session, from recordings to enhanced depth:

\b
  selftof simulate -o demo.mcap            # or bring your own log
  selftof inspect demo.mcap                # topics, rates, sync, intrinsics
  selftof ingest demo.mcap -o ds/          # synced frames and triplets
  selftof train ds/ -o runs/a              # self-supervised training
  selftof enhance demo.mcap -o out.mcap    # the log plus dense metric depth
  selftof view out.mcap --save out.rrd     # Rerun playback
"""


_FILE_SYSTEM_ERRNOS = frozenset(
    {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM, errno.EFBIG}
)
"""OSError numbers reported as one line: the file system refused to store an output."""


INTERRUPTED = 130
"""Exit code of a command stopped by Ctrl-C (128 + SIGINT, as shells report it)."""


def _one_line(text: str) -> str:
    """Return a message on one line (a library message never needs more)."""
    return " ".join(part.strip() for part in text.splitlines() if part.strip())


def _fail(ctx: click.Context, message: str, code: int) -> None:
    """Print `error: message` (after the traceback under --verbose) and exit with `code`."""
    if ctx.find_root().params.get("verbose", 0):
        traceback.print_exc()
    click.echo(f"error: {_one_line(message)}", err=True)
    ctx.exit(code)


class _SelftofGroup(click.Group):
    """A group whose commands are the modules of `selftof_cli.commands`, and which reports
    every error a user can cause as one `error: ...` line and its exit code (2 usage, 1 failure,
    130 interrupted), with the traceback too under --verbose, never instead of the code."""

    def _modules(self) -> list[str]:
        return sorted(m.name for m in pkgutil.iter_modules(selftof_cli.commands.__path__))

    def list_commands(self, ctx: click.Context) -> list[str]:
        names = set(self.commands)
        names.update(m.replace("_", "-") for m in self._modules() if not m.startswith("_"))
        return sorted(names)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name in self.commands:
            return self.commands[cmd_name]
        module_name = cmd_name.replace("-", "_")
        if module_name not in self._modules() or module_name.startswith("_"):
            return None
        module = importlib.import_module(f"selftof_cli.commands.{module_name}")
        command: click.Command = module.command
        return command

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except SelftofError as err:
            _fail(ctx, str(err), err.exit_code)
        except KeyboardInterrupt:
            _fail(ctx, "interrupted (Ctrl-C); no output was left half-written", INTERRUPTED)
        except OSError as err:
            # The file system refused a write (disk full, read-only, no permission): the
            # system's words and the file, not a traceback from deep inside a writer.
            if err.errno not in _FILE_SYSTEM_ERRNOS:
                raise
            where = f": {err.filename}" if err.filename else ""
            _fail(
                ctx,
                f"{err.strerror or err}{where}. Outputs are written to a temporary file "
                "and renamed only when complete, so no existing file was replaced; free space "
                "or choose another -o and rerun",
                1,
            )

    def main(self, *args: Any, standalone_mode: bool = True, **kwargs: Any) -> Any:
        """Run the CLI; click's own errors (a bad option value) are one line too, exit 2."""
        if not standalone_mode:
            return super().main(*args, standalone_mode=False, **kwargs)
        try:
            code = super().main(*args, standalone_mode=False, **kwargs)
        except click.ClickException as err:
            hint = ""
            if isinstance(err, click.UsageError) and err.ctx is not None:
                hint = f" (see '{err.ctx.command_path} --help')"
            click.echo(f"error: {_one_line(err.format_message())}{hint}", err=True)
            sys.exit(err.exit_code)
        except click.Abort:  # Ctrl-C while click itself reads or parses
            click.echo("error: interrupted (Ctrl-C)", err=True)
            sys.exit(INTERRUPTED)
        except OSError as err:
            if err.errno == errno.EPIPE:  # output piped into `head`: stop quietly
                sys.exit(1)
            raise
        sys.exit(code if isinstance(code, int) else 0)


@click.group(
    cls=_SelftofGroup, help=_HELP, context_settings={"help_option_names": ["-h", "--help"]}
)
@click.version_option(__version__, "--version", prog_name="selftof")
@click.option(
    "-v", "--verbose", count=True, help="More log output (-vv for debug); show tracebacks on error."
)
def cli(verbose: int) -> None:
    # Threads that spin while they wait take the CPU from threads with work: on a loaded 2-core
    # machine OpenMP's default spinning made enhancement 3.4x slower than sleeping at once
    # (docs/enhance.md), and training steps slower still. Set before any command loads torch;
    # a user's own setting wins.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    level = logging.WARNING if verbose == 0 else logging.INFO if verbose == 1 else logging.DEBUG
    logging.basicConfig(
        level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr
    )
    # Library warnings (e.g. a salvaged truncated log) are always shown.
    logging.getLogger("selftof").setLevel(min(level, logging.WARNING))


def main() -> None:
    """Run the CLI (console-script entry point)."""
    cli(prog_name="selftof")
