"""`selftof simulate`: write a synthetic recorded session with ground truth."""

from __future__ import annotations

import os
import time
from pathlib import Path

import click

HELP = """\
Render a synthetic recorded session and write it as a robot log: a procedural indoor room
(seeded), a hand-held or ground-robot camera path, RGB at 30 Hz, a VL53L5CX-like 8x8 ToF at
15 Hz on its own clock (DELTAR's zone model), ground-truth depth and camera pose.

--scene default (the default) makes sessions about as hard as real rooms, calibrated against
NYU Depth v2: cluttered rooms with dark and glossy surfaces, a ToF mounted beside the camera
(the true transform in /tf_static) with realistic noise, dropouts and statuses, a camera with
auto exposure, noise, motion blur, vignetting and JPEG artefacts, and robot sessions that stop
and start. --scene simple gives the clean rooms of selftof 0.1: an ideal co-located ToF, an
ideal camera, hand-held motion. See docs/simulator.md.

Topics: /camera/color/image_raw (or .../compressed with --image-format jpeg),
/camera/color/camera_info, /tof/zones (selftof_msgs/msg/ToFZones; or /tof/depth/image_raw +
/tof/depth/camera_info with --tof-format image), /ground_truth/depth (32FC1 metres),
/ground_truth/pose (world_T_cam, frame world, z up), /tf_static. See docs/simulator.md.

Equal options and seed give a bit-identical file. Any other setting of the simulator can be
changed with --set (keys as in selftof.sim.SimConfig).

Example:

\b
  selftof simulate -o demo.mcap
  selftof simulate -o clean.mcap --scene simple
  selftof simulate -o room7.mcap --seed 7 --frames 600 --drop-rate 0.2
  selftof simulate -o small.mcap --width 320 --height 240 --tof-grid 4
  selftof simulate -o demo_bag --format sqlite3 --image-format jpeg
  selftof simulate -o demo.bag --format ros1 --tof-format image --force
  selftof simulate -o big.mcap --set scene.room_size_m=6,8 --set motion.speed_m_s=0.3,0.5
  selftof simulate -o robot.mcap --set motion.profile=robot --set camera.motion_blur=false
"""

_BASE_WIDTH = 640  # the default focal length is 525 px at this width (NYU / Kinect)


@click.command("simulate", help=HELP)
@click.option(
    "-o",
    "--output",
    type=click.Path(path_type=Path),
    required=True,
    help="Log to write: a .mcap file (--format mcap), a .bag file (ros1) or a bag folder "
    "(sqlite3).",
)
@click.option(
    "--scene",
    type=click.Choice(["default", "simple"]),
    default="default",
    show_default=True,
    help="Scene preset: realistic rooms and sensors, or the clean rooms of selftof 0.1.",
)
@click.option(
    "--seed",
    type=click.IntRange(0),
    default=0,
    show_default=True,
    help="Seed of the room, path and noise.",
)
@click.option(
    "--frames",
    type=click.IntRange(1),
    default=300,
    show_default=True,
    help="Camera frames (30 Hz: 300 is 10 s).",
)
@click.option(
    "--width", type=click.IntRange(8), default=640, show_default=True, help="Image width (px)."
)
@click.option(
    "--height", type=click.IntRange(8), default=480, show_default=True, help="Image height (px)."
)
@click.option(
    "--fx",
    type=click.FloatRange(0, min_open=True),
    help="Focal length in pixels.  [default: 525 scaled to --width]",
)
@click.option(
    "--fy",
    type=click.FloatRange(0, min_open=True),
    help="Vertical focal length in pixels.  [default: --fx]",
)
@click.option(
    "--tof-grid",
    type=click.Choice(["8", "4"]),
    default="8",
    show_default=True,
    help="ToF zones per side (8x8 or 4x4).",
)
@click.option(
    "--drop-rate",
    type=click.FloatRange(0.0, 1.0),
    default=0.0,
    show_default=True,
    help="Probability that a zone is lost at random (status 1 or 255).",
)
@click.option(
    "--range-noise/--no-range-noise",
    default=None,
    help="Gaussian range noise on valid zones, with the sigma they report.  "
    "[default: the scene preset's: on for default, off for simple]",
)
@click.option(
    "--image-format",
    type=click.Choice(["raw", "jpeg"]),
    default="raw",
    show_default=True,
    help="Camera messages: raw rgb8 Image or JPEG CompressedImage.",
)
@click.option(
    "--tof-format",
    type=click.Choice(["zones", "image"]),
    default="zones",
    show_default=True,
    help="ToF messages: selftof_msgs/ToFZones, or an 8x8 32FC1 Image as ROS drivers publish.",
)
@click.option(
    "--format",
    "log_format",
    type=click.Choice(["mcap", "sqlite3", "ros1"]),
    default="mcap",
    show_default=True,
    help="Container: MCAP file, ROS 2 sqlite3 bag folder, or ROS 1 .bag file.",
)
@click.option(
    "--workers",
    type=click.IntRange(0),
    default=0,
    show_default=True,
    help="Processes rendering frames; 0 = one per CPU core (up to 4). Output is the same.",
)
@click.option(
    "--set",
    "overrides",
    multiple=True,
    metavar="KEY=VALUE",
    help="Override any SimConfig field, e.g. scene.room_size_m=3,5 or tof.rate_hz=10.",
)
@click.option(
    "--force",
    is_flag=True,
    help="Replace OUTPUT if it is a log selftof simulate wrote (never another file or folder).",
)
def command(
    output: Path,
    scene: str,
    seed: int,
    frames: int,
    width: int,
    height: int,
    fx: float | None,
    fy: float | None,
    tof_grid: str,
    drop_rate: float,
    range_noise: bool | None,
    image_format: str,
    tof_format: str,
    log_format: str,
    workers: int,
    overrides: tuple[str, ...],
    force: bool,
) -> None:
    import dataclasses

    from selftof.config import apply_overrides
    from selftof.sim import sim_preset, simulate_session
    from selftof_cli.common import progress_bar

    focal = fx if fx is not None else 525.0 * width / _BASE_WIDTH
    base = sim_preset(scene, seed=seed, frames=frames)
    tof = dataclasses.replace(base.tof, grid=int(tof_grid), drop_rate=drop_rate)
    if range_noise is not None:
        tof = dataclasses.replace(tof, range_noise=range_noise)
    cfg = dataclasses.replace(
        base,
        camera=dataclasses.replace(
            base.camera, width=width, height=height, fx=focal, fy=fy if fy is not None else focal
        ),
        tof=tof,
        image_format=image_format,  # type: ignore[arg-type]  # click.Choice checked it
        tof_format=tof_format,  # type: ignore[arg-type]
        log_format=log_format,  # type: ignore[arg-type]
    )
    cfg = apply_overrides(cfg, list(overrides))
    n_workers = workers if workers > 0 else min(os.cpu_count() or 1, 4)
    start = time.monotonic()
    with progress_bar("simulate", unit="frames") as progress:
        summary = simulate_session(cfg, output, progress, overwrite=force, workers=n_workers)
    elapsed = time.monotonic() - start
    size = (
        sum(p.stat().st_size for p in output.rglob("*"))
        if output.is_dir()
        else output.stat().st_size
    )
    lx, ly, lz = summary.room_size_m
    click.echo(f"wrote {output} ({summary.log_format}, {size / 1e6:.1f} MB) in {elapsed:.1f} s")
    click.echo(
        f"  {summary.frames} camera frames, {summary.tof_frames} ToF frames, "
        f"{summary.duration_s:.2f} s; room {lx:.1f} x {ly:.1f} x {lz:.1f} m, "
        f"{summary.primitives} primitives"
    )
    still = (
        f", still {100 * summary.still_fraction:.0f} % of the time"
        if summary.still_fraction
        else ""
    )
    click.echo(
        f"  {summary.motion_profile} camera {summary.mean_speed_m_s:.2f} m/s mean, "
        f"{summary.max_rate_deg_s:.0f} deg/s max{still}; "
        f"valid zones {100 * summary.valid_zone_fraction:.0f} %"
    )
    for topic, count in summary.messages.items():
        click.echo(f"  {topic}: {count}")
