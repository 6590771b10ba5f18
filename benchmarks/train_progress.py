"""Does a short `cpu`-preset run learn? Photometric loss and MMS-scaled abs_rel, before and after.

Simulates training sessions and a held-out session (other seeds, other rooms), ingests them at the
preset's resolution, and reports on the held-out triplets: the photometric loss and the
MMS-scaled depth metrics of the untrained network and of the network after `--steps` steps,
beside nearest and bilinear upsampling of the same zones.

    .venv/bin/python benchmarks/train_progress.py --steps 300   # 10-20 min on 2 cores
    .venv/bin/python benchmarks/train_progress.py --variant selftof-star --steps 300
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from _common import machine, simulated_dataset


def held_out_report(system: Any, dataset: Path, size: int) -> dict[str, float]:
    """Photometric loss and metrics of `system` on every triplet of a dataset (eval mode)."""
    from torch.utils.data import DataLoader

    from selftof.data.dataset import TripletDataset
    from selftof.evaluation.metrics import depth_metrics, mean_metrics
    from selftof.models.predict import metric_depth

    data = TripletDataset(dataset, split="all")
    loader = DataLoader(data, batch_size=8, shuffle=False)
    system.eval()
    photometric, rows = [], []
    with torch.no_grad():
        for batch in loader:
            losses = system(batch)
            photometric.append(float(losses["photometric"]) * batch["images"].shape[0])
            depth_m, _, _ = metric_depth(
                system.depth_net,
                batch["images"][:, 1],
                batch["tof_depth_m"][:, 1:2],
                batch["tof_valid"][:, 1:2],
            )
            for p, g in zip(depth_m.numpy(), batch["gt_depth_m"].numpy(), strict=True):
                rows.append(depth_metrics(p[0], g[0]))
    system.train()
    out = mean_metrics(rows)
    out["photometric"] = sum(photometric) / len(data)
    return out


def baseline_report(dataset: Path, method: str) -> dict[str, float]:
    """Metrics of a classic zone upsampling on the target frames of a dataset's triplets."""
    from selftof.data.dataset import TripletDataset
    from selftof.evaluation.baselines import upsample_zones
    from selftof.evaluation.metrics import depth_metrics, mean_metrics

    data = TripletDataset(dataset, split="all")
    rows = []
    for i in range(len(data)):
        sample = data[i]
        image = (sample["images"][1].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
        pred = upsample_zones(
            method, sample["tof_depth_m"][1].numpy(), sample["tof_valid"][1].numpy(), image
        )
        rows.append(depth_metrics(pred, sample["gt_depth_m"][0].numpy()))
    return mean_metrics(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variant", default="selftof")
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--train-seeds", default="21,22,23")
    parser.add_argument("--test-seed", type=int, default=90)
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--work", type=Path, help="Folder for data and runs (kept).")
    args = parser.parse_args()

    from selftof.train.config import train_preset
    from selftof.train.system import SelfToFSystem
    from selftof.train.trainer import train

    work = args.work or Path(tempfile.mkdtemp(prefix="selftof-progress-"))
    work.mkdir(parents=True, exist_ok=True)
    cfg = train_preset("cpu", args.variant)
    cfg = dataclasses.replace(cfg, max_steps=args.steps, epochs=10_000)
    seeds = [int(s) for s in args.train_seeds.split(",")]
    train_sets = [simulated_dataset(work, s, args.frames, cfg.height) for s in seeds]
    test_set = simulated_dataset(work, args.test_seed, args.frames, cfg.height)
    print(f"machine: {machine()}")

    torch.manual_seed(cfg.seed)
    untrained = SelfToFSystem(cfg.model, cfg.loss)
    before = held_out_report(untrained, test_set, cfg.height)

    run_dir = work / f"run-{args.variant}-{args.steps}"
    start = time.monotonic()
    summary = train(train_sets, run_dir, cfg)
    seconds = time.monotonic() - start
    trained = SelfToFSystem(cfg.model, cfg.loss)
    from selftof.io.checkpoint import load_checkpoint

    trained.load_state_dict(load_checkpoint(summary.model_file)["model"])  # type: ignore[arg-type]
    after = held_out_report(trained, test_set, cfg.height)

    rows = [
        ("nearest upsampling", baseline_report(test_set, "nearest")),
        ("bilinear upsampling", baseline_report(test_set, "bilinear")),
        (f"{args.variant}, untrained", before),
        (f"{args.variant}, {summary.steps} steps", after),
    ]
    print(
        f"trained {summary.steps} steps in {seconds:.0f} s on seeds {seeds}; "
        f"held-out seed {args.test_seed}"
    )
    print(f"{'method':32s} {'photometric':>11s} {'abs_rel':>8s} {'rmse':>7s} {'a1':>6s}")
    for name, r in rows:
        ph = f"{r['photometric']:.4f}" if "photometric" in r else "-"
        print(f"{name:32s} {ph:>11s} {r['abs_rel']:8.4f} {r['rmse']:7.3f} {r['a1']:6.3f}")


if __name__ == "__main__":
    main()
