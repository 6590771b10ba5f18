"""`selftof enhance`: the log plus dense metric depth, as a new MCAP file."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from selftof.evaluation.methods import METHODS, MODEL_METHOD
from selftof_cli.options import LogOptions, flip_average_option, lazy_progress, log_options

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
WxH. --backend onnxruntime runs an ONNX graph written by `selftof export --format onnx` (the
network and its scale recovery) with onnxruntime on the CPU, in fp32 (the onnx extra).

The input is never modified; OUT is written to a temporary file and renamed when complete,
and an existing OUT is replaced only with --force and only if selftof enhance wrote it (never
the input, nor any other file). Details: docs/enhance.md, docs/safety.md.

Several logs go into a folder with --output-dir DIR (each LOG as DIR/NAME.mcap, written
atomically): they run in parallel processes on this machine (--jobs), or with --ray as Ray
tasks on a cluster (the ray extra; every node must see the logs, the model and DIR at the same
paths). A log that fails is reported and the others finish (exit 1 at the end); a rerun skips
the logs already enhanced from the same log with the same settings (--force redoes them).
Put --ray after the logs, or write --ray=ADDRESS. Details: docs/enhance.md.

Example:

\b
  selftof enhance demo.mcap -o out.mcap                  # the bundled default model
  selftof enhance demo.mcap -o out.mcap --model runs/a
  selftof enhance demo.mcap -o out.mcap --method bilinear --output-size native
  selftof enhance robot.bag -o robot.enhanced.mcap --model runs/a/model.pt --points
  selftof enhance log/ -o out.mcap --model runs/a --device cuda --batch-size 32 --force
  selftof enhance demo.mcap -o out.mcap --model a.onnx --backend onnxruntime
  selftof enhance logs/*.mcap --output-dir enhanced/ --jobs 4
  selftof enhance /shared/logs/*.mcap --output-dir /shared/enhanced --ray auto
"""


@click.command("enhance", help=HELP)
@click.argument(
    "logs", metavar="LOG...", nargs=-1, required=True, type=click.Path(exists=True, path_type=Path)
)
@click.option("-o", "--output", type=click.Path(path_type=Path), help="MCAP file (one LOG).")
@click.option(
    "--output-dir",
    type=click.Path(path_type=Path),
    help="Folder to enhance every LOG into, as NAME.mcap (made if missing).",
)
@click.option(
    "--jobs",
    type=click.IntRange(1),
    help="Logs enhanced at once on this machine (--output-dir) [default: one per core].",
)
@click.option(
    "--ray",
    "ray_address",
    is_flag=False,
    flag_value="",
    metavar="[ADDRESS]",
    help="Run the logs as Ray tasks (--output-dir): on the cluster at ADDRESS (auto, HOST:PORT,"
    " ray://HOST:PORT), or RAY_ADDRESS / a local instance when none is given.",
)
@click.option(
    "--method",
    type=click.Choice(METHODS),
    default=MODEL_METHOD,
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
    "--backend",
    type=click.Choice(["torch", "onnxruntime"]),
    default="torch",
    show_default=True,
    help="Run the model with torch, or an ONNX graph (selftof export --format onnx) with "
    "onnxruntime on the CPU.",
)
@click.option(
    "--threads", type=click.IntRange(1), help="CPU threads for the network [default: torch's]."
)
@flip_average_option
@log_options(ground_truth=False)
@click.option(
    "--size",
    help="Working size of the baselines: N or WxH, width first [default: 256; a model: its own].",
)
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
    logs: tuple[Path, ...],
    output: Path | None,
    output_dir: Path | None,
    jobs: int | None,
    ray_address: str | None,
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
    backend: str,
    threads: int | None,
    flip_average: bool | None,
    reading: LogOptions,
    size: str | None,
    compression: str,
    force: bool,
) -> None:
    from selftof.config import parse_size
    from selftof.errors import UsageError
    from selftof.inference.enhance import EnhanceConfig, enhance_log

    if output_dir is None:
        if output is None:
            raise UsageError("name the output: -o OUT.mcap (one log) or --output-dir DIR")
        if len(logs) > 1:
            raise UsageError(f"{len(logs)} logs need --output-dir DIR (-o names one output)")
        if jobs is not None or ray_address is not None:
            raise UsageError("--jobs and --ray are for --output-dir")
    elif output is not None:
        raise UsageError("give -o OUT.mcap or --output-dir DIR, not both")
    if model is not None and method != "selftof":
        raise UsageError(f"--model is for --method selftof, not {method}")
    if flip_average is not None and method != "selftof":
        raise UsageError(f"--flip-average is for --method selftof, not {method}")
    if size is not None and method == "selftof":
        raise UsageError("--size is for the baselines; a model runs at its training size")
    cfg = EnhanceConfig(
        method=method,
        model=model,
        ingest=reading.ingest_config(parse_size(size) if size else None),
        depth_topic=depth_topic,
        camera_info_topic=depth_info_topic,
        points=points,
        points_stride=points_stride,
        output_size=output_size,
        batch_size=batch_size,
        device=device,
        precision=precision,
        backend=backend,  # type: ignore[arg-type]
        threads=threads,
        flip_average=flip_average,
        compression=compression,  # type: ignore[arg-type]
    )

    if output_dir is not None:
        _enhance_many(logs, output_dir, cfg, jobs, ray_address, force)
        return

    def announce(model_line: str) -> None:
        click.echo(f"model: {model_line}", err=True)

    assert output is not None
    with lazy_progress("enhancing", unit="frames") as progress:
        summary = enhance_log(logs[0], output, cfg, progress, force=force, announce=announce)
    click.echo(summary.to_text())


def _enhance_many(
    logs: tuple[Path, ...],
    output_dir: Path,
    cfg: Any,
    jobs: int | None,
    ray_address: str | None,
    force: bool,
) -> None:
    """Enhance every log into the folder; a line per log as it ends; exit 1 if any failed."""
    from selftof.errors import SelftofError
    from selftof.inference.batch import LogResult, enhance_logs

    def report(result: LogResult, done: int, total: int) -> None:
        click.echo(f"[{done}/{total}] {result.to_text()}")

    summary = enhance_logs(
        logs, output_dir, cfg, jobs=jobs, ray_address=ray_address, force=force, report=report
    )
    click.echo(summary.to_text())
    if summary.failed:
        raise SelftofError(
            f"{len(summary.failed)} of {len(summary.results)} logs failed (listed above); the "
            "others are enhanced, and a rerun does only what is left"
        )
