"""Read a log written by `selftof simulate` with plain rosbags and check it against itself.

Prints every topic with its message count and rate from the header stamps, then, for the ToF
frame nearest the middle of the session, its 8x8 zone distances next to the median ground-truth
depth of each zone's camera pixels (the camera frame nearest in time), using the zone geometry of
docs/simulator.md: the 45 x 45 degree field of view centred on the principal point.

    .venv/bin/python examples/read_simulated_log.py demo.mcap
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader

from selftof.io.msgdefs import typestore


def stamp_ns(msg: Any) -> int:
    """Return a message's header stamp in nanoseconds."""
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("log", type=Path, help="a .mcap, .bag or ROS 2 bag folder")
    args = parser.parse_args()

    messages: dict[str, list[Any]] = {}
    with AnyReader([args.log], default_typestore=typestore()) as reader:
        for conn, _, raw in reader.messages():
            messages.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))

    for topic, msgs in sorted(messages.items()):
        stamps = [stamp_ns(m) for m in msgs if hasattr(m, "header")]
        rate = f"{1e9 / np.median(np.diff(stamps)):6.2f} Hz" if len(stamps) > 1 else "   once"
        print(f"{topic:40s} {len(msgs):5d} messages {rate}")

    zones_msgs = messages.get("/tof/zones")
    if not zones_msgs:
        print("no /tof/zones topic (written with --tof-format image?); nothing to compare")
        return
    zones = zones_msgs[len(zones_msgs) // 2]
    depths = messages["/ground_truth/depth"]
    nearest = min(depths, key=lambda m: abs(stamp_ns(m) - stamp_ns(zones)))
    info = messages["/camera/color/camera_info"][0]
    fx, fy, cx, cy = info.k[0], info.k[4], info.k[2], info.k[5]
    depth = np.frombuffer(np.asarray(nearest.data).tobytes(), "<f4").reshape(
        nearest.height, nearest.width
    )
    rows, cols = zones.rows, zones.cols
    half_x = fx * math.tan(math.radians(zones.fov_x_deg) / 2)
    half_y = fy * math.tan(math.radians(zones.fov_y_deg) / 2)
    xs = cx - half_x + 2 * half_x * np.arange(cols + 1) / cols
    ys = cy - half_y + 2 * half_y * np.arange(rows + 1) / rows
    u, v = np.arange(depth.shape[1]), np.arange(depth.shape[0])
    distance = zones.distance_mm.reshape(rows, cols) / 1000.0
    status = zones.target_status.reshape(rows, cols)
    dt_ms = (stamp_ns(nearest) - stamp_ns(zones)) / 1e6
    print(f"\nToF frame vs the camera frame {dt_ms:+.1f} ms away: zone distance / GT median (m)")
    for r in range(rows):
        cells = []
        for c in range(cols):
            patch = depth[np.ix_((v >= ys[r]) & (v < ys[r + 1]), (u >= xs[c]) & (u < xs[c + 1]))]
            gt = np.median(patch[patch < 4.0]) if np.any(patch < 4.0) else float("nan")
            ok = status[r, c] in (5, 9)
            cells.append(f"{distance[r, c]:4.2f}/{gt:4.2f}" if ok else f"  --/{gt:4.2f}")
        print("  ".join(cells))


if __name__ == "__main__":
    main()
