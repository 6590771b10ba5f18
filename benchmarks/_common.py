"""Shared helpers of the benchmark scripts: a simulated, ingested dataset and timing."""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import statistics
from pathlib import Path
from typing import Any

# As the CLI does: OpenMP threads sleep while they wait instead of spinning, which on a shared or
# busy CPU made a training step about 5x slower (docs/benchmarks.md). Set before torch loads.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import torch


def study_parser(description: str) -> argparse.ArgumentParser:
    """The options of a tool that reads a `finetune_study.py` folder: --work, --model (the --init
    model the study used), --session (repeated) and --threads."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--work", type=Path, required=True, help="a finetune_study --work folder")
    parser.add_argument("--model", default="default", help="the --init model the study used")
    parser.add_argument("--session", type=Path, action="append", required=True)
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    return parser


def machine() -> str:
    """Describe the machine the figures come from."""
    threads = torch.get_num_threads()
    cpu = platform.processor() or platform.machine()
    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no GPU"
    return f"{cpu}, {threads} torch threads, torch {torch.__version__}, {gpu}"


def simulated_dataset(root: Path, seed: int, frames: int, size: int) -> Path:
    """Simulate one session (default camera) and ingest it at `size` x `size`; return the folder."""
    from selftof.data.config import IngestConfig
    from selftof.data.ingest import ingest_logs
    from selftof.sim.config import SimConfig
    from selftof.sim.session import simulate_session

    log = root / f"session-{seed}.mcap"
    if not log.exists():
        simulate_session(SimConfig(seed=seed, frames=frames), log)
    out = root / f"ds-{seed}-{size}"
    if not out.exists():
        base = IngestConfig()
        cfg = dataclasses.replace(
            base, layout=dataclasses.replace(base.layout, width=size, height=size)
        )
        ingest_logs([log], out, cfg)
    return out


def median(values: list[float]) -> float:
    """Return the median of a list of figures."""
    return statistics.median(values)


# --- Stages shared by the accuracy benchmarks (accuracy.py, levers.py): each cached in a work
# folder, so a rerun after an interruption or with a larger budget skips what exists.


def simulate_log(work: Path, seed: int, frames: int) -> Path:
    """Simulate one session (the simulator's default distribution) once; return the log."""
    from selftof.sim.config import SimConfig
    from selftof.sim.session import simulate_session

    log = work / "logs" / f"session-{seed}-{frames}.mcap"
    if not log.exists():
        log.parent.mkdir(parents=True, exist_ok=True)
        print(f"simulating seed {seed}, {frames} frames ...", flush=True)
        simulate_session(SimConfig(seed=seed, frames=frames), log)
    return log


def ingest_dataset(logs: list[Path], out: Path, size: int, offset_s: float | None = None) -> Path:
    """Ingest logs into one dataset at `size` x `size` once (ingest writes it atomically);
    `offset_s` changes the triplets' source offset (the frame gap)."""
    from selftof.data.config import IngestConfig
    from selftof.data.ingest import ingest_logs

    if not out.exists():
        out.parent.mkdir(parents=True, exist_ok=True)
        print(f"ingesting {len(logs)} log(s) into {out} ...", flush=True)
        base = IngestConfig()
        layout = dataclasses.replace(base.layout, width=size, height=size)
        cfg = dataclasses.replace(base, layout=layout)
        if offset_s is not None:
            cfg = dataclasses.replace(
                cfg, triplets=dataclasses.replace(cfg.triplets, offset_s=offset_s)
            )
        ingest_logs(logs, out, cfg)
    return out


class NamedMethod:
    """A model method under its own result key, so several models score side by side."""

    def __init__(self, name: str, inner: Any, label: str | None = None) -> None:
        self.name = name
        self.label: str = label or inner.label
        self.scale_aware: bool = inner.scale_aware
        self.inner = inner

    def estimate(self, frames: Any) -> Any:
        """Estimate with the wrapped method."""
        return self.inner.estimate(frames)


def train_cached(
    run_dir: Path, datasets: list[Path], cfg: object, init: Path | None = None
) -> dict[str, object]:
    """Train one config into `run_dir` (or reuse the finished run there); return what the
    training cost. A run folder left by an interrupted run is trained again from the start."""
    import json
    import shutil
    import time

    from selftof.config import to_dict
    from selftof.models.loading import MODEL_FILE
    from selftof.train.trainer import train

    info_file = run_dir / "bench.json"
    if (run_dir / MODEL_FILE).is_file() and info_file.is_file():
        print(f"reusing {run_dir}", flush=True)
        return dict(json.loads(info_file.read_text()))
    if run_dir.exists():
        shutil.rmtree(run_dir)
    print(f"training {run_dir.name} ...", flush=True)
    start = time.monotonic()
    cpu_start = time.process_time()
    summary = train(datasets, run_dir, cfg, init=init)  # type: ignore[arg-type]
    seconds = time.monotonic() - start
    if summary.model_file is None or summary.interrupted:
        raise SystemExit(f"training {run_dir.name} did not finish")
    info: dict[str, object] = {
        "config": to_dict(cfg),
        "init": None if init is None else str(init),
        "steps": summary.steps,
        "seconds": seconds,
        "cpu_seconds": time.process_time() - cpu_start,
        "s_per_step": seconds / max(summary.steps, 1),
        "last_val": summary.last_val,
    }
    info_file.write_text(json.dumps(info, indent=2) + "\n")
    print(f"  {summary.steps} steps in {seconds:.0f} s", flush=True)
    return info


def guided_radius_for(size: int) -> int:
    """Return the paper's 10 px guided-filter radius (for 256 px inputs) scaled to `size` px."""
    from selftof.geometry import PUBLISHED_GUIDED_RADIUS_PX, scaled_guided_radius

    return scaled_guided_radius(PUBLISHED_GUIDED_RADIUS_PX, size)


def evaluate_runs(
    dataset: Path,
    runs: dict[str, Path],
    out: Path,
    *,
    baselines: tuple[str, ...],
    drop_rates: tuple[float, ...],
    seed: int,
    max_frames: int | None,
    guided_radius_px: int,
    device: str = "auto",
) -> tuple[list[dict[str, object]], str, int]:
    """Score baselines and trained runs (name -> run folder) on one dataset with shared drop
    masks; return the result rows, the text table and the number of frames."""
    from selftof.data.frames import GroundTruthFrames
    from selftof.device import resolve_device
    from selftof.evaluation.baselines import BaselineConfig
    from selftof.inference.estimate import ModelEstimator
    from selftof.inference.evaluate import EvaluateConfig
    from selftof.inference.evaluate_run import run_evaluation
    from selftof.models.loading import load_depth_model

    grid = GroundTruthFrames(dataset, "all").grid
    dev = resolve_device(device)
    methods = [
        NamedMethod(name, ModelEstimator(load_depth_model(run, dev), grid=grid), label=name)
        for name, run in runs.items()
    ]
    radius = guided_radius_px
    cfg = EvaluateConfig(
        methods=baselines,
        drop_rates=drop_rates,
        seed=seed,
        max_frames=max_frames,
        baselines=dataclasses.replace(BaselineConfig(), guided_radius_px=radius),
        figure_frames=0,
    )
    print(f"evaluating {len(methods)} model(s) on {dataset} (guided radius {radius} px) ...")
    out.parent.mkdir(parents=True, exist_ok=True)
    summary = run_evaluation(dataset, cfg, out_dir=out, force=True, methods=methods)  # type: ignore[arg-type]
    rows = [row.to_dict() for row in summary.evaluation.rows]
    return rows, summary.table, summary.evaluation.frames


def find_metric(
    rows: list[dict[str, object]], method: str, rate: float, metric: str = "abs_rel"
) -> float:
    """Return one metric of one method at one drop rate, over all pixels."""
    for row in rows:
        if row["method"] == method and row["drop_rate"] == rate and row["region"] == "all":
            return float(row[metric])  # type: ignore[arg-type]
    raise KeyError((method, rate))


def write_json(path: Path, data: object) -> None:
    """Write JSON atomically."""
    import json

    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=str) + "\n")
    tmp.replace(path)
