"""`selftof inspect`: what a log holds and what selftof would make of it."""

from __future__ import annotations

from pathlib import Path

import click

from selftof_cli.options import (
    lazy_progress,
    parse_valid_status,
    topic_options,
    valid_status_option,
)

HELP = """\
Describe a log: every topic (schema, count, rate), which topics were detected as camera, camera
info, ToF and ground truth, the camera's resolution and intrinsics, the ToF grid and the share of
valid zones, and how far ToF stamps fall from camera stamps (median and worst).

LOG is an MCAP file, a ROS 2 bag folder (mcap or sqlite3), a folder of split MCAP files, or a
ROS 1 .bag file. Nothing is written. Topics selftof cannot use (an unsupported encoding, an
unreadable first message) are listed with the reason, and inspect still exits 0: that is the
report. It fails (one `error:` line) only when the log cannot be read or an option is wrong.

Example:

\b
  selftof inspect demo.mcap
  selftof inspect rosbag2_folder/ --tof-topic /tof/zones
  selftof inspect robot.bag --valid-status 5,6,9
"""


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
    tof = ToFConfig(valid_status=parse_valid_status(valid_status))
    with lazy_progress(f"reading {log.name}", unit="msg") as progress:
        report = inspect_log(log, choice, tof, progress)
    click.echo(report.to_text())
