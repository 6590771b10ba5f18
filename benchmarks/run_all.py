"""Run the speed and pipeline benchmarks one after another, as docs/benchmarks.md quotes them.

Each script runs in its own process (so one's threads and caches do not touch the next), one at a
time (they would slow each other), with the arguments of docs/benchmarks.md; its output is
printed and saved to `<out>/<name>.txt`. The accuracy benchmark is long and runs on its own
(`benchmarks/accuracy.py`).

    .venv/bin/python benchmarks/run_all.py --out /tmp/bench            # CPU
    .venv/bin/python benchmarks/run_all.py --out /tmp/bench --device cuda
    .venv/bin/python benchmarks/run_all.py --out /tmp/bench --only speed,ingest
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def commands(device: str) -> dict[str, list[str]]:
    """Return each benchmark's arguments (the ones docs/benchmarks.md quotes)."""
    gpu = device != "cpu"
    speed = ["speed.py", "--runs", "5", "--device", device] + (["--compile"] if gpu else [])
    loader = ["train_loader.py", "--steps", "15", "--warmup", "3", "--runs", "2"]
    if gpu:
        loader = ["train_loader.py", "--preset", "paper", "--steps", "60", "--device", device]
    return {
        "speed": speed,
        "ingest": ["ingest.py", "--frames", "150", "--image", "jpeg", "--repeat", "3"],
        "enhance": [
            "enhance.py",
            "--frames",
            "90",
            "--repeat",
            "3",
            "--no-accuracy",
            "--device",
            device,
        ],
        "train_loader": loader,
    }


def main() -> None:
    """Run the chosen benchmarks in turn and save their output."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="folder for the outputs")
    parser.add_argument("--device", default="cpu", help="cpu or cuda")
    parser.add_argument("--only", help="comma-separated subset of the benchmarks")
    args = parser.parse_args()
    chosen = commands(args.device)
    if args.only:
        names = args.only.split(",")
        unknown = [n for n in names if n not in chosen]
        if unknown:
            raise SystemExit(f"unknown benchmark {unknown[0]}; choose from {', '.join(chosen)}")
        chosen = {n: chosen[n] for n in names}
    args.out.mkdir(parents=True, exist_ok=True)
    failed = []
    for name, argv in chosen.items():
        line = " ".join([".venv/bin/python", f"benchmarks/{argv[0]}", *argv[1:]])
        print(f"== {name}: {line}", flush=True)
        start = time.monotonic()
        proc = subprocess.run(
            [sys.executable, str(HERE / argv[0]), *argv[1:]],
            capture_output=True,
            text=True,
            check=False,
        )
        text = f"$ {line}\n{proc.stdout}{proc.stderr if proc.returncode else ''}"
        (args.out / f"{name}.txt").write_text(text)
        print(proc.stdout, end="")
        seconds = time.monotonic() - start
        if proc.returncode:
            failed.append(name)
            print(proc.stderr, end="", file=sys.stderr)
        print(f"== {name}: exit {proc.returncode} after {seconds:.0f} s\n", flush=True)
    if failed:
        raise SystemExit(f"failed: {', '.join(failed)}")


if __name__ == "__main__":
    main()
