"""Ingest speed against merely reading and decoding the same log's camera images.

Writes a synthetic 30 Hz camera + 15 Hz ToF log (raw rgb8 or JPEG), then times, best of
`--repeat` runs on a warm cache:

- read + decode: `open_log`, every camera message decoded to RGB (`decode_camera`);
- ingest: `ingest_logs` of the same log into a fresh dataset (decode, crop + resize to 256x256,
  zones, sync, triplets, motion filter, hashing, writing).

The two take turns, and the best of each is kept, wall time and CPU time (all threads): on a
shared machine the CPU time is the steadier figure.

The aim (issue 4) is ingest within 1.5x of read + decode.

    .venv/bin/python benchmarks/ingest.py --frames 300 --image jpeg
"""

from __future__ import annotations

import argparse
import math
import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from selftof.data.config import IngestConfig
from selftof.data.ingest import ingest_logs
from selftof.io.decode import decode_camera
from selftof.io.msgdefs import TOF_ZONES_TYPE, typestore
from selftof.io.reader import open_log
from selftof.io.writer import (
    LogWriter,
    camera_info_msg,
    compressed_image_msg,
    header_msg,
    image_msg,
)
from selftof.types import Intrinsics

CAMERA_PERIOD_NS = 33_333_333
TOF_PERIOD_NS = 66_666_667


def write_log(path: Path, frames: int, width: int, height: int, image: str) -> None:
    """Write a log whose camera pans over a blurred random texture."""
    rng = np.random.default_rng(0)
    texture = cv2.GaussianBlur(rng.integers(0, 256, (height, width * 2, 3), np.uint8), (0, 0), 2)
    k = Intrinsics(0.9 * width, 0.9 * width, (width - 1) / 2, (height - 1) / 2, width, height)
    zones = typestore().types[TOF_ZONES_TYPE]
    t0 = 1_700_000_000_000_000_000
    with LogWriter(path, "mcap") as log:
        for i in range(frames):
            t = t0 + i * CAMERA_PERIOD_NS
            shift = (4 * i) % width
            rgb = np.ascontiguousarray(texture[:, shift : shift + width])
            if image == "jpeg":
                _, buf = cv2.imencode(".jpg", rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 90])
                msg = compressed_image_msg(t, "cam", buf.tobytes())
                log.write("/camera/color/image_raw/compressed", msg, t)
            else:
                log.write("/camera/color/image_raw", image_msg(t, "cam", rgb, "rgb8"), t)
            log.write("/camera/color/camera_info", camera_info_msg(t, "cam", k), t)
            if i % 2 == 0:
                tof_t = t0 + (i // 2) * TOF_PERIOD_NS
                msg = zones(
                    header=header_msg(tof_t, "tof"),
                    rows=8,
                    cols=8,
                    fov_x_deg=45.0,
                    fov_y_deg=45.0,
                    distance_mm=np.full(64, 1500, np.int16),
                    range_sigma_mm=np.full(64, 10, np.uint16),
                    target_status=np.full(64, 5, np.uint8),
                )
                log.write("/tof/zones", msg, tof_t)


def read_and_decode(path: Path, topic: str) -> int:
    """Read the log and decode every camera image; return the frame count."""
    n = 0
    with open_log(path) as reader:
        for message in reader.messages([topic]):
            decode_camera(message)
            n += 1
    return n


def best_of(repeat: int, funcs: dict[str, Callable[[], object]]) -> dict[str, tuple[float, float]]:
    """Return per function the shortest wall time and CPU time of `repeat` calls, the
    functions taking turns so that load from other processes hits them alike."""
    best = {name: (math.inf, math.inf) for name in funcs}
    for _ in range(repeat):
        for name, func in funcs.items():
            wall, cpu = time.perf_counter(), time.process_time()
            func()
            wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
            best[name] = (min(best[name][0], wall), min(best[name][1], cpu))
    return best


def main() -> None:
    """Run the benchmark and print its figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--image", choices=["raw", "jpeg"], default="jpeg")
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    topic = "/camera/color/image_raw" + ("/compressed" if args.image == "jpeg" else "")
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "bench.mcap"
        write_log(log, args.frames, args.width, args.height, args.image)
        out = Path(tmp) / "ds"

        def ingest() -> None:
            shutil.rmtree(out, ignore_errors=True)
            ingest_logs([log], out, IngestConfig())

        read_and_decode(log, topic)  # warm the page cache
        best = best_of(args.repeat, {"read": lambda: read_and_decode(log, topic), "ingest": ingest})
        size_mb = log.stat().st_size / 1e6
    n = args.frames
    print(f"log: {n} frames {args.width}x{args.height} {args.image}, {size_mb:.1f} MB")
    for name, label in (("read", "read + decode"), ("ingest", "ingest")):
        wall, cpu = best[name]
        print(f"{label:<14} {wall:6.2f} s wall ({n / wall:5.0f} frames/s), {cpu:6.2f} s CPU")
    ratio_wall = best["ingest"][0] / best["read"][0]
    ratio_cpu = best["ingest"][1] / best["read"][1]
    print(f"ingest / read + decode: {ratio_wall:.2f}x wall, {ratio_cpu:.2f}x CPU (aim: <= 1.5x)")


if __name__ == "__main__":
    main()
