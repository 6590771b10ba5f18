"""The accuracy levers of issue #12: residual head and simulated-ground-truth pretraining.

Two parts, both cached in `--work` (a rerun skips every stage that exists):

`--part trials` (the recipe search): short self-supervised runs of the residual-head model from
scratch (or fine-tuning `--trial-init RUN`), one setting changed at a time against a base recipe
(frame gap, auto-masking with min-reprojection, learning rate, warm-up, resolution, batch, the
depth-consistency weight, and for fine-tuning: holding the DepthNet for the first steps while the
PoseNet catches up, a lower DepthNet learning rate), each scored on a validation
session that is neither trained on nor held out for the comparison. Trials that change the
resolution or the batch get their step budget scaled so every trial costs about the same
compute (pixels x samples).

`--part compare` (the comparison): on held-out sessions at zone drop rates 0 and 0.4 —
bilinear, guided filter, the paper's absolute head and the residual head from scratch, and both
heads after supervised pretraining on simulated ground truth (other sessions) followed by
self-supervised fine-tuning (`--init`) on the training sessions, as a user adapts a model to
logs without ground truth. Every model gets the same number of optimiser steps in all: the
pretrained ones spend half on each stage. Both stages are reported.

    .venv/bin/python benchmarks/levers.py --work /tmp/levers --part trials --trial-steps 100
    .venv/bin/python benchmarks/levers.py --work /tmp/levers --part compare --steps 400 \\
        --set loss.auto_mask=true

`--set key=value` (repeatable) changes the recipe of every compared run (the trials' winners);
`--finetune-set key=value` that of the self-supervised fine-tuning stage alone (e.g. hold the
DepthNet while the fresh PoseNet catches up: `optim.freeze_depth_steps=20`); `--offset-s` the
frame gap.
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

BASE_SIZE = 128
BASE_BATCH = 8
BASE_OFFSET_S = 1.0 / 3.0
HEAD_RESIDUAL = ["model.head=residual"]
SUPERVISED = ["objective=supervised"]
TRIALS: dict[str, dict[str, Any]] = {
    # name: {"set": overrides, "offset_s": frame gap, "size": px, "batch": samples}
    "base": {},
    "gap-1/6s": {"offset_s": 1.0 / 6.0},
    "gap-2/3s": {"offset_s": 2.0 / 3.0},
    "automask-minrep": {"set": ["loss.auto_mask=true", "loss.min_reprojection=true"]},
    "lr-3e-4": {"set": ["optim.lr=3e-4", "optim.lr_final=3e-5"]},
    "lr-3e-4-warmup": {"set": ["optim.lr=3e-4", "optim.lr_final=3e-5", "optim.warmup_steps=20"]},
    "lr-3e-5": {"set": ["optim.lr=3e-5", "optim.lr_final=3e-6"]},
    "lr-1e-5": {"set": ["optim.lr=1e-5", "optim.lr_final=1e-6"]},
    "dc-0.1": {"set": ["loss.depth_consistency_weight=0.1"]},
    "dc-1": {"set": ["loss.depth_consistency_weight=1.0"]},
    "hold-20": {"set": ["optim.freeze_depth_steps=20"]},
    "depth-lr-0.1": {"set": ["optim.depth_lr_scale=0.1"]},
    "hold-20-depth-lr-0.1": {"set": ["optim.freeze_depth_steps=20", "optim.depth_lr_scale=0.1"]},
    "res-96": {"size": 96},
    "res-160": {"size": 160},
    "batch-4": {"batch": 4},
    "batch-16": {"batch": 16},
}
TRIAL_RATES = (0.0, 0.4)
COMPARE_RATES = (0.0, 0.4)


def _seeds(text: str) -> list[int]:
    return [int(s) for s in text.split(",") if s]


def _config(args: argparse.Namespace, sets: list[str], steps: int, size: int, batch: int) -> Any:
    from selftof.config import apply_overrides
    from selftof.train.config import train_preset

    cfg = train_preset(
        "cpu",
        args.variant,
        max_steps=steps,
        epochs=10_000,  # the step budget ends the run
        drop_rate=args.drop_rate,
        device=args.device,
        seed=args.seed,
        height=size,
        width=size,
        batch_size=batch,
        val_max_frames=16,
    )
    return apply_overrides(cfg, sets)


def _datasets(
    args: argparse.Namespace, seeds: list[int], frames: int, size: int, offset_s: float, tag: str
) -> list[Path]:
    gap = f"-gap{offset_s:.3f}" if abs(offset_s - BASE_OFFSET_S) > 1e-9 else ""
    return [
        ingest_dataset(
            [simulate_log(args.work, s, frames)],
            args.work / "datasets" / f"{tag}-{s}-{frames}-{size}{gap}",
            size,
            offset_s=offset_s,
        )
        for s in seeds
    ]


def _eval_set(args: argparse.Namespace, seeds: list[int], frames: int, size: int) -> Path:
    logs = [simulate_log(args.work, s, frames) for s in seeds]
    name = "-".join(str(s) for s in seeds)
    return ingest_dataset(logs, args.work / "datasets" / f"eval-{name}-{frames}-{size}", size)


def run_trials(args: argparse.Namespace) -> dict[str, Any]:
    """Train and score every recipe trial; return the report."""
    val_sets = {
        size: _eval_set(args, _seeds(args.val_seeds), args.test_frames, size)
        for size in sorted({t.get("size", BASE_SIZE) for t in TRIALS.values()})
    }
    results: dict[str, Any] = {}
    for name, trial in TRIALS.items():
        if args.only and name not in args.only:
            continue
        size = int(trial.get("size", BASE_SIZE))
        batch = int(trial.get("batch", BASE_BATCH))
        offset_s = float(trial.get("offset_s", BASE_OFFSET_S))
        # Equal compute: scale the steps by the work per step relative to the base.
        steps = max(1, round(args.trial_steps * BASE_SIZE**2 * BASE_BATCH / (size**2 * batch)))
        sets = HEAD_RESIDUAL + list(trial.get("set", [])) + args.set
        train_sets = _datasets(args, _seeds(args.train_seeds), args.frames, size, offset_s, "train")
        cfg = _config(args, sets, steps, size, batch)
        start = "" if args.trial_init is None else f"-from-{args.trial_init.name}"
        run_dir = args.work / "trials" / f"{name.replace('/', '_')}-{args.trial_steps}{start}"
        info = train_cached(run_dir, train_sets, cfg, init=args.trial_init)
        rows, _, frames = evaluate_runs(
            val_sets[size],
            {name: run_dir},
            run_dir / "eval",
            baselines=("bilinear",),
            drop_rates=TRIAL_RATES,
            seed=args.seed,
            max_frames=args.max_eval_frames,
            guided_radius_px=guided_radius_for(size),
            device=args.device,
        )
        results[name] = {
            "command_sets": sets,
            "offset_s": offset_s,
            "size": size,
            "batch": batch,
            "steps": steps,
            "seconds": info["seconds"],
            "cpu_seconds": info.get("cpu_seconds"),
            "frames": frames,
            "abs_rel": {f"{r:g}": find_metric(rows, name, r) for r in TRIAL_RATES},
            "bilinear_abs_rel": {f"{r:g}": find_metric(rows, "bilinear", r) for r in TRIAL_RATES},
        }
    print("\n| trial | size | batch | steps | s | abs_rel SR0 | abs_rel SR0.4 | bilinear SR0 |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for name, r in results.items():
        print(
            f"| {name} | {r['size']} | {r['batch']} | {r['steps']} | {r['seconds']:.0f} | "
            f"{r['abs_rel']['0']:.4f} | {r['abs_rel']['0.4']:.4f} | "
            f"{r['bilinear_abs_rel']['0']:.4f} |"
        )
    return results


HEAD_RESIDUAL_GUIDED = [*HEAD_RESIDUAL, "model.residual_base=guided"]
ROWS: dict[str, dict[str, Any]] = {
    # name: {"sets": the head's overrides, "key": run folder stem, "pretrain": bool}
    "paper head, scratch": {"sets": [], "key": "paper", "pretrain": False},
    "residual head, scratch": {"sets": HEAD_RESIDUAL, "key": "residual", "pretrain": False},
    "paper head, sim-GT pretrain + fine-tune": {"sets": [], "key": "paper", "pretrain": True},
    "residual head, sim-GT pretrain + fine-tune": {
        "sets": HEAD_RESIDUAL,
        "key": "residual",
        "pretrain": True,
    },
    "residual head (guided base), sim-GT pretrain + fine-tune": {
        "sets": HEAD_RESIDUAL_GUIDED,
        "key": "residual-guided",
        "pretrain": True,
    },
}


def run_compare(args: argparse.Namespace) -> dict[str, Any]:
    """Train every comparison row and score them with the baselines on the held-out set."""
    size = args.size
    train_sets = _datasets(
        args, _seeds(args.train_seeds), args.frames, size, args.offset_s, "train"
    )
    pre_sets = _datasets(args, _seeds(args.pretrain_seeds), args.frames, size, BASE_OFFSET_S, "pre")
    test_set = _eval_set(args, _seeds(args.test_seeds), args.test_frames, size)
    runs: dict[str, Path] = {}
    training: dict[str, Any] = {}
    half = max(1, args.steps // 2)
    for name, row in ROWS.items():
        if (args.only and name not in args.only) or name in args.skip:
            continue
        key = row["key"] + ("-pre" if row["pretrain"] else "")
        sets = list(row["sets"]) + args.set
        if row["pretrain"]:
            pre_dir = args.work / "runs" / f"{key}-stage1-{half}"
            cfg = _config(args, sets + SUPERVISED, half, size, args.batch)
            training[f"{name} (stage 1: supervised)"] = train_cached(pre_dir, pre_sets, cfg)
            runs[f"{name} (stage 1: supervised pretrain only)"] = pre_dir
            ft_tag = "-ft" + "-".join(args.finetune_set) if args.finetune_set else ""
            ft_dir = args.work / "runs" / f"{key}-stage2-{half}{ft_tag.replace('/', '_')}"
            cfg = _config(args, sets + args.finetune_set, half, size, args.batch)
            training[name] = train_cached(ft_dir, train_sets, cfg, init=pre_dir)
            runs[name] = ft_dir
        else:
            run_dir = args.work / "runs" / f"{key}-{args.steps}"
            cfg = _config(args, sets, args.steps, size, args.batch)
            training[name] = train_cached(run_dir, train_sets, cfg)
            runs[name] = run_dir
    rows, table, frames = evaluate_runs(
        test_set,
        runs,
        args.work / "eval" / f"compare-{args.steps}",
        baselines=("nearest", "bilinear", "guided"),
        drop_rates=COMPARE_RATES,
        seed=args.seed,
        max_frames=args.max_eval_frames,
        guided_radius_px=guided_radius_for(size),
        device=args.device,
    )
    print(table)
    metrics = ("abs_rel", "sq_rel", "rmse", "a1")
    header = " | ".join(f"{m} SR{r:g}" for r in COMPARE_RATES for m in metrics)
    print(f"\n| method | {header} |")
    print("| --- |" + " ---: |" * (len(metrics) * len(COMPARE_RATES)))
    for method in ["nearest", "bilinear", "guided", *runs]:
        cells = " | ".join(
            f"{find_metric(rows, method, r, m):.4f}" for r in COMPARE_RATES for m in metrics
        )
        print(f"| {method} | {cells} |")
    return {"frames": frames, "training": training, "results": rows}


def main() -> None:
    """Run the chosen part and write `<work>/levers-<part>.json`."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, required=True, help="cache folder for every stage")
    parser.add_argument("--part", choices=["trials", "compare"], required=True)
    parser.add_argument("--variant", default="selftof-star", help="model preset of every run")
    parser.add_argument("--steps", type=int, default=400, help="optimiser steps per compared model")
    parser.add_argument("--trial-steps", type=int, default=100, help="steps of a base trial")
    parser.add_argument(
        "--trial-init", type=Path, help="trials fine-tune from this run [default: from scratch]"
    )
    parser.add_argument("--size", type=int, default=BASE_SIZE, help="input px of compared runs")
    parser.add_argument("--batch", type=int, default=BASE_BATCH, help="batch of compared runs")
    parser.add_argument("--offset-s", type=float, default=BASE_OFFSET_S, help="frame gap, s")
    parser.add_argument("--drop-rate", type=float, default=0.2, help="training zone drop rate")
    parser.add_argument("--train-seeds", default="31,32,33", help="self-supervised sessions")
    parser.add_argument("--pretrain-seeds", default="41,42,43", help="supervised sessions")
    parser.add_argument("--val-seeds", default="81", help="sessions the trials are scored on")
    parser.add_argument("--test-seeds", default="91,92", help="held-out sessions")
    parser.add_argument("--frames", type=int, default=300, help="frames per training session")
    parser.add_argument("--test-frames", type=int, default=150, help="frames per scored session")
    parser.add_argument("--max-eval-frames", type=int, default=120, help="frames scored")
    parser.add_argument("--set", action="append", default=[], help="recipe override key=value")
    parser.add_argument(
        "--finetune-set",
        action="append",
        default=[],
        help="override of the fine-tuning stage only (e.g. optim.freeze_depth_steps=20)",
    )
    parser.add_argument("--only", action="append", help="run only these trials / rows")
    parser.add_argument("--skip", action="append", default=[], help="leave out these rows")
    parser.add_argument("--seed", type=int, default=0, help="training and drop-mask seed")
    parser.add_argument("--device", default="auto", help="auto, cpu, cuda, ...")
    args = parser.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    print(f"machine: {machine()}", flush=True)
    started = time.monotonic()
    result = run_trials(args) if args.part == "trials" else run_compare(args)
    report = {
        "machine": machine(),
        "date": time.strftime("%Y-%m-%d"),
        "settings": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
        "seconds": time.monotonic() - started,
        **({"trials": result} if args.part == "trials" else result),
    }
    out = args.work / f"levers-{args.part}.json"
    write_json(out, report)
    print(f"this run {report['seconds']:.0f} s; wrote {out}")


if __name__ == "__main__":
    main()
