"""Render speed of `selftof simulate` at the default 640x480, 30 Hz camera + 15 Hz 8x8 ToF.

Prints, for the default demo session (seed 0):

- the pieces, median over `--sample` frames in this process: building the world (room, path,
  textures), one camera frame (ray casting, shading, tone), one ToF frame (448 x 448 rays and the
  DELTAR histogram), and writing one frame's messages;
- whole sessions of `--frames` frames through `simulate_session`, once per `--workers` value,
  wall time and CPU time (this process and its workers), and the log's size; the logs of
  different worker counts must be byte-identical.

The aim (issue 3): a 300-frame session at 640x480 in well under a minute on this machine.
On a shared machine, CPU time is the steadier figure.

    .venv/bin/python benchmarks/simulate.py --frames 300 --workers 1,2
"""

from __future__ import annotations

import argparse
import resource
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from selftof.io.writer import LogWriter, camera_info_msg, image_msg, pose_stamped_msg
from selftof.sim import SimConfig, SimSession, simulate_session
from selftof.sim.recording import torch_single_thread
from selftof.sim.trajectory import quaternion_xyzw


def _cpu_s() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _timed(fn: Callable[[], object]) -> tuple[float, float]:
    wall, cpu = time.perf_counter(), _cpu_s()
    fn()
    return time.perf_counter() - wall, _cpu_s() - cpu


def _median_ms(fn: Callable[[int], object], count: int) -> tuple[float, float]:
    walls, cpus = [], []
    for i in range(count):
        wall, cpu = _timed(lambda i=i: fn(i))
        walls.append(wall)
        cpus.append(cpu)
    return 1e3 * statistics.median(walls), 1e3 * statistics.median(cpus)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--workers", default="1,2", help="comma-separated worker counts")
    parser.add_argument("--sample", type=int, default=10, help="frames timed one by one")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    cfg = SimConfig(seed=args.seed, frames=args.frames)

    print(f"default session: {cfg.camera.width}x{cfg.camera.height}, seed {cfg.seed}")
    wall, cpu = _timed(lambda: SimSession(cfg))
    print(f"  build world            {1e3 * wall:7.1f} ms wall {1e3 * cpu:7.1f} ms CPU")
    session = SimSession(cfg)
    with torch_single_thread():
        cam_wall, cam_cpu = _median_ms(session.camera_frame, args.sample)
        tof_wall, tof_cpu = _median_ms(session.tof_frame, args.sample)
    print(f"  camera frame (median)  {cam_wall:7.1f} ms wall {cam_cpu:7.1f} ms CPU")
    print(f"  ToF frame (median)     {tof_wall:7.1f} ms wall {tof_cpu:7.1f} ms CPU")
    frames = [session.camera_frame(i) for i in range(args.sample)]
    with tempfile.TemporaryDirectory() as tmp:

        def write(_: int) -> None:
            with LogWriter(Path(tmp) / "w.mcap", overwrite=True) as log:
                for f in frames:
                    t = f.stamp_ns
                    log.write("/i", image_msg(t, "c", f.image_rgb, "rgb8"), t)
                    log.write("/c", camera_info_msg(t, "c", session.intrinsics), t)
                    log.write("/d", image_msg(t, "c", f.depth_m, "32FC1"), t)
                    rot = quaternion_xyzw(f.world_T_cam[:3, :3])
                    log.write("/p", pose_stamped_msg(t, "w", f.world_T_cam[:3, 3], rot), t)

        write_wall, write_cpu = _median_ms(write, 3)
        print(
            f"  write one frame (zstd) {write_wall / args.sample:7.1f} ms wall "
            f"{write_cpu / args.sample:7.1f} ms CPU"
        )

        logs = []
        for workers in (int(w) for w in args.workers.split(",")):
            path = Path(tmp) / f"w{workers}.mcap"
            wall, cpu = _timed(lambda p=path, w=workers: simulate_session(cfg, p, workers=w))
            size = path.stat().st_size / 1e6
            print(
                f"{args.frames} frames, {workers} worker(s): {wall:6.1f} s wall, {cpu:6.1f} s CPU, "
                f"{size:.0f} MB, {args.frames / wall:.1f} frames/s"
            )
            logs.append(path.read_bytes())
        identical = all(log == logs[0] for log in logs)
        print(f"logs identical across worker counts: {identical}")
        if not identical:
            raise SystemExit("worker counts gave different logs")


if __name__ == "__main__":
    main()
