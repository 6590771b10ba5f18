"""`selftof view --save` speed, recording size and peak memory against the log's length.

Writes synthetic enhanced logs of each length (30 Hz 640x480 rgb8 camera + camera info, 640x480
32FC1 ground truth, 256x256 32FC1 enhanced depth + its camera info, a pose per frame, 15 Hz 8x8
ToF zones; random pixels, so nothing compresses away), then runs `view_log` on each in a fresh
process and prints its wall time, frames per second, the `.rrd` size per frame and the process's
peak resident memory. Memory should not grow with the length (issue 9: "memory stays bounded").
`--raw` stores every image raw and every point (`--image-format raw --depth-format raw
--max-points 60000`), as `view` did before it compressed.

    .venv/bin/python benchmarks/view.py --frames 100 400 [--raw]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from selftof.io.msgdefs import TOF_ZONES_TYPE, typestore
from selftof.io.writer import LogWriter, camera_info_msg, header_msg, image_msg, pose_stamped_msg
from selftof.types import Intrinsics

T0_NS = 1_700_000_000 * 1_000_000_000
CAMERA_PERIOD_NS = 33_333_333
K = Intrinsics(525.0, 525.0, 319.5, 239.5, 640, 480)
DEPTH_K = Intrinsics(307.0, 307.0, 127.5, 127.5, 256, 256)
FRAME = "camera_color_optical_frame"

_CHILD = """
import resource, sys, time
from pathlib import Path
from selftof.viz.config import ViewConfig
from selftof.viz.view import ViewOutput, view_log
raw = ViewConfig(image_format="raw", depth_format="raw", max_points=60_000)
cfg = raw if sys.argv[3] == "raw" else ViewConfig()
start = time.perf_counter()
result = view_log(Path(sys.argv[1]), ViewOutput("save", Path(sys.argv[2])), cfg=cfg)
print(result.camera_frames, time.perf_counter() - start,
      resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""


def _zones(stamp_ns: int, rng: np.random.Generator) -> object:
    return typestore().types[TOF_ZONES_TYPE](
        header=header_msg(stamp_ns, "tof_optical_frame"),
        rows=8,
        cols=8,
        fov_x_deg=45.0,
        fov_y_deg=45.0,
        distance_mm=rng.integers(500, 3500, 64).astype(np.int16),
        range_sigma_mm=np.full(64, 10, np.uint16),
        target_status=np.full(64, 5, np.uint8),
    )


def write_log(path: Path, frames: int) -> None:
    """Write a synthetic enhanced session of `frames` camera frames."""
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (K.height, K.width, 3), dtype=np.uint8)
    gt = (0.5 + 3 * rng.random((K.height, K.width))).astype(np.float32)
    dense = (0.5 + 3 * rng.random((DEPTH_K.height, DEPTH_K.width))).astype(np.float32)
    with LogWriter(path, "mcap", overwrite=True, compression="none") as log:
        for i in range(frames):
            s = T0_NS + i * CAMERA_PERIOD_NS
            log.write("/camera/color/image_raw", image_msg(s, FRAME, image, "rgb8"), s)
            log.write("/camera/color/camera_info", camera_info_msg(s, FRAME, K), s)
            log.write("/ground_truth/depth", image_msg(s, FRAME, gt, "32FC1"), s)
            log.write("/selftof/depth", image_msg(s, FRAME, dense, "32FC1"), s)
            log.write("/selftof/camera_info", camera_info_msg(s, FRAME, DEPTH_K), s)
            pose = pose_stamped_msg(s, "world", [0.01 * i, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0])
            log.write("/ground_truth/pose", pose, s)
            if i % 2 == 0:
                log.write("/tof/zones", _zones(s + 5_000_000, rng), s + 9_000_000)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, nargs="+", default=[100, 400])
    parser.add_argument("--raw", action="store_true", help="store images raw, every point")
    args = parser.parse_args()
    print(f"{'frames':>7} {'seconds':>8} {'frames/s':>9} {'MB/frame':>9} {'peak RSS MB':>12}")
    with tempfile.TemporaryDirectory() as tmp:
        for frames in args.frames:
            log, out = Path(tmp) / f"log{frames}.mcap", Path(tmp) / f"log{frames}.rrd"
            write_log(log, frames)
            run = subprocess.run(
                [sys.executable, "-c", _CHILD, str(log), str(out), "raw" if args.raw else "-"],
                capture_output=True,
                text=True,
                check=True,
            )
            logged, seconds, rss_kb = run.stdout.split()
            size_mb = out.stat().st_size / 1e6 / int(logged)
            print(
                f"{logged:>7} {float(seconds):8.1f} {int(logged) / float(seconds):9.1f} "
                f"{size_mb:9.2f} {int(rss_kb) / 1024:12.0f}"
            )
            log.unlink()
            out.unlink()


if __name__ == "__main__":
    main()
