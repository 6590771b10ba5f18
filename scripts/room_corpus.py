"""Simulate and ingest a corpus of many varied rooms for supervised pretraining, cheaply.

Rooms are rendered with the project's simulator (`selftof.sim`, the realistic default scene),
each from its own seed, at a small camera resolution by default (320x240: the 45 deg ToF region
is then 217 px wide, still more than the 128 or 192 px model input, so the crop is downsampled
as at 640x480), with every `--hires-every`-th room at 640x480 so the corpus mixes both. The camera
runs at `--camera-hz` (10 Hz by default) so a room's `--frames` frames span a longer path:
neighbouring frames at 30 Hz are nearly the same picture, and supervised training uses every
frame with ground truth. Drop rates cycle 0 / 0.1 / 0.2 by seed. Rooms are then ingested in
shards of `--shard-rooms` rooms (ds/shard-000, ...), so the first k shards are a k x shard-rooms
subset for scaling studies.

Resumable: a room's log and a shard's dataset are written atomically and skipped when present;
run the same command again to finish an interrupted corpus. Parallel: `--workers` processes render
rooms (one room each, one thread each). Timing per room goes to logs/timing.jsonl, and the
summary states the rendering cost per room at each resolution.

    .venv/bin/python scripts/room_corpus.py --work /tmp/corpus --rooms 384 --first-seed 1000
    .venv/bin/selftof train /tmp/corpus/ds/shard-* -o runs/pre --preset cpu \\
        --set objective=supervised ...
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing as mp
import os
import sys
import time
from pathlib import Path
from typing import Any

DROP_RATES = (0.0, 0.1, 0.2)
"""Simulated zone drop rate of a room, by seed modulo 3."""


@dataclasses.dataclass(frozen=True)
class RoomJob:
    seed: int
    width: int
    height: int
    frames: int
    camera_hz: float
    log: Path


def _room_jobs(args: argparse.Namespace) -> list[RoomJob]:
    jobs = []
    for i in range(args.rooms):
        seed = args.first_seed + i
        hires = args.hires_every > 0 and i % args.hires_every == args.hires_every - 1
        width, height = (640, 480) if hires else (args.width, args.height)
        log = args.work / "logs" / f"room-{seed}.mcap"
        jobs.append(RoomJob(seed, width, height, args.frames, args.camera_hz, log))
    return jobs


def _render(job: RoomJob) -> dict[str, Any]:
    """Render one room into its log (atomic); return its timing record."""
    import torch

    from selftof.sim import sim_preset, simulate_session

    torch.set_num_threads(1)
    base = sim_preset("default", seed=job.seed, frames=job.frames)
    focal = 525.0 * job.width / 640.0
    cfg = dataclasses.replace(
        base,
        camera=dataclasses.replace(
            base.camera,
            width=job.width,
            height=job.height,
            fx=focal,
            fy=focal,
            rate_hz=job.camera_hz,
        ),
        tof=dataclasses.replace(base.tof, drop_rate=DROP_RATES[job.seed % len(DROP_RATES)]),
    )
    start = time.monotonic()
    simulate_session(cfg, job.log, None, overwrite=False, workers=1)
    return {
        "seed": job.seed,
        "width": job.width,
        "height": job.height,
        "frames": job.frames,
        "render_s": round(time.monotonic() - start, 3),
    }


def _ingest_shards(args: argparse.Namespace, jobs: list[RoomJob]) -> list[Path]:
    from selftof.data.config import IngestConfig, LayoutConfig, TripletConfig
    from selftof.data.ingest import ingest_logs

    cfg = IngestConfig(
        layout=LayoutConfig(width=args.size, height=args.size),
        triplets=TripletConfig(stride=args.stride),
    )
    (args.work / "ds").mkdir(parents=True, exist_ok=True)
    shards = []
    for k in range(0, len(jobs), args.shard_rooms):
        part = jobs[k : k + args.shard_rooms]
        out = args.work / "ds" / f"shard-{k // args.shard_rooms:03d}"
        shards.append(out)
        if (out / "manifest.json").is_file():
            continue
        start = time.monotonic()
        summary = ingest_logs([j.log for j in part], out, cfg)
        print(
            f"ingested {out.name}: {len(part)} rooms, {summary.frames} frames, "
            f"{time.monotonic() - start:.1f} s",
            flush=True,
        )
    return shards


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--work", type=Path, required=True, help="Folder for logs/ and ds/.")
    parser.add_argument("--rooms", type=int, default=384)
    parser.add_argument("--first-seed", type=int, default=1000)
    parser.add_argument("--frames", type=int, default=48, help="Camera frames per room.")
    parser.add_argument("--camera-hz", type=float, default=10.0)
    parser.add_argument("--width", type=int, default=320)
    parser.add_argument("--height", type=int, default=240)
    parser.add_argument(
        "--hires-every", type=int, default=8, help="Every n-th room at 640x480 (0: none)."
    )
    parser.add_argument("--size", type=int, default=128, help="Model input size of the shards.")
    parser.add_argument(
        "--stride", type=int, default=5, help="Ingest: a triplet target every N frames."
    )
    parser.add_argument("--shard-rooms", type=int, default=24)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args(argv)
    if min(args.rooms, args.workers, args.shard_rooms, args.stride) < 1 or args.frames < 3:
        parser.error("--rooms, --workers, --shard-rooms, --stride >= 1 and --frames >= 3")
    (args.work / "logs").mkdir(parents=True, exist_ok=True)
    jobs = _room_jobs(args)
    todo = [j for j in jobs if not j.log.exists()]
    timing = args.work / "logs" / "timing.jsonl"
    print(f"{len(jobs)} rooms, {len(jobs) - len(todo)} already rendered", flush=True)
    start = time.monotonic()
    if todo:
        ctx = mp.get_context("spawn")
        # A fresh worker every 16 rooms bounds what any leak can hold.
        pool_ctx = ctx.Pool(min(args.workers, len(todo)), maxtasksperchild=16)
        with pool_ctx as pool, timing.open("a") as out:
            for done, record in enumerate(pool.imap_unordered(_render, todo), 1):
                out.write(json.dumps(record) + "\n")
                out.flush()
                if done % 10 == 0 or done == len(todo):
                    elapsed = time.monotonic() - start
                    print(f"rendered {done}/{len(todo)} rooms, {elapsed:.0f} s", flush=True)
    records = [json.loads(line) for line in timing.read_text().splitlines() if line.strip()]
    by_size: dict[str, list[float]] = {}
    for r in records:
        by_size.setdefault(f"{r['width']}x{r['height']}", []).append(r["render_s"])
    for size, secs in sorted(by_size.items()):
        per_frame = sum(secs) / len(secs) / records[0]["frames"]
        print(
            f"render cost at {size}: {sum(secs) / len(secs):.2f} s a room of "
            f"{records[0]['frames']} frames ({per_frame * 1e3:.0f} ms a frame, one core), "
            f"{len(secs)} rooms",
            flush=True,
        )
    shards = _ingest_shards(args, jobs)
    print("shards: " + " ".join(str(s) for s in shards), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
