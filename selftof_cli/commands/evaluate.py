"""`selftof evaluate`: how good is the depth, against ground truth, and against the baselines."""

from __future__ import annotations

import math
from pathlib import Path

import click

from selftof.evaluation.methods import METHODS
from selftof_cli.options import (
    LogOptions,
    flip_average_option,
    lazy_progress,
    log_options,
    option_given,
    parse_floats,
)

HELP = """\
Score dense depth against ground truth: a trained model (--model) and the baselines that need
none (nearest and bilinear upsampling of the zones, the guided filter on inverse depth guided by
the RGB image), with the paper's metrics (abs_rel, sq_rel, rmse, rmse_log, log10, a1-a3: valid
ground truth 0.01-10 m, predictions clamped to it, per image, then the mean).

SOURCE is a dataset folder from `selftof ingest` (every frame with ground truth), or a log with
a depth topic (32FC1 metres or 16UC1 millimetres), ingested first into a temporary dataset by
the same code as `selftof ingest` (its topic and layout options apply; --size defaults to the
model's input size). Evaluation is at the dataset's resolution, on the zones' region.

A model without scale recovery (the monodepth2 preset) is median-scaled per image and marked so
(SA = No). --drop-rate re-evaluates with zones dropped by a seeded mask per frame, the same for
every method, and reports the kept (in-zone) and dropped (out-of-zone) pixels apart.

--protocol paper scores as the paper's own code does, on a dataset ingested from NYU Depth v2's
labelled .mat or from ZJU-L5 (docs/datasets.md): predictions resized to the ground truth's own
resolution (NYU: 608x448, after SelfToF's 16 px border; bilinear on disparity), NYU's Eigen
crop, the paper's depth range, the authors' fixed drop mask per frame, and in-zone (valid zones)
/ out-of-zone (every other zone) pixels at every drop rate. The default protocol scores at the
dataset's resolution; docs/evaluate.md tabulates the two.

Pose: when the dataset (or log) has ground-truth camera poses (a PoseStamped topic, e.g. the
simulator's /ground_truth/pose) and --model is a training run's checkpoint (it holds the
PoseNet; an exported DepthNet does not), the PoseNet's relative poses are scored too: rotation
error and translation direction error in degrees, mean and median over frame pairs.

Zone hold-out (no ground truth needed): a seeded share of each frame's valid zones
(--holdout-share) is hidden from every method, and its depth over each hidden zone (the mean of
the zone's dominant histogram peak, as the depth-consistency loss reads it) is compared with the
sensor's reading there: abs_rel and metres. A log or dataset without ground-truth depth gets
this table alone, and that is a success (exit 0).

Writes OUT_DIR (default SOURCE.eval): metrics.json, metrics.csv, pose.csv (with pose errors)
and figures/ (error maps of a few frames, abs_rel against depth). See docs/evaluate.md.

Example:

\b
  selftof evaluate ds/                                  # the three baselines
  selftof evaluate ds/ --model runs/a --split val
  selftof evaluate ds/ --model default                  # the bundled model
  selftof evaluate nyu_test/ --protocol paper --methods nearest,guided
  selftof evaluate demo.mcap --model runs/a/model.pt --drop-rate 0,0.2,0.4
  selftof evaluate robot.mcap --methods nearest,guided --gt-topic /depth -o eval/ --force
  selftof evaluate my_robot.mcap --model runs/ft       # no ground truth: the zone hold-out
"""


def _methods(text: str | None, has_model: bool) -> tuple[str, ...]:
    """Parse --methods; by default the model (when given) and every baseline."""
    from selftof.evaluation.methods import BASELINES, MODEL_METHOD

    if text is None:
        return ((MODEL_METHOD,) if has_model else ()) + BASELINES
    return tuple(m.strip() for m in text.split(",") if m.strip())


def _rates(text: str) -> tuple[float, ...]:
    """Parse --drop-rate: comma-separated fractions (EvaluateConfig checks their range)."""
    from selftof.errors import UsageError

    try:
        rates = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        rates = ()
    if not rates:
        raise UsageError(f"--drop-rate takes comma-separated fractions, got {text!r}")
    return rates


_SWEEP = tuple(range(1, 33))
"""How many values --guided-radius and --guided-eps take (a sweep of up to 32 each)."""


def _whole(value: float) -> int:
    from selftof.errors import UsageError

    if not math.isfinite(value) or value != int(value):
        raise UsageError(f"--guided-radius takes whole pixels or auto, got {value:g}")
    return int(value)


@click.command("evaluate", help=HELP)
@click.argument("source", type=click.Path(exists=True, path_type=Path))
@click.option(
    "--model",
    help="Checkpoint or run directory of the model to score (method `selftof`); `default` for "
    "the model bundled with selftof.",
)
@click.option(
    "--methods",
    help=f"Comma-separated: {', '.join(METHODS)} [default: the model if given, and all baselines].",
)
@click.option(
    "--drop-rate",
    "drop_rates",
    default="0",
    show_default=True,
    help="Zone drop rates to evaluate at, comma-separated (the paper: 0,0.2,0.4).",
)
@click.option(
    "--seed", type=click.IntRange(0), default=0, show_default=True, help="Seed of the drop masks."
)
@click.option(
    "--split",
    type=click.Choice(["all", "train", "val"]),
    default="all",
    show_default=True,
    help="Frames of a dataset to score (split by time, as ingest splits triplets).",
)
@click.option("--max-frames", type=click.IntRange(1), help="Score at most N frames, evenly spaced.")
@click.option(
    "--figure-frames",
    type=click.IntRange(0),
    default=3,
    show_default=True,
    help="Frames drawn as error maps (0: none).",
)
@click.option(
    "--guided-radius",
    default="auto",
    show_default=True,
    help="Guided-filter radius in px; auto: the paper's 10 px at 256 px, scaled to the "
    "evaluation size (5 px at 128). Several, comma-separated, sweep it.",
)
@click.option(
    "--guided-eps",
    default="1",
    show_default=True,
    help="Guided-filter eps, guide in [0, 1] as the published comparison filters. Several, "
    "comma-separated, sweep it (each radius x eps is then its own row).",
)
@click.option(
    "--min-depth",
    type=click.FloatRange(0.0, min_open=True),
    default=0.01,
    show_default=True,
    help="Ground truth range low (m).",
)
@click.option(
    "--max-depth",
    type=click.FloatRange(0.0, min_open=True),
    default=10.0,
    show_default=True,
    help="Ground truth range high (m).",
)
@click.option(
    "--protocol",
    type=click.Choice(["default", "paper"]),
    default="default",
    show_default=True,
    help="paper: score as the paper's code does (NYU Depth v2 / ZJU-L5 datasets only).",
)
@click.option(
    "--holdout-share",
    type=click.FloatRange(0.0, 1.0, min_open=True, max_open=True),
    default=0.25,
    show_default=True,
    help="Zone hold-out: share of each frame's valid zones hidden (seeded by --seed).",
)
@click.option(
    "--holdout-frames",
    type=click.IntRange(0),
    default=200,
    show_default=True,
    help="Zone hold-out: frames scored at most, evenly spaced (0: no hold-out).",
)
@click.option(
    "--batch-size", type=click.IntRange(1), default=8, show_default=True, help="Frames per forward."
)
@click.option("--device", default="auto", show_default=True, help="auto, cpu, cuda, cuda:1, ...")
@flip_average_option
@click.option("-o", "--output", type=click.Path(path_type=Path), help="Results folder.")
@click.option(
    "--force",
    is_flag=True,
    help="Replace OUT_DIR if it is a results folder selftof evaluate wrote (never another).",
)
@log_options(pose=True, log_only=True)
@click.option(
    "--size",
    help="Log only: evaluation size N or WxH, width first [default: the model's, or 256].",
)
def command(
    source: Path,
    model: str | None,
    methods: str | None,
    drop_rates: str,
    seed: int,
    split: str,
    max_frames: int | None,
    figure_frames: int,
    guided_radius: str,
    guided_eps: str,
    min_depth: float,
    max_depth: float,
    protocol: str,
    holdout_share: float,
    holdout_frames: int,
    batch_size: int,
    device: str,
    flip_average: bool | None,
    output: Path | None,
    force: bool,
    reading: LogOptions,
    size: str | None,
) -> None:
    from selftof.config import parse_size
    from selftof.data.store import MANIFEST
    from selftof.errors import UsageError
    from selftof.evaluation.baselines import BaselineConfig
    from selftof.evaluation.holdout import HoldoutConfig
    from selftof.evaluation.metrics import EvalProtocol
    from selftof.inference.evaluate import EvaluateConfig
    from selftof.inference.evaluate_run import run_evaluation

    if not 0.0 < min_depth < max_depth:
        raise UsageError("need 0 < --min-depth < --max-depth")
    radii: list[int | None] = (
        [None]
        if guided_radius.strip() == "auto"
        else [_whole(v) for v in parse_floats(guided_radius, "--guided-radius", _SWEEP)]
    )
    eps_values = list(parse_floats(guided_eps, "--guided-eps", _SWEEP))
    if any(r is not None and r < 1 for r in radii) or not all(
        math.isfinite(e) and e > 0 for e in eps_values
    ):
        raise UsageError("--guided-radius must be auto or >= 1, --guided-eps > 0")
    sweep: tuple[tuple[int, float], ...] = ()
    if len(radii) * len(eps_values) > 1:
        if None in radii:
            raise UsageError("--guided-radius auto cannot be swept; give the radii in px")
        sweep = tuple((int(r), e) for r in radii for e in eps_values if r is not None)
    cfg = EvaluateConfig(
        methods=_methods(methods, model is not None),
        drop_rates=_rates(drop_rates),
        seed=seed,
        split=split,
        max_frames=max_frames,
        protocol=EvalProtocol(min_depth_m=min_depth, max_depth_m=max_depth),
        baselines=BaselineConfig(guided_radius_px=radii[0], guided_eps=eps_values[0]),
        guided_sweep=sweep,
        batch_size=batch_size,
        flip_average=flip_average,
        figure_frames=figure_frames,
        paper_protocol=protocol == "paper",
        holdout=HoldoutConfig(share=holdout_share, seed=seed),
        holdout_max_frames=holdout_frames,
    )
    if flip_average is not None and model is None:
        raise UsageError("--flip-average/--no-flip-average is for a model (--model)")
    is_dataset = source.is_dir() and (source / MANIFEST).is_file()
    given = sorted([*reading.given, *(["--size"] if option_given("size") else [])])
    if is_dataset and given:
        raise UsageError(f"{', '.join(given)}: only for a log; {source} is an ingested dataset")
    if protocol == "paper" and not is_dataset:
        raise UsageError(
            f"--protocol paper scores a dataset ingested from NYU Depth v2 or ZJU-L5 "
            f"(docs/datasets.md); {source} is a log"
        )
    ingest = None if is_dataset else reading.ingest_config(parse_size(size) if size else None)
    with (
        lazy_progress("ingesting", unit="msg") as ingest_progress,
        lazy_progress("evaluating", unit="frame") as progress,
    ):
        summary = run_evaluation(
            source,
            cfg,
            out_dir=output,
            model=model,
            device=device,
            ingest=ingest,
            size_from_model=size is None,
            force=force,
            progress=progress,
            ingest_progress=ingest_progress,
        )
    click.echo(summary.table)
    figures = sum(1 for f in summary.files if f.suffix == ".png")
    tables = ", ".join(f.name for f in summary.files if f.suffix != ".png")
    click.echo(f"wrote {summary.out_dir}: {tables}, {figures} figures")
