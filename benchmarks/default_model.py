"""The bundled default model: fp16 against fp32 weights, and fine-tuning it on a new room.

Two measurements of a model (`--model`, by default the bundled `default`):

1. Precision. The fp32 weights it was exported from (an fp32 `--model`, or the source an fp16
   export records in its provenance, when that file is still there) against the same weights
   exported in fp16: the MMS-scaled metric depth of both on every frame of a simulated session
   (`--room-seed`), and each one's abs_rel against the ground truth.
2. Fine-tuning. A new room (`--room-seed`, a session none of the model's training saw) is
   ingested at the preset's size and trained on self-supervised (`selftof train --init`, no
   ground truth) for `--steps` steps of the `cpu` preset; the room's photometric loss (the
   training loss's photometric term, mean of the first and of the last `--window` logged steps)
   and abs_rel (all of the room's frames, the ground truth never seen in training) before and
   after (for a recipe that holds the DepthNet first, `optim.freeze_depth_steps`, "before" is
   the end of the hold: the initial DepthNet with a PoseNet that has caught up). `--recipe
   NAME:KEY=VALUE,...` (repeatable) compares fine-tuning recipes. The PoseNet starts fresh, as
   `--init` starts it (`--pose-init scratch`);
   `--pose-init scratch,from-depth` adds a run whose PoseNet starts from the DepthNet's encoders
   instead (`selftof.models.loading.init_pose_from_depth`), to compare.

Without a bundled model, `--make-model STEPS` first trains a SelfToF* model on other sessions
(`--train-seeds`) for STEPS steps of the cpu preset and exports it in fp16, as the lead's real
default is made, so the mechanism can be measured before the real model ships. Every stage is
cached in `--work`.

    .venv/bin/python benchmarks/default_model.py --work /tmp/dm                 # the bundle
    .venv/bin/python benchmarks/default_model.py --work /tmp/dm --make-model 300 \\
        --steps 150 --pose-init scratch,from-depth
    .venv/bin/python benchmarks/default_model.py --work /tmp/dm --parts fine-tune --steps 300 \\
        --recipe plain: --recipe hold:optim.freeze_depth_steps=60,optim.depth_lr_scale=0.1
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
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

POSE_INITS = ("scratch", "from-depth")


def _config(args: argparse.Namespace, steps: int, variant: str, drop_rate: float) -> Any:
    from selftof.train.config import train_preset

    return train_preset(
        "cpu",
        variant,
        max_steps=steps,
        epochs=10_000,  # the step budget ends the run
        drop_rate=drop_rate,
        device=args.device,
        seed=args.seed,
        val_max_frames=16,
        log_every_steps=1,  # every step's photometric term, for the first and last windows
    )


def make_model(args: argparse.Namespace) -> Path:
    """Train a SelfToF* model on the training sessions and export it in fp16; return the file."""
    from selftof.models.export import export_depth_model

    size = _config(args, 1, "selftof-star", 0.0).height
    datasets = [
        ingest_dataset(
            [simulate_log(args.work, s, args.frames)],
            args.work / "datasets" / f"train-{s}-{args.frames}-{size}",
            size,
        )
        for s in (int(v) for v in args.train_seeds.split(","))
    ]
    run = args.work / "runs" / f"made-{args.make_model}"
    train_cached(run, datasets, _config(args, args.make_model, "selftof-star", args.drop_rate))
    out = args.work / f"made-{args.make_model}-fp16.pt"
    if not out.exists():
        print(export_depth_model(run, out, "fp16").to_text(), flush=True)
    return out


def _fp32_source(model: Any) -> Path | None:
    """Return fp32 weights of the same model: the model itself, or its export's source."""
    if model.weights_precision == "fp32":
        return Path(model.path)
    source = model.provenance.get("source")
    return Path(source) if source and Path(source).is_file() else None


def _predict(model: Any, dataset: Path, max_frames: int | None) -> tuple[Any, Any]:
    """Return the MMS-scaled depth (N, H, W) of a model on a dataset's frames, and their GT."""
    import torch

    from selftof.data.frames import GroundTruthFrames
    from selftof.inference.estimate import ModelEstimator, estimate_batch

    frames = GroundTruthFrames(dataset, "all")
    rows = frames.rows
    if max_frames is not None and max_frames < len(rows):
        rows = rows[np.round(np.linspace(0, len(rows) - 1, max_frames)).astype(int)]
    method = ModelEstimator(model, grid=frames.grid)
    preds, gts = [], []
    with torch.no_grad():
        for batch in frames.batches(8, rows):
            preds.append(estimate_batch(method, batch))
            gts.append(batch.gt_depth_m)
    return np.concatenate(preds), np.concatenate(gts)


def precision(args: argparse.Namespace, model_name: str, dataset: Path) -> dict[str, Any]:
    """Compare fp16 and fp32 weights of the model on the room's frames."""
    from selftof.evaluation.metrics import depth_metrics, mean_metrics
    from selftof.models.export import export_depth_model
    from selftof.models.loading import load_depth_model

    model = load_depth_model(model_name)
    source = _fp32_source(model)
    if source is None:
        print("precision: no fp32 weights of this model at hand (its source is gone); skipped")
        return {}
    half_file = args.work / "precision-fp16.pt"
    export_depth_model(source, half_file, "fp16", force=True)
    full, half = load_depth_model(source), load_depth_model(half_file)
    depth32, gt = _predict(full, dataset, args.max_eval_frames)
    depth16, _ = _predict(half, dataset, args.max_eval_frames)
    both = np.isfinite(depth32) & np.isfinite(depth16) & (depth32 > 0)
    rel = np.abs(depth16[both] - depth32[both]) / depth32[both]
    scores = {
        name: mean_metrics([depth_metrics(p, g) for p, g in zip(d, gt, strict=True)])["abs_rel"]
        for name, d in (("fp32", depth32), ("fp16", depth16))
    }
    result = {
        "source": str(source),
        "frames": len(gt),
        "pixels": int(both.sum()),
        "median_rel_diff": float(np.median(rel)),
        "p99_rel_diff": float(np.quantile(rel, 0.99)),
        "max_rel_diff": float(rel.max()),
        "max_abs_diff_m": float(np.abs(depth16[both] - depth32[both]).max()),
        "abs_rel_fp32": scores["fp32"],
        "abs_rel_fp16": scores["fp16"],
        "bytes_fp16": half_file.stat().st_size,
    }
    print(
        f"precision ({result['frames']} frames, {result['pixels']} px): fp16 vs fp32 depth "
        f"median {result['median_rel_diff']:.2e}, p99 {result['p99_rel_diff']:.2e}, max "
        f"{result['max_rel_diff']:.2e} relative ({result['max_abs_diff_m'] * 1000:.2f} mm); "
        f"abs_rel fp32 {scores['fp32']:.5f} vs fp16 {scores['fp16']:.5f}",
        flush=True,
    )
    return result


def _pose_from_depth_init(model_name: str, out: Path) -> Path:
    """Write a training checkpoint: the model's DepthNet, and a PoseNet initialised from it."""
    from selftof.io.checkpoint import save_checkpoint
    from selftof.losses.config import LossConfig
    from selftof.models.loading import load_depth_model, load_init_weights
    from selftof.train.system import SelfToFSystem

    model = load_depth_model(model_name)
    system = SelfToFSystem(model.config, LossConfig())
    load_init_weights(system, model_name, pose_from_depth=True)
    return save_checkpoint(out, {"config": model.train_config, "model": system.state_dict()})


def _photometric(run: Path, window: int, held_steps: int) -> tuple[float, float]:
    """Return a run's mean photometric term before and after fine-tuning the DepthNet.

    Before: the first `window` logged steps; or, for a run that holds the DepthNet for its first
    `held_steps`, the last `window` steps of the hold: the initial DepthNet with a PoseNet that
    has caught up, which is the fair reference. After: the last `window` logged steps."""
    records = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    steps = [r for r in records if r["kind"] == "step"]
    values = [r["photometric"] for r in steps]
    held = [r["photometric"] for r in steps if r["step"] <= held_steps]
    before = held[-window:] if held else values[:window]
    return float(np.mean(before)), float(np.mean(values[-window:]))


def _recipes(texts: list[str]) -> dict[str, list[str]]:
    """Parse `--recipe NAME:KEY=VALUE,KEY=VALUE` options (none: one recipe, `plain`)."""
    recipes: dict[str, list[str]] = {}
    for text in texts or ["plain:"]:
        name, _, sets = text.partition(":")
        if not name:
            raise SystemExit(f"--recipe takes NAME:KEY=VALUE,..., got {text!r}")
        recipes[name] = [s for s in sets.split(",") if s]
    return recipes


def fine_tune(args: argparse.Namespace, model_name: str, dataset: Path) -> dict[str, Any]:
    """Fine-tune the model on the room for each PoseNet start; score before and after."""
    from selftof.models.loading import init_model_config

    model_cfg = init_model_config(model_name)
    runs: dict[str, Path] = {"before": Path(model_name)}
    training: dict[str, Any] = {}
    from selftof.config import apply_overrides

    held: dict[str, int] = {}
    for pose_init in args.pose_init.split(","):
        if pose_init not in POSE_INITS:
            raise SystemExit(f"--pose-init takes {', '.join(POSE_INITS)}, got {pose_init!r}")
        init: Path = Path(model_name)
        if pose_init == "from-depth":
            init = _pose_from_depth_init(model_name, args.work / "pose-from-depth-init.pt")
        for recipe, sets in _recipes(args.recipe).items():
            label = pose_init if recipe == "plain" else f"{pose_init}, {recipe}"
            tag = pose_init if recipe == "plain" else f"{pose_init}-{recipe}"
            run = args.work / "runs" / f"ft-{args.room_seed}-{tag}-{args.steps}"
            # The network is the model's, as `selftof train --init` makes it.
            cfg = _config(args, args.steps, model_cfg.name, args.drop_rate)
            cfg = apply_overrides(dataclasses.replace(cfg, model=model_cfg), sets)
            print(f"fine-tune {label}: {' '.join(sets) or 'the cpu preset as it is'}", flush=True)
            training[label] = train_cached(run, [dataset], cfg, init=init)
            runs[f"after ({label})"] = run
            held[f"after ({label})"] = cfg.optim.freeze_depth_steps
    size = _config(args, 1, model_cfg.name, 0.0).height
    (args.work / "eval").mkdir(exist_ok=True)
    rows, table, frames = evaluate_runs(
        dataset,
        runs,
        args.work / "eval" / f"ft-{args.room_seed}-{args.steps}",
        baselines=("bilinear", "guided"),
        drop_rates=(0.0,),
        seed=args.seed,
        max_frames=args.max_eval_frames,
        guided_radius_px=guided_radius_for(size),
        device=args.device,
    )
    print(table)
    result: dict[str, Any] = {"frames": frames, "training": training, "rows": rows}
    before = find_metric(rows, "before", 0.0)
    print(f"\n| model | abs_rel (room {args.room_seed}) | photometric before -> after |")
    print("| --- | ---: | ---: |")
    print(f"| before fine-tuning | {before:.4f} | - |")
    for name in held:
        first, last = _photometric(runs[name], args.window, held[name])
        result[name] = {
            "abs_rel": find_metric(rows, name, 0.0),
            "photometric_before": first,
            "photometric_after": last,
        }
        print(
            f"| {name}, {args.steps} steps | {result[name]['abs_rel']:.4f} | "
            f"{first:.4f} -> {last:.4f} |"
        )
    for baseline in ("bilinear", "guided"):
        print(f"| {baseline} | {find_metric(rows, baseline, 0.0):.4f} | - |")
    result["before"] = {"abs_rel": before}
    return result


def main() -> None:
    """Measure precision and fine-tuning of the model; print and save the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, required=True, help="cache folder for every stage")
    parser.add_argument("--model", default="default", help="model name [default: the bundle]")
    parser.add_argument("--make-model", type=int, help="train and export a model of N steps")
    parser.add_argument("--train-seeds", default="31,32,33", help="sessions of --make-model")
    parser.add_argument("--frames", type=int, default=300, help="frames per session")
    parser.add_argument("--room-seed", type=int, default=77, help="the new room's session")
    parser.add_argument("--steps", type=int, default=300, help="fine-tuning steps (cpu preset)")
    parser.add_argument("--drop-rate", type=float, default=0.2, help="training zone drop rate")
    parser.add_argument("--pose-init", default="scratch", help="scratch and/or from-depth")
    parser.add_argument(
        "--recipe",
        action="append",
        help="fine-tuning recipe NAME:KEY=VALUE,... (repeatable) [default: the cpu preset]",
    )
    parser.add_argument("--window", type=int, default=10, help="logged steps averaged per end")
    parser.add_argument("--max-eval-frames", type=int, default=120, help="frames scored")
    parser.add_argument("--seed", type=int, default=0, help="training and drop-mask seed")
    parser.add_argument("--parts", default="precision,fine-tune", help="what to measure")
    parser.add_argument("--device", default="auto", help="auto, cpu, cuda, ...")
    parser.add_argument("--threads", type=int, help="torch threads [default: torch's]")
    args = parser.parse_args()

    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    args.work.mkdir(parents=True, exist_ok=True)
    print(f"machine: {machine()}", flush=True)
    started = time.monotonic()
    model_name = str(make_model(args)) if args.make_model else args.model
    size = _config(args, 1, "selftof-star", 0.0).height
    room = ingest_dataset(
        [simulate_log(args.work, args.room_seed, args.frames)],
        args.work / "datasets" / f"room-{args.room_seed}-{args.frames}-{size}",
        size,
    )
    parts = args.parts.split(",")
    report = {
        "machine": machine(),
        "model": model_name,
        "precision": precision(args, model_name, room) if "precision" in parts else None,
        "fine_tune": fine_tune(args, model_name, room) if "fine-tune" in parts else None,
        "seconds": time.monotonic() - started,
    }
    out = args.work / f"default_model-{'-'.join(parts)}-{args.steps}steps.json"
    write_json(out, report)
    print(f"\nwrote {out} ({report['seconds']:.0f} s)")


if __name__ == "__main__":
    main()
