"""Is data loading ever the bottleneck of training? Steps/s with the real loader vs in memory.

Trains the same config twice per run for the same number of steps: once reading the ingested
dataset from disk through the real DataLoader (memory-mapped arrays, workers as configured), once
from samples already materialised in memory (no workers). Reports the median steps/s of each over
`--runs` runs (after `--warmup` steps) and their ratio; the aim is >= 0.9.

    .venv/bin/python benchmarks/train_loader.py                  # cpu preset, 40 steps, 3 runs
    .venv/bin/python benchmarks/train_loader.py --preset paper --steps 60 --device cuda
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import tempfile
from pathlib import Path
from typing import Any

from _common import machine, median, simulated_dataset
from torch.utils.data import Dataset


class InMemory(Dataset[dict[str, Any]]):
    """Every sample of a dataset, materialised once."""

    def __init__(self, base: Dataset[dict[str, Any]]) -> None:
        self.samples = [base[i] for i in range(len(base))]  # type: ignore[arg-type]

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, index: int) -> dict[str, Any]:
        return self.samples[index]


def steps_per_s(run_dir: Path, warmup: int) -> float:
    """Read the steady step rate from a run's metrics.jsonl: 1 / the median time between
    consecutive steps of the same epoch, after the warm-up.

    Intervals that cross an epoch end are left out: they hold the validation pass and the start
    of a new loader, once per epoch, which a real dataset (tens of thousands of triplets) spreads
    over thousands of steps but the benchmark's small one over a handful.
    """
    records = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    steps = [r for r in records if r["kind"] == "step" and r["step"] >= warmup]
    gaps = [
        b["time"] - a["time"]
        for a, b in itertools.pairwise(steps)
        if a["epoch"] == b["epoch"] and b["step"] == a["step"] + 1
    ]
    if not gaps:
        raise SystemExit("no two consecutive steps in one epoch: raise --steps")
    return 1.0 / median(gaps)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="cpu", choices=["cpu", "paper"])
    parser.add_argument("--variant", default="selftof")
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--device", default="auto")
    parser.add_argument("--work", type=Path, help="Folder for the simulated data (kept).")
    args = parser.parse_args()

    from selftof.data.dataset import TripletDataset
    from selftof.train.config import train_preset
    from selftof.train.trainer import train

    work = args.work or Path(tempfile.mkdtemp(prefix="selftof-bench-"))
    work.mkdir(parents=True, exist_ok=True)
    cfg = train_preset(args.preset, args.variant)
    cfg = dataclasses.replace(
        cfg, max_steps=args.steps, log_every_steps=1, save_every_steps=0, device=args.device
    )
    dataset = simulated_dataset(work, seed=11, frames=300, size=cfg.height)
    memory = InMemory(TripletDataset(dataset, split="train"))
    print(f"machine: {machine()}")
    print(
        f"config: {args.preset} preset, {args.variant}, {cfg.height}x{cfg.width}, batch "
        f"{cfg.batch_size}, {cfg.num_workers} workers, {len(memory)} training triplets"
    )
    real, mem = [], []
    for run in range(args.runs):
        out = work / f"run-{run}"
        train([dataset], out / "real", cfg)
        real.append(steps_per_s(out / "real", args.warmup))
        in_memory = dataclasses.replace(cfg, num_workers=0)
        train([memory], out / "memory", in_memory)
        mem.append(steps_per_s(out / "memory", args.warmup))
        print(f"run {run}: real loader {real[-1]:.3f} steps/s, in memory {mem[-1]:.3f} steps/s")
    ratio = median(real) / median(mem)
    print(
        f"median: real loader {median(real):.3f} steps/s, in memory {median(mem):.3f} steps/s, "
        f"ratio {ratio:.2f} (aim >= 0.9)"
    )


if __name__ == "__main__":
    main()
