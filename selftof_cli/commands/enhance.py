"""`selftof enhance`: the log plus dense metric depth, as a new MCAP file."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from selftof_cli.options import (
    layout_config,
    layout_options,
    lazy_progress,
    max_range_option,
    parse_intrinsics,
    sync_tolerance_option,
    tof_config,
    valid_status_option,
)

HELP = """\
Write a copy of LOG with dense metric depth added: every message, schema, channel, metadata
record and attachment of the input unchanged (ROS 1 / ROS 2 bags become MCAP with the ros2
profile), plus for every camera frame a 32FC1 depth image in metres (NaN where there is no
depth) with the camera frame's header, the CameraInfo that matches it exactly, optionally a
point cloud, and a `selftof.enhance` metadata record (model, checkpoint sha256, settings,
version). Foxglove, Rerun (`rerun OUT.mcap`) and ROS 2 tools read it as it is.

--method selftof (the default) runs a trained model: the one bundled with selftof unless --model
names a run directory from `selftof train`, a checkpoint file or an export (`selftof export`);
the model used is printed before the run starts. nearest, bilinear and guided are the classic
zone upsampling baselines and need no model. Camera frames are paired with ToF frames as
`selftof ingest` pairs them; the topic and layout options are ingest's. Depth comes at the
model's resolution, or --output-size native (the zones' region at the camera's resolution) or
WxH.

The input is never modified; OUT is written to a temporary file and renamed when complete,
and an existing OUT is replaced only with --force and only if selftof enhance wrote it (never
the input, nor any other file). Details: docs/enhance.md, docs/safety.md.

Example:

\b
  selftof enhance demo.mcap -o out.mcap                  # the bundled default model
  selftof enhance demo.mcap -o out.mcap --model runs/a
  selftof enhance demo.mcap -o out.mcap --method bilinear --output-size native
  selftof enhance robot.bag -o robot.enhanced.mcap --model runs/a/model.pt --points
  selftof enhance log/ -o out.mcap --model runs/a --device cuda --batch-size 32 --force
"""


def _topic_options(func: Any) -> Any:
    """Add the input --*-topic options (ingest's, less ground truth, which enhance ignores)."""
    for option in reversed(
        [
            click.option("--camera-topic", help="Camera image topic, when several fit."),
            click.option("--camera-info-topic", help="Camera intrinsics topic (CameraInfo)."),
            click.option("--tof-topic", help="ToF topic (zones message or 8x8 / 4x4 image)."),
            click.option("--tof-info-topic", help="CameraInfo of a ToF image topic (its FoV)."),
        ]
    ):
        func = option(func)
    return func


@click.command("enhance", help=HELP)
@click.argument("log", type=click.Path(exists=True, path_type=Path))
@click.option("-o", "--output", type=click.Path(path_type=Path), required=True, help="MCAP file.")
@click.option(
    "--method",
    type=click.Choice(["selftof", "nearest", "bilinear", "guided"]),
    default="selftof",
    show_default=True,
    help="A trained model, or a zone upsampling baseline.",
)
@click.option(
    "--model",
    metavar="RUN_OR_CKPT",
    help="Training run directory, checkpoint or export file, or `default` (method selftof) "
    "[default: the bundled model].",
)
@click.option(
    "--depth-topic", default="/selftof/depth", show_default=True, help="Topic of the depth."
)
@click.option(
    "--depth-info-topic",
    help="Topic of the depth's CameraInfo [default: camera_info beside the depth topic].",
)
@click.option(
    "--output-size",
    default="model",
    show_default=True,
    help="Depth resolution: model, native (the zone region at camera resolution), N or WxH "
    "(width first).",
)
@click.option("--points", is_flag=True, help="Also write a PointCloud2 (x, y, z, rgb).")
@click.option(
    "--points-stride",
    type=click.IntRange(1),
    default=2,
    show_default=True,
    help="Every N-th pixel as a point.",
)
@click.option(
    "--batch-size", type=click.IntRange(1), default=8, show_default=True, help="Frames per batch."
)
@click.option("--device", default="auto", show_default=True, help="auto, cpu, cuda or cuda:N.")
@click.option(
    "--precision",
    type=click.Choice(["auto", "fp32", "bf16"]),
    default="auto",
    show_default=True,
    help="auto: bf16 where the hardware runs it fast (AMX CPUs, GPUs).",
)
@click.option(
    "--threads", type=click.IntRange(1), help="CPU threads for the network [default: torch's]."
)
@_topic_options
@layout_options
@click.option(
    "--size",
    help="Working size of the baselines: N or WxH, width first [default: 256; a model: its own].",
)
@valid_status_option
@max_range_option
@sync_tolerance_option
@click.option(
    "--compression",
    type=click.Choice(["zstd", "lz4", "none"]),
    default="zstd",
    show_default=True,
    help="Chunk compression of OUT.",
)
@click.option(
    "--force",
    is_flag=True,
    help="Replace OUT if it is a log selftof enhance wrote (never another file).",
)
def command(
    log: Path,
    output: Path,
    method: str,
    model: str | None,
    depth_topic: str,
    depth_info_topic: str | None,
    output_size: str,
    points: bool,
    points_stride: int,
    batch_size: int,
    device: str,
    precision: str,
    threads: int | None,
    intrinsics: str | None,
    camera_topic: str | None,
    camera_info_topic: str | None,
    tof_topic: str | None,
    tof_info_topic: str | None,
    layout: str,
    tof_fov: str | None,
    transpose_zones: bool,
    flip_zones_x: bool,
    flip_zones_y: bool,
    size: str | None,
    valid_status: str,
    max_range: float,
    sync_tolerance_s: float | None,
    compression: str,
    force: bool,
) -> None:
    from selftof.config import parse_size
    from selftof.data.config import IngestConfig, SyncConfig
    from selftof.errors import UsageError
    from selftof.inference.enhance import EnhanceConfig, enhance_log
    from selftof.io.detect import NONE, TopicChoice

    if model is not None and method != "selftof":
        raise UsageError(f"--model is for --method selftof, not {method}")
    if size is not None and method == "selftof":
        raise UsageError("--size is for the baselines; a model runs at its training size")
    cfg = EnhanceConfig(
        method=method,
        model=model,
        ingest=IngestConfig(
            topics=TopicChoice(camera_topic, camera_info_topic, tof_topic, tof_info_topic, NONE),
            intrinsics=parse_intrinsics(intrinsics),
            layout=layout_config(
                layout,
                tof_fov,
                transpose_zones,
                flip_zones_x,
                flip_zones_y,
                parse_size(size or "256"),
            ),
            tof=tof_config(valid_status, max_range),
            sync=SyncConfig(tolerance_s=sync_tolerance_s),
        ),
        depth_topic=depth_topic,
        camera_info_topic=depth_info_topic,
        points=points,
        points_stride=points_stride,
        output_size=output_size,
        batch_size=batch_size,
        device=device,
        precision=precision,
        threads=threads,
        compression=compression,  # type: ignore[arg-type]
    )

    def announce(model_line: str) -> None:
        click.echo(f"model: {model_line}", err=True)

    with lazy_progress("enhancing", unit="frames") as progress:
        summary = enhance_log(log, output, cfg, progress, force=force, announce=announce)
    click.echo(summary.to_text())
