"""`selftof ingest`: turn logs into a training dataset."""

from __future__ import annotations

from pathlib import Path

import click

from selftof_cli.options import LogOptions, lazy_progress, log_options

HELP = """\
Read logs and write one dataset folder for `selftof train`: camera frames cropped to the ToF
zones' region and resized to the model input, the zones (mean, sigma, validity) of the nearest
ToF frame, intrinsics, ground truth when the log has it (depth, and camera poses for
`selftof evaluate`'s pose errors), (source, target, source) triplets with a validation split,
and a manifest. See docs/logs.md for what is understood and the format.

LOG... are MCAP files, ROS 2 bag folders (mcap or sqlite3) or ROS 1 .bag files; topics are found
by schema (name them with --*-topic when several fit). --layout says where the zones fall:
`fov` (the sensor beside the camera, 45x45 degrees or as its messages say), `full` (the zones
tile the whole image) or a JSON file of per-zone pixel boxes.

Published data sets are read too (docs/datasets.md): NYU Depth v2's labelled .mat file (needs
--layout full; --test-split keeps the official 654 test images) and its raw scene folders
(r-*.ppm, d-*.pgm; triplets for training), with 8x8 zones simulated from the depth by DELTAR's
histogram peak; and DELTAR's ZJU-L5 folder (data.json and per-frame .h5 files with the recorded
zones and their boxes). Such datasets also carry the ground truth at the paper's resolution, for
`selftof evaluate --protocol paper`.

Example:

\b
  selftof ingest demo.mcap -o ds/
  selftof ingest run1.mcap run2.mcap -o ds/ --stride 2 --val-fraction 0.2
  selftof ingest robot.bag -o ds/ --intrinsics 611.2,609.6,323.4,244.9 --transpose-zones
  selftof ingest log/ -o ds/ --layout full --size 256 --force
  selftof ingest nyu_depth_v2_labeled.mat -o nyu_test/ --layout full --test-split
  selftof ingest nyu_raw/ -o nyu_train/ --layout full
  selftof ingest ZJUL5/ -o zjul5/
"""


@click.command("ingest", help=HELP)
@click.argument("logs", nargs=-1, required=True, type=click.Path(exists=True, path_type=Path))
@click.option(
    "-o", "--output", type=click.Path(path_type=Path), required=True, help="Dataset folder."
)
@log_options(pose=True)
@click.option(
    "--size",
    default="256",
    show_default=True,
    help="Model input: N or WxH pixels, width first (multiples of the zone grid).",
)
@click.option(
    "--stride",
    type=click.IntRange(1),
    default=5,
    show_default=True,
    help="A target every N frames.",
)
@click.option(
    "--offset-s",
    type=click.FloatRange(0.0, min_open=True),
    default=1.0 / 3.0,
    show_default="0.333",
    help="Source frames this many seconds before and after the target.",
)
@click.option(
    "--min-motion",
    type=click.FloatRange(0.0, 1.0),
    default=0.01,
    show_default=True,
    help="Drop triplets whose frames differ less (mean absolute grey difference, 0-1).",
)
@click.option(
    "--val-fraction",
    type=click.FloatRange(0.0, 1.0, max_open=True),
    default=0.1,
    show_default=True,
    help="Part of each log (its end) kept for validation, 0 to below 1.",
)
@click.option(
    "--test-split",
    is_flag=True,
    help="Published data sets: only the official test frames (NYU's 654, ZJU-L5's test list).",
)
@click.option(
    "--zone-range",
    type=float,
    default=100.0,
    show_default=True,
    help="NYU: histogram range of the simulated zones in m (SelfToF's runs: 100; DELTAR: 4).",
)
@click.option(
    "--zone-noise",
    type=float,
    default=0.0,
    show_default=True,
    help="NYU: Gaussian noise (m, 1 sigma) added to each simulated zone mean; 0: none.",
)
@click.option("--seed", type=int, default=0, show_default=True, help="NYU: seed of the zone noise.")
@click.option(
    "--force",
    is_flag=True,
    help="Replace OUTPUT if it is a dataset selftof ingest wrote (never another folder).",
)
def command(
    logs: tuple[Path, ...],
    output: Path,
    reading: LogOptions,
    size: str,
    stride: int,
    offset_s: float,
    min_motion: float,
    val_fraction: float,
    test_split: bool,
    zone_range: float,
    zone_noise: float,
    seed: int,
    force: bool,
) -> None:
    from selftof.config import parse_size
    from selftof.data.config import TripletConfig
    from selftof.data.imported import ImportConfig
    from selftof.data.ingest import ingest_logs

    cfg = reading.ingest_config(
        parse_size(size),
        TripletConfig(
            stride=stride, offset_s=offset_s, min_motion=min_motion, val_fraction=val_fraction
        ),
    )
    with lazy_progress("ingesting", unit="msg") as progress:
        imports = ImportConfig(test_split, zone_range, zone_noise, seed)
        summary = ingest_logs(logs, output, cfg, progress, force=force, imports=imports)
    click.echo(summary.to_text())
