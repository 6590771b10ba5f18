"""`selftof inspect`: what a log holds and what selftof would make of it."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import click

from selftof.types import ProgressCallback
from selftof_cli.common import progress_bar

HELP = """\
Describe a log: every topic (schema, count, rate), which topics were detected as camera, camera
info, ToF and ground truth, the camera's resolution and intrinsics, the ToF grid and the share of
valid zones, and how far ToF stamps fall from camera stamps (median and worst).

LOG is an MCAP file, a ROS 2 bag folder (mcap or sqlite3), a folder of split MCAP files, or a
ROS 1 .bag file. Nothing is written.

Example:

\b
  selftof inspect demo.mcap
  selftof inspect rosbag2_folder/ --tof-topic /tof/zones
  selftof inspect robot.bag --valid-status 5,6,9
"""


def topic_options(func: Any) -> Any:
    """Add the --*-topic options `inspect` and `ingest` share."""
    for option in reversed(
        [
            click.option("--camera-topic", help="Camera image topic, when several fit."),
            click.option("--camera-info-topic", help="Camera intrinsics topic (CameraInfo)."),
            click.option("--tof-topic", help="ToF topic (zones message or 8x8 / 4x4 image)."),
            click.option("--tof-info-topic", help="CameraInfo of a ToF image topic (its FoV)."),
            click.option("--gt-topic", help="Ground-truth depth topic; 'none' to leave it out."),
        ]
    ):
        func = option(func)
    return func


def valid_status_option(func: Any) -> Any:
    """Add --valid-status (the ST target statuses counted as valid)."""
    return click.option(
        "--valid-status",
        default="5,9",
        show_default=True,
        help="ST target statuses that count as a valid zone (comma separated).",
    )(func)


@contextlib.contextmanager
def lazy_progress(label: str, unit: str) -> Iterator[ProgressCallback]:
    """Yield a progress callback whose bar starts at the first report, so that a log refused
    before any work (a missing topic) gets its one-line error and no empty bar."""
    with contextlib.ExitStack() as stack:
        bar: ProgressCallback | None = None

        def progress(done: int, total: int | None) -> None:
            nonlocal bar
            if bar is None:
                bar = stack.enter_context(progress_bar(label, unit))
            bar(done, total)

        yield progress


def parse_ints(text: str, option: str) -> tuple[int, ...]:
    """Parse "5,9" into (5, 9), or raise a UsageError naming the option."""
    from selftof.errors import UsageError

    try:
        return tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise UsageError(f"{option} takes comma-separated integers, got {text!r}") from None


@click.command("inspect", help=HELP)
@click.argument("log", type=click.Path(exists=True, path_type=Path))
@topic_options
@valid_status_option
def command(
    log: Path,
    camera_topic: str | None,
    camera_info_topic: str | None,
    tof_topic: str | None,
    tof_info_topic: str | None,
    gt_topic: str | None,
    valid_status: str,
) -> None:
    from selftof.data.config import ToFConfig
    from selftof.data.inspect import inspect_log
    from selftof.io.detect import TopicChoice

    choice = TopicChoice(camera_topic, camera_info_topic, tof_topic, tof_info_topic, gt_topic)
    tof = ToFConfig(valid_status=parse_ints(valid_status, "--valid-status"))
    with lazy_progress(f"reading {log.name}", unit="msg") as progress:
        report = inspect_log(log, choice, tof, progress)
    click.echo(report.to_text())
