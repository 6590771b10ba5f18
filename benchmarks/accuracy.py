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
import dataclasses
import json
import shutil
import time
from pathlib import Path
from typing import Any

from _common import machine

PRESETS = ("selftof", "selftof-star", "monodepth2")
DROP_RATES = (0.0, 0.2, 0.4)
PAPER_INPUT_PX = 256
"""The paper's input size, at which its guided filter (radius 10 px) was run."""
AIM_VS_GUIDED = 0.85
AIM_VS_NEAREST = 0.70
AIM_STAR_RISE = 0.6
"""The issue's aims, from the paper's tables (NYU: SelfToF 0.049 vs GF 0.058 vs NN 0.070
abs_rel; SelfToF* 0.049 -> 0.053 vs SelfToF 0.049 -> 0.060 from SR 0 to 0.4)."""
METRICS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "log10", "a1", "a2", "a3")


def simulate(work: Path, seed: int, frames: int) -> Path:
    """Simulate one session (default 640x480 camera, 8x8 ToF, ground truth) once."""
    from selftof.sim.config import SimConfig
    from selftof.sim.session import simulate_session

    log = work / "logs" / f"session-{seed}-{frames}.mcap"
    if not log.exists():
        log.parent.mkdir(parents=True, exist_ok=True)
        print(f"simulating seed {seed}, {frames} frames ...", flush=True)
        simulate_session(SimConfig(seed=seed, frames=frames), log)
    return log


def ingest(logs: list[Path], out: Path, size: int) -> Path:
    """Ingest logs into one dataset at `size` x `size` once (ingest writes it atomically)."""
    from selftof.data.config import IngestConfig
    from selftof.data.ingest import ingest_logs

    if not out.exists():
        out.parent.mkdir(parents=True, exist_ok=True)
        print(f"ingesting {len(logs)} log(s) into {out} ...", flush=True)
        base = IngestConfig()
        layout = dataclasses.replace(base.layout, width=size, height=size)
        ingest_logs(logs, out, dataclasses.replace(base, layout=layout))
    return out


def train_run(
    work: Path, datasets: list[Path], args: argparse.Namespace, preset: str, drop_rate: float
) -> tuple[Path, dict[str, Any]]:
    """Train one model preset for the budget (or reuse a finished run); return its run folder
    and what the training cost."""
    from selftof.models.loading import MODEL_FILE
    from selftof.train.config import train_preset
    from selftof.train.trainer import train

    name = f"{preset}-{args.preset}-{args.steps}steps-sr{drop_rate:g}-seed{args.seed}"
    run_dir = work / "runs" / name
    info_file = run_dir / "bench.json"
    if (run_dir / MODEL_FILE).is_file() and info_file.is_file():
        print(f"reusing {run_dir}", flush=True)
        return run_dir, dict(json.loads(info_file.read_text()))
    if run_dir.exists():  # an interrupted run of this budget: start it again
        shutil.rmtree(run_dir)
    cfg = train_preset(
        args.preset,
        preset,
        max_steps=args.steps,
        epochs=10_000,  # the step budget ends the run, not the epochs
        drop_rate=drop_rate,
        device=args.device,
        seed=args.seed,
    )
    print(f"training {name} ...", flush=True)
    start = time.monotonic()
    summary = train(datasets, run_dir, cfg)
    seconds = time.monotonic() - start
    if summary.model_file is None or summary.interrupted:
        raise SystemExit(f"training {name} did not finish")
    info = {
        "preset": preset,
        "train_preset": args.preset,
        "steps": summary.steps,
        "drop_rate": drop_rate,
        "batch_size": cfg.batch_size,
        "input_size": [cfg.height, cfg.width],
        "precision": cfg.precision,
        "seconds": seconds,
        "s_per_step": seconds / max(summary.steps, 1),
    }
    info_file.write_text(json.dumps(info, indent=2) + "\n")
    print(f"  {summary.steps} steps in {seconds:.0f} s", flush=True)
    return run_dir, info


class NamedMethod:
    """A model method under its own result key, so several models score side by side."""

    def __init__(self, name: str, inner: Any) -> None:
        self.name = name
        self.label = inner.label
        self.scale_aware = inner.scale_aware
        self.inner = inner

    def predict(self, batch: Any) -> Any:
        """Predict with the wrapped method."""
        return self.inner.predict(batch)


def evaluate(
    dataset: Path, runs: dict[str, Path], out: Path, args: argparse.Namespace, size: int
) -> tuple[list[dict[str, Any]], str, int]:
    """Score the baselines and every run on the held-out dataset; return the result rows, the
    text table and the frame count."""
    from selftof.data.frames import GroundTruthFrames
    from selftof.evaluation.baselines import BASELINES, BaselineConfig
    from selftof.inference.device import resolve_device
    from selftof.inference.evaluate import EvaluateConfig
    from selftof.inference.evaluate_model import ModelMethod
    from selftof.inference.evaluate_run import run_evaluation
    from selftof.models.loading import load_depth_model

    grid = GroundTruthFrames(dataset, "all").grid
    device = resolve_device(args.device)
    methods = [
        NamedMethod(name, ModelMethod(load_depth_model(run, device), grid))
        for name, run in runs.items()
    ]
    # The paper's 10 px radius is for 256 px inputs; keep the same share of a zone at `size`
    # (docs/evaluate.md: at small inputs the fixed radius blurs across zones).
    radius = args.guided_radius or max(
        1, round(BaselineConfig().guided_radius_px * size / PAPER_INPUT_PX)
    )
    cfg = EvaluateConfig(
        methods=BASELINES,
        drop_rates=DROP_RATES,
        seed=args.seed,
        max_frames=args.max_eval_frames,
        baselines=dataclasses.replace(BaselineConfig(), guided_radius_px=radius),
    )
    print(f"evaluating on {dataset} (guided radius {radius} px) ...", flush=True)
    summary = run_evaluation(dataset, cfg, out_dir=out, force=True, methods=methods)
    rows = [row.to_dict() for row in summary.evaluation.rows]
    return rows, summary.table, summary.evaluation.frames


def _find(rows: list[dict[str, Any]], method: str, rate: float, region: str = "all") -> float:
    for row in rows:
        if row["method"] == method and row["drop_rate"] == rate and row["region"] == region:
            return float(row["abs_rel"])
    raise KeyError((method, rate, region))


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
        ingest([simulate(work, s, args.frames)], work / "datasets" / f"train-{s}-{size}", size)
        for s in train_seeds
    ]
    test_logs = [simulate(work, s, args.test_frames) for s in test_seeds]
    name = "-".join(str(s) for s in test_seeds)
    test_set = ingest(test_logs, work / "datasets" / f"test-{name}-{args.test_frames}-{size}", size)
    data_s = time.monotonic() - started

    runs: dict[str, Path] = {}
    training: dict[str, Any] = {}
    for preset in PRESETS:
        rate = args.star_drop_rate if preset == "selftof-star" else args.drop_rate
        runs[preset], training[preset] = train_run(work, train_sets, args, preset, rate)

    eval_dir = work / "eval" / f"{args.preset}-{args.steps}steps-seed{args.seed}"
    eval_dir.parent.mkdir(parents=True, exist_ok=True)
    eval_start = time.monotonic()
    rows, table, frames = evaluate(test_set, runs, eval_dir, args, size)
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
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(report, indent=2) + "\n")
    tmp.replace(out)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
