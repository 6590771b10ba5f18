"""`selftof ingest`: turn logs into a training dataset."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import click

from selftof_cli.commands.inspect import (
    lazy_progress,
    parse_ints,
    topic_options,
    valid_status_option,
)

HELP = """\
Read logs and write one dataset folder for `selftof train`: camera frames cropped to the ToF
zones' region and resized to the model input, the zones (mean, sigma, validity) of the nearest
ToF frame, intrinsics, ground truth when the log has it, (source, target, source) triplets with
a validation split, and a manifest. See docs/logs.md for what is understood and the format.

LOG... are MCAP files, ROS 2 bag folders (mcap or sqlite3) or ROS 1 .bag files; topics are found
by schema (name them with --*-topic when several fit). --layout says where the zones fall:
`fov` (the sensor beside the camera, 45x45 degrees or as its messages say), `full` (the zones
tile the whole image) or a JSON file of per-zone pixel boxes.

Example:

\b
  selftof ingest demo.mcap -o ds/
  selftof ingest run1.mcap run2.mcap -o ds/ --stride 2 --val-fraction 0.2
  selftof ingest robot.bag -o ds/ --intrinsics 611.2,609.6,323.4,244.9 --transpose-zones
  selftof ingest log/ -o ds/ --layout full --size 256 --force
"""


def _floats(text: str, option: str, count: tuple[int, ...]) -> tuple[float, ...]:
    """Parse comma-separated numbers, requiring one of `count` values."""
    from selftof.errors import UsageError

    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise UsageError(f"{option} takes comma-separated numbers, got {text!r}") from None
    if len(values) not in count:
        need = " or ".join(map(str, count))
        raise UsageError(f"{option} takes {need} numbers, got {text!r}")
    return values


def _size(text: str) -> tuple[int, int]:
    """Parse --size: N (square) or WxH."""
    from selftof.errors import UsageError

    parts = text.lower().split("x")
    try:
        values = [int(p) for p in parts]
    except ValueError:
        values = []
    if len(values) not in (1, 2) or min(values) <= 0:
        raise UsageError(f"--size takes N or WxH (pixels), got {text!r}")
    return (values[0], values[0]) if len(values) == 1 else (values[0], values[1])


@click.command("ingest", help=HELP)
@click.argument("logs", nargs=-1, required=True, type=click.Path(exists=True, path_type=Path))
@click.option(
    "-o", "--output", type=click.Path(path_type=Path), required=True, help="Dataset folder."
)
@click.option("--intrinsics", help="fx,fy,cx,cy of the camera, for logs without a camera info.")
@topic_options
@click.option(
    "--layout",
    default="fov",
    show_default=True,
    help="Zone layout: fov, full, or a JSON file of per-zone boxes.",
)
@click.option("--tof-fov", help="ToF field of view in degrees: H or H,V (fov layout).")
@click.option("--transpose-zones", is_flag=True, help="Transpose the zone grid.")
@click.option("--flip-zones-x", is_flag=True, help="Mirror the zone columns (after transpose).")
@click.option("--flip-zones-y", is_flag=True, help="Mirror the zone rows (after transpose).")
@click.option("--size", default="256", show_default=True, help="Model input: N or WxH pixels.")
@click.option("--stride", type=int, default=5, show_default=True, help="A target every N frames.")
@click.option(
    "--offset-s",
    type=float,
    default=1.0 / 3.0,
    show_default="0.333",
    help="Source frames this many seconds before and after the target.",
)
@valid_status_option
@click.option(
    "--max-range", type=float, default=4.0, show_default=True, help="Farther zones are invalid (m)."
)
@click.option(
    "--sync-tolerance-s",
    type=float,
    help="Largest camera-ToF stamp difference of a pair [default: half the ToF period].",
)
@click.option(
    "--min-motion",
    type=float,
    default=0.01,
    show_default=True,
    help="Drop triplets whose frames differ less (mean absolute grey difference, 0-1).",
)
@click.option(
    "--val-fraction",
    type=float,
    default=0.1,
    show_default=True,
    help="Part of each log (its end) kept for validation.",
)
@click.option("--force", is_flag=True, help="Replace an existing dataset folder.")
def command(
    logs: tuple[Path, ...],
    output: Path,
    intrinsics: str | None,
    camera_topic: str | None,
    camera_info_topic: str | None,
    tof_topic: str | None,
    tof_info_topic: str | None,
    gt_topic: str | None,
    layout: str,
    tof_fov: str | None,
    transpose_zones: bool,
    flip_zones_x: bool,
    flip_zones_y: bool,
    size: str,
    stride: int,
    offset_s: float,
    valid_status: str,
    max_range: float,
    sync_tolerance_s: float | None,
    min_motion: float,
    val_fraction: float,
    force: bool,
) -> None:
    from selftof.data.config import (
        IngestConfig,
        LayoutConfig,
        SyncConfig,
        ToFConfig,
        TripletConfig,
    )
    from selftof.data.ingest import ingest_logs
    from selftof.errors import UsageError
    from selftof.io.detect import TopicChoice

    k = None
    if intrinsics is not None:
        fx, fy, cx, cy = _floats(intrinsics, "--intrinsics", (4,))
        k = (fx, fy, cx, cy)
    fov = None
    if tof_fov is not None:
        values = _floats(tof_fov, "--tof-fov", (1, 2))
        fov = (values[0], values[-1])
    kind: Literal["fov", "full", "boxes"] = "boxes"
    boxes: str | None = layout
    if layout in ("fov", "full"):
        kind, boxes = ("fov" if layout == "fov" else "full"), None
    if boxes is not None and not Path(boxes).is_file():
        raise UsageError(f"--layout {layout}: not fov, full or a zone-box file")
    width, height = _size(size)
    if stride < 1 or offset_s <= 0 or not 0.0 <= val_fraction < 1.0:
        raise UsageError("--stride must be >= 1, --offset-s > 0 and --val-fraction in [0, 1)")
    cfg = IngestConfig(
        topics=TopicChoice(camera_topic, camera_info_topic, tof_topic, tof_info_topic, gt_topic),
        intrinsics=k,
        layout=LayoutConfig(
            kind=kind,
            boxes_path=boxes,
            tof_fov_deg=fov,
            transpose=transpose_zones,
            flip_x=flip_zones_x,
            flip_y=flip_zones_y,
            width=width,
            height=height,
        ),
        tof=ToFConfig(
            valid_status=parse_ints(valid_status, "--valid-status"), max_range_m=max_range
        ),
        sync=SyncConfig(tolerance_s=sync_tolerance_s),
        triplets=TripletConfig(
            stride=stride, offset_s=offset_s, min_motion=min_motion, val_fraction=val_fraction
        ),
    )
    with lazy_progress("ingesting", unit="msg") as progress:
        summary = ingest_logs(logs, output, cfg, progress, force=force)
    click.echo(summary.to_text())
