"""Calibration of the simulator's difficulty against NYU: zone upsampling baselines per seed.

Simulates `--seeds` sessions of the default scene distribution (seeds from `--first-seed`, so
rooms and paths no training run of the benchmarks uses), ingests each at the default ingest size
(256 x 256, the paper's input, at which its guided filter of radius 10 px was run) and scores
nearest, bilinear and guided-filter upsampling of the zones through `selftof evaluate`'s library
call (`run_evaluation`, all frames, drop rate 0). Prints the per-seed abs_rel and the mean and
median over seeds, and whether the issue's bands hold (issue #11, from the paper's NYU table:
nearest 0.070, guided filter 0.058, 17 % better):

- nearest-upsampling abs_rel within 0.06-0.08;
- the guided filter better than nearest by 10-25 % (1 - guided / nearest).

On the mean over seeds (every session has as many frames, so it is the pooled figure); the
median is printed beside it, for the spread. `--set` changes any SimConfig field, as
`selftof simulate --set` does; `--scene simple` scores the old clean rooms.

    .venv/bin/python benchmarks/sim_calibration.py                    # 5 seeds x 150 frames
    .venv/bin/python benchmarks/sim_calibration.py --seeds 8 --scene simple
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import tempfile
import time
from pathlib import Path

METHODS = ("nearest", "bilinear", "guided")
NEAREST_BAND = (0.06, 0.08)
GAIN_BAND = (0.10, 0.25)
"""The issue's bands: nearest abs_rel, and the guided filter's gain over nearest."""
FIRST_SEED = 1000
"""Calibration seeds start here: rooms other benchmarks do not train on."""


def _score(log: Path, out: Path, size: int) -> dict[str, float]:
    """Evaluate the baselines on one log; return abs_rel per method."""
    from selftof.data.config import IngestConfig
    from selftof.inference.evaluate import EvaluateConfig
    from selftof.inference.evaluate_run import run_evaluation

    base = IngestConfig()
    ingest = dataclasses.replace(
        base, layout=dataclasses.replace(base.layout, width=size, height=size)
    )
    cfg = EvaluateConfig(methods=METHODS, figure_frames=0)
    summary = run_evaluation(log, cfg, out_dir=out, ingest=ingest, force=True)
    scores = {}
    for row in summary.evaluation.rows:
        if row.drop_rate == 0.0 and row.region == "all" and row.metrics is not None:
            scores[row.method] = float(row.metrics["abs_rel"])
    return scores


def _in(value: float, band: tuple[float, float]) -> bool:
    return band[0] <= value <= band[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=5, help="sessions (rooms) to simulate")
    parser.add_argument("--first-seed", type=int, default=FIRST_SEED)
    parser.add_argument("--frames", type=int, default=150, help="camera frames per session")
    parser.add_argument("--size", type=int, default=256, help="ingest size (square)")
    parser.add_argument("--scene", default="default", help="scene preset: default or simple")
    parser.add_argument("--workers", type=int, default=1, help="render processes")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="K=V")
    parser.add_argument("--json", type=Path, help="also write the figures here")
    args = parser.parse_args()

    from selftof.config import apply_overrides
    from selftof.sim.config import sim_preset
    from selftof.sim.session import simulate_session

    print(
        f"scene {args.scene}, {args.seeds} seeds from {args.first_seed}, {args.frames} frames, "
        f"ingest {args.size}x{args.size}"
        + (f", --set {' '.join(args.overrides)}" if args.overrides else "")
    )
    header = f"{'seed':>6} " + " ".join(f"{m:>9}" for m in METHODS) + f" {'gain':>7} {'s':>5}"
    print(header)
    results: list[dict[str, float]] = []
    with tempfile.TemporaryDirectory(prefix="sim-calibration-") as tmp:
        for k in range(args.seeds):
            seed = args.first_seed + k
            start = time.monotonic()
            cfg = apply_overrides(
                sim_preset(args.scene, seed=seed, frames=args.frames), args.overrides
            )
            log = Path(tmp) / f"s{seed}.mcap"
            simulate_session(cfg, log, workers=args.workers)
            scores = _score(log, Path(tmp) / f"s{seed}.eval", args.size)
            log.unlink()
            scores["gain"] = 1.0 - scores["guided"] / scores["nearest"]
            results.append(scores)
            cells = " ".join(f"{scores[m]:9.4f}" for m in METHODS)
            print(
                f"{seed:>6} {cells} {100 * scores['gain']:6.1f}% {time.monotonic() - start:5.0f}",
                flush=True,
            )
    summary: dict[str, dict[str, float]] = {}
    for name, fn in (("mean", statistics.fmean), ("median", statistics.median)):
        stats = {key: fn(r[key] for r in results) for key in METHODS}
        stats["gain"] = 1.0 - stats["guided"] / stats["nearest"]
        summary[name] = stats
        cells = " ".join(f"{stats[m]:9.4f}" for m in METHODS)
        print(f"{name:>6} {cells} {100 * stats['gain']:6.1f}%")
    mean = summary["mean"]
    near_ok = _in(mean["nearest"], NEAREST_BAND)
    gain_ok = _in(mean["gain"], GAIN_BAND)
    ok = near_ok and gain_ok
    low, high = NEAREST_BAND
    print(
        f"mean over seeds: nearest {mean['nearest']:.4f} in {low}-{high}: {near_ok}; "
        f"guided better by {100 * mean['gain']:.1f} % (10-25 %): {gain_ok}"
    )
    print(f"bands met: {ok}")
    if args.json:
        record = {"args": {k: str(v) for k, v in vars(args).items()}, "seeds": results}
        args.json.write_text(json.dumps({**record, "summary": summary, "met": ok}, indent=2))


if __name__ == "__main__":
    main()
