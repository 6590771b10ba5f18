"""Accuracy against the baselines: SelfToF, SelfToF* and Monodepth2 vs zone upsampling.

Simulates training sessions and separate held-out sessions (other seeds, so other rooms and
paths), ingests them at the training preset's resolution, trains the `selftof`, `selftof-star`
and `monodepth2` model presets for the same step budget, then scores them and the classic
baselines (nearest, bilinear, guided filter) on the held-out sessions at zone drop rates 0, 0.2
and 0.4, through `selftof evaluate`'s library call (`run_evaluation`, the same masks for every
method). Prints the table as markdown, writes it with everything else to `<work>/accuracy.json`
and computes the issue's three aims (ratios from the paper's tables):

- SelfToF abs_rel <= 0.85 x guided filter's, and <= 0.70 x nearest's (SR 0, all pixels);
- SelfToF*'s rise of abs_rel from SR 0 to SR 0.4 <= 0.6 x SelfToF's rise.

Every stage is cached in `--work` (logs/, datasets/, runs/, eval/): a rerun skips what exists,
so a budget can be raised without simulating again. A run folder records its budget in its
name, so runs of other budgets sit beside it.

    .venv/bin/python benchmarks/accuracy.py --work /tmp/acc --steps 120     # cpu preset, CPU
    .venv/bin/python benchmarks/accuracy.py --work /tmp/acc-gpu --preset paper --device cuda \\
        --steps 3000 --frames 900
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from _common import (
    evaluate_runs,
    find_metric,
    guided_radius_for,
    ingest_dataset,
    machine,
    simulate_log,
    train_cached,
    write_json,
)

PRESETS = ("selftof", "selftof-star", "monodepth2")
DROP_RATES = (0.0, 0.2, 0.4)
AIM_VS_GUIDED = 0.85
AIM_VS_NEAREST = 0.70
AIM_STAR_RISE = 0.6
"""The issue's aims, from the paper's tables (NYU: SelfToF 0.049 vs GF 0.058 vs NN 0.070
abs_rel; SelfToF* 0.049 -> 0.053 vs SelfToF 0.049 -> 0.060 from SR 0 to 0.4)."""
METRICS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "log10", "a1", "a2", "a3")


def train_run(
    work: Path, datasets: list[Path], args: argparse.Namespace, preset: str, drop_rate: float
) -> tuple[Path, dict[str, Any]]:
    """Train one model preset for the budget (or reuse a finished run); return its run folder
    and what the training cost."""
    from selftof.train.config import train_preset

    name = f"{preset}-{args.preset}-{args.steps}steps-sr{drop_rate:g}-seed{args.seed}"
    cfg = train_preset(
        args.preset,
        preset,
        max_steps=args.steps,
        epochs=10_000,  # the step budget ends the run, not the epochs
        drop_rate=drop_rate,
        device=args.device,
        seed=args.seed,
    )
    run_dir = work / "runs" / name
    info = train_cached(run_dir, datasets, cfg)
    return run_dir, {
        "preset": preset,
        "train_preset": args.preset,
        "steps": info["steps"],
        "drop_rate": drop_rate,
        "batch_size": cfg.batch_size,
        "input_size": [cfg.height, cfg.width],
        "precision": cfg.precision,
        "seconds": info["seconds"],
        "s_per_step": info["s_per_step"],
    }


def _find(rows: list[dict[str, Any]], method: str, rate: float) -> float:
    return find_metric(rows, method, rate)


def aims(rows: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Compute the issue's three aim ratios from the result rows (region `all`)."""
    selftof0 = _find(rows, "selftof", 0.0)
    vs_guided = selftof0 / _find(rows, "guided", 0.0)
    vs_nearest = selftof0 / _find(rows, "nearest", 0.0)
    low, high = DROP_RATES[0], DROP_RATES[-1]
    rise_star = _find(rows, "selftof-star", high) - _find(rows, "selftof-star", low)
    rise_selftof = _find(rows, "selftof", high) - _find(rows, "selftof", low)
    # A SelfToF that does not get worse leaves no loss for SelfToF* to cut: the ratio is then
    # undefined and the aim is met only if SelfToF* does not get worse either.
    rise_ratio = rise_star / rise_selftof if rise_selftof > 0 else None
    star_met = rise_star <= AIM_STAR_RISE * rise_selftof if rise_selftof > 0 else rise_star <= 0
    return {
        "selftof_vs_guided": {
            "ratio": vs_guided,
            "aim": AIM_VS_GUIDED,
            "met": vs_guided <= AIM_VS_GUIDED,
        },
        "selftof_vs_nearest": {
            "ratio": vs_nearest,
            "aim": AIM_VS_NEAREST,
            "met": vs_nearest <= AIM_VS_NEAREST,
        },
        "star_rise_vs_selftof_rise": {
            "ratio": rise_ratio,
            "aim": AIM_STAR_RISE,
            "met": bool(star_met),
            "rise_star": rise_star,
            "rise_selftof": rise_selftof,
        },
    }


def markdown(rows: list[dict[str, Any]], regions: tuple[str, ...]) -> str:
    """Return the rows of the given regions as a markdown table, method by method."""
    lines = [
        "| method | SA | SR | pixels | frames | " + " | ".join(METRICS) + " |",
        "| --- | --- | --- | --- | --- |" + " ---: |" * len(METRICS),
    ]
    order: list[str] = []
    for row in rows:
        if row["method"] not in order:
            order.append(row["method"])
    for method in order:
        for row in rows:
            if row["method"] != method or row["region"] not in regions:
                continue
            values = " | ".join("-" if row[m] is None else f"{row[m]:.3f}" for m in METRICS)
            lines.append(
                f"| {row['label']} | {'Yes' if row['scale_aware'] else 'No'} | "
                f"{row['drop_rate']:g} | {row['region'].replace('_', '-')} | {row['frames']} | "
                f"{values} |"
            )
    return "\n".join(lines)


def main() -> None:
    """Run every stage (or reuse it) and print the table and the aims."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, required=True, help="cache folder for every stage")
    parser.add_argument("--preset", default="cpu", choices=["cpu", "paper"], help="training")
    parser.add_argument("--steps", type=int, default=120, help="optimiser steps per model")
    parser.add_argument("--train-seeds", default="31,32,33", help="training sessions")
    parser.add_argument("--test-seeds", default="91,92", help="held-out sessions")
    parser.add_argument("--frames", type=int, default=300, help="frames per training session")
    parser.add_argument("--test-frames", type=int, default=150, help="frames per held-out one")
    parser.add_argument(
        "--star-drop-rate",
        type=float,
        default=0.2,
        help="training zone drop rate of SelfToF* (the paper's sparsity recipe: 0.2 or 0.4)",
    )
    parser.add_argument("--drop-rate", type=float, default=0.0, help="training drop rate, others")
    parser.add_argument("--guided-radius", type=int, help="px [default: 10 px scaled to input]")
    parser.add_argument(
        "--max-eval-frames", type=int, default=120, help="held-out frames scored, evenly spaced"
    )
    parser.add_argument("--seed", type=int, default=0, help="training and drop-mask seed")
    parser.add_argument("--device", default="auto", help="auto, cpu, cuda, ...")
    parser.add_argument("--threads", type=int, help="torch threads [default: torch's]")
    args = parser.parse_args()

    import torch

    from selftof.evaluation.baselines import BASELINES
    from selftof.train.config import train_preset

    if args.threads:
        torch.set_num_threads(args.threads)
    work: Path = args.work
    work.mkdir(parents=True, exist_ok=True)
    size = train_preset(args.preset).height
    train_seeds = [int(s) for s in args.train_seeds.split(",")]
    test_seeds = [int(s) for s in args.test_seeds.split(",")]
    if set(train_seeds) & set(test_seeds):
        raise SystemExit("the held-out seeds must differ from the training seeds")
    print(f"machine: {machine()}", flush=True)
    started = time.monotonic()

    train_sets = [
        ingest_dataset(
            [simulate_log(work, s, args.frames)], work / "datasets" / f"train-{s}-{size}", size
        )
        for s in train_seeds
    ]
    test_logs = [simulate_log(work, s, args.test_frames) for s in test_seeds]
    name = "-".join(str(s) for s in test_seeds)
    test_set = ingest_dataset(
        test_logs, work / "datasets" / f"test-{name}-{args.test_frames}-{size}", size
    )
    data_s = time.monotonic() - started

    runs: dict[str, Path] = {}
    training: dict[str, Any] = {}
    for preset in PRESETS:
        rate = args.star_drop_rate if preset == "selftof-star" else args.drop_rate
        runs[preset], training[preset] = train_run(work, train_sets, args, preset, rate)

    eval_dir = work / "eval" / f"{args.preset}-{args.steps}steps-seed{args.seed}"
    eval_dir.parent.mkdir(parents=True, exist_ok=True)
    eval_start = time.monotonic()
    rows, table, frames = evaluate_runs(
        test_set,
        runs,
        eval_dir,
        baselines=BASELINES,
        drop_rates=DROP_RATES,
        seed=args.seed,
        max_frames=args.max_eval_frames,
        guided_radius_px=args.guided_radius or guided_radius_for(size),
        device=args.device,
    )
    eval_s = time.monotonic() - eval_start
    result = aims(rows)

    print()
    print(table)
    print(
        f"\nheld-out seeds {test_seeds}: {frames} frames at {size}x{size}; "
        f"training seeds {train_seeds}, {args.frames} frames each\n"
    )
    print(markdown(rows, ("all",)))
    print()
    print(markdown([r for r in rows if r["drop_rate"] > 0], ("in_zone", "out_of_zone")))
    print()
    for key, aim in result.items():
        verdict = "met" if aim["met"] else "NOT met"
        ratio = "undefined" if aim["ratio"] is None else f"{aim['ratio']:.3f}"
        print(f"{key}: {ratio} (aim <= {aim['aim']}) {verdict}")
    for preset, info in training.items():
        print(
            f"{preset}: {info['steps']} steps (drop rate {info['drop_rate']:g}) in "
            f"{info['seconds']:.0f} s, {info['s_per_step']:.2f} s/step"
        )
    total_s = time.monotonic() - started
    print(f"data {data_s:.0f} s, evaluation {eval_s:.0f} s, this run {total_s:.0f} s in all")

    report = {
        "machine": machine(),
        "date": time.strftime("%Y-%m-%d"),
        "settings": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
        "input_size": size,
        "train_seeds": train_seeds,
        "test_seeds": test_seeds,
        "test_frames_scored": frames,
        "training": training,
        "results": rows,
        "aims": result,
        "seconds": {"data": data_s, "evaluation": eval_s, "total": total_s},
        "evaluation_folder": str(eval_dir),
    }
    out = work / "accuracy.json"
    write_json(out, report)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
