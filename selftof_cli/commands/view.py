"""`selftof view`: play a log (and enhanced depth) back in Rerun."""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path
from typing import Literal

import click

from selftof_cli.options import LogOptions, lazy_progress, log_options, parse_floats

HELP = """\
Play a log back in Rerun, on the log's own timeline: the RGB image with the ToF zones drawn on
it (green valid, red flagged, grey no target), the coarse zone depth, the camera in 3D (at its
ground-truth pose when the log has one), and, in a log written by `selftof enhance`, the
enhanced depth and its point cloud coloured by the RGB; ground truth and the abs-rel error when
the log has both. Entities and layout: docs/viewer.md.

By default the native viewer opens (it needs a display). --save writes an .rrd recording instead,
with no viewer (headless machines, CI; open it later with `rerun OUT.rrd`); --serve serves the
web viewer and prints its address. --stride and --start/--end keep long logs small; images are
stored compressed (--image-format, --depth-format) and the point cloud subsampled (--max-points),
so the demo's 10 s session makes a recording of about 52 MB.

Example:

\b
  selftof view out.mcap                        # open the viewer
  selftof view out.mcap --save out.rrd         # headless: write a recording
  selftof view long.mcap --serve --stride 5 --start 30 --end 90
"""


@click.command("view", help=HELP)
@click.argument("log", type=click.Path(exists=True, path_type=Path))
@click.option(
    "--save", "save", type=click.Path(path_type=Path), help="Write an .rrd file (no viewer)."
)
@click.option("--spawn", is_flag=True, help="Open the native viewer (the default).")
@click.option("--serve", is_flag=True, help="Serve the web viewer and print its address.")
@click.option(
    "--force",
    is_flag=True,
    help="Replace the --save file if it is a Rerun recording (never the log or another file).",
)
@click.option(
    "--stride",
    type=click.IntRange(1),
    default=1,
    show_default=True,
    help="Every N-th camera frame.",
)
@click.option(
    "--start",
    type=click.FloatRange(0.0),
    help="Start this many seconds after the log begins (within the log).",
)
@click.option(
    "--end",
    type=click.FloatRange(0.0, min_open=True),
    help="Stop this many seconds after the log begins.",
)
@log_options(pose=True, sync=False)
@click.option(
    "--depth-topic",
    default="/selftof/depth",
    show_default=True,
    help="Enhanced depth topic (its CameraInfo is camera_info beside it); 'none' to leave it out.",
)
@click.option(
    "--depth-range",
    default="0,4",
    show_default=True,
    help="Colour range of every depth image, metres: LO,HI.",
)
@click.option(
    "--max-points",
    type=click.IntRange(1),
    default=10_000,
    show_default=True,
    help="Most 3D points per frame (the depth is subsampled to fit; 16 bytes a point).",
)
@click.option(
    "--image-format",
    type=click.Choice(["jpeg", "png", "raw"]),
    default="jpeg",
    show_default=True,
    help="How raw camera frames and error images are stored (JPEG/PNG frames stay as they are).",
)
@click.option(
    "--jpeg-quality",
    type=click.IntRange(1, 100),
    default=90,
    show_default=True,
    help="JPEG quality of --image-format jpeg.",
)
@click.option(
    "--depth-format",
    type=click.Choice(["png", "raw"]),
    default="png",
    show_default=True,
    help="How depth images are stored: 16-bit PNG in 1 mm steps, or raw float32.",
)
@click.option(
    "--grpc-port", type=click.IntRange(1, 65535), help="gRPC port for --serve [default: 9876]."
)
@click.option(
    "--web-port", type=click.IntRange(1, 65535), help="Web viewer port for --serve [default: 9090]."
)
def command(
    log: Path,
    save: Path | None,
    spawn: bool,
    serve: bool,
    force: bool,
    stride: int,
    start: float | None,
    end: float | None,
    reading: LogOptions,
    depth_topic: str,
    depth_range: str,
    max_points: int,
    image_format: Literal["jpeg", "png", "raw"],
    jpeg_quality: int,
    depth_format: Literal["png", "raw"],
    grpc_port: int | None,
    web_port: int | None,
) -> None:
    from selftof.errors import UsageError
    from selftof.viz.config import ViewConfig
    from selftof.viz.view import ViewOutput, view_log

    if sum((save is not None, spawn, serve)) > 1:
        raise UsageError("choose one of --save, --spawn and --serve")
    if force and save is None:
        raise UsageError("--force only applies to --save")
    mode: Literal["save", "spawn", "serve"] = (
        "save" if save is not None else "serve" if serve else "spawn"
    )
    if (grpc_port is not None or web_port is not None) and not serve:
        raise UsageError("--grpc-port and --web-port only apply to --serve")
    lo, hi = parse_floats(depth_range, "--depth-range", (2,))
    cfg = ViewConfig(
        depth_range_m=(lo, hi),
        max_points=max_points,
        image_format=image_format,
        jpeg_quality=jpeg_quality,
        depth_format=depth_format,
        intrinsics=reading.camera_intrinsics(),
        layout=reading.layout_config(),
        tof=reading.tof_config(),
    )
    output = ViewOutput(
        mode=mode,
        path=save,
        overwrite=force,
        grpc_port=grpc_port,
        web_port=web_port,
    )

    def announce(url: str) -> None:
        click.echo(f"serving the web viewer at {url}")

    with lazy_progress("viewing", unit="frame") as progress:
        result = view_log(
            log,
            output,
            cfg=cfg,
            choice=replace(reading.topics(), pose=None),  # view reads the pose topic itself
            pose_topic=reading.pose_topic,
            depth_topic=depth_topic,
            stride=stride,
            start_s=start,
            end_s=end,
            progress=progress,
            on_url=announce,
        )
    parts = [f"{result.camera_frames} camera frames", f"{result.tof_frames} ToF frames"]
    if result.topics.depth is not None:
        parts.append(f"{result.depth_frames} enhanced depth")
    if result.topics.gt is not None:
        parts.append(f"{result.gt_frames} ground truth")
    if result.topics.pose is not None:
        parts.append(f"{result.poses} poses")
    where = f" to {result.output}" if result.output is not None else ""
    click.echo(f"logged {', '.join(parts)}{where}")
    if result.undecodable:
        click.echo(f"skipped {result.undecodable} messages that could not be decoded", err=True)
    if result.mean_abs_rel is not None:
        click.echo(f"enhanced depth vs ground truth: mean abs-rel {result.mean_abs_rel:.3f}")
    if result.output is not None:
        click.echo(f"open it with: rerun {result.output}")
    if mode == "serve":
        click.echo("serving; press Ctrl-C to stop")
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
        finally:
            result.close()
    else:
        result.close()
