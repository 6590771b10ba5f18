"""`selftof evaluate`'s one library call: a dataset folder or a log in, a results folder out.

A log is first ingested into a temporary dataset with the given `IngestConfig` (the same code
as `selftof ingest`), so a log and its ingested dataset evaluate alike. The results folder:

- `metrics.json`: settings, provenance, every result row, the error-against-depth curves;
- `metrics.csv`: the result rows (method, drop rate, region, frames, the eight metrics);
- `figures/error_maps_<row>_sr<rate>.png`: a few frames, with RGB, ground truth, the zones, and
  each method's depth and error;
- `figures/error_vs_depth.png`: abs_rel per ground-truth depth bin, a line per method, a panel
  per drop rate;
- `pose.csv`, when the model has a PoseNet and the dataset ground-truth poses: the PoseNet's
  relative-pose errors per drop rate (`selftof.inference.evaluate_pose`), also under `pose` in
  `metrics.json`, which otherwise says there why no pose errors were computed.

The folder is written under a temporary name beside its destination and renamed into place when
complete (`selftof.io.outputs.staged_output`); an existing one is replaced only with `force`, and
only if it is an evaluation folder (`EVALUATION_OUTPUT`: a selftof `metrics.json` and nothing
but what this writes); an empty folder is used as it is. Nothing in `metrics.json` depends on
the time or machine, so the same inputs and settings give the same file byte for byte.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from selftof._version import __version__
from selftof.config import to_dict
from selftof.data.config import IngestConfig
from selftof.data.frames import GroundTruthFrames
from selftof.data.ingest import ingest_logs
from selftof.data.store import MANIFEST
from selftof.errors import DatasetError, InputError, UsageError
from selftof.evaluation.figures import Curve, MethodPanel, error_map_figure, error_vs_depth_figure
from selftof.evaluation.figures import write_png as _write_png
from selftof.evaluation.holdout import MIN_VALID_ZONES, HoldoutRow, format_holdout_table
from selftof.evaluation.methods import METHODS, MODEL_METHOD
from selftof.evaluation.pose import PoseRow, format_pose_table, pose_rows_to_csv
from selftof.evaluation.report import (
    REGION_TEXT,
    best_classic,
    format_best_classic,
    format_table,
    rate_text,
    rows_to_csv,
)
from selftof.inference.estimate import BaselineEstimator, DepthEstimator
from selftof.inference.evaluate import EvaluateConfig, Evaluation, evaluate_frames
from selftof.inference.evaluate_holdout import evaluate_holdout
from selftof.io.outputs import (
    OutputKind,
    atomic_write,
    atomic_write_json,
    check_output,
    folder_recogniser,
    json_format,
    staged_output,
)
from selftof.types import ProgressCallback

if TYPE_CHECKING:  # torch loads only when a model is evaluated
    from selftof.models.loading import LoadedModel

__all__ = [
    "EVALUATION_OUTPUT",
    "EVAL_FORMAT",
    "EvaluateSummary",
    "default_output",
    "run_evaluation",
]

EVAL_FORMAT = "selftof-evaluation"
EVAL_VERSION = 1
METRICS_JSON = "metrics.json"
METRICS_CSV = "metrics.csv"
POSE_CSV = "pose.csv"
POSE_PROTOCOL = (
    "PoseNet src_T_tgt of both sources of each triplet with three ground-truth poses against "
    "inv(world_T_src) @ world_T_tgt: rot_deg = angle of R_pred^T R_gt, tr_deg = angle between "
    "the translations (degrees; mean and median over pairs)"
)
FIGURES = "figures"


@dataclass(frozen=True)
class EvaluateSummary:
    """What `run_evaluation` wrote."""

    out_dir: Path
    table: str
    """The result table as text, laid out like the paper's."""
    evaluation: Evaluation | None
    """The scores against ground truth; None for a dataset or log without it."""
    files: tuple[Path, ...]
    """Paths of the files written, inside `out_dir`."""
    pose_rows: tuple[PoseRow, ...] = ()
    """The PoseNet's relative-pose errors per drop rate (none without a PoseNet or poses)."""
    pose_note: str | None = None
    """Why there are no pose rows, when a model was given but none could be computed."""
    holdout_rows: tuple[HoldoutRow, ...] = ()
    """Every method's zone hold-out score (`selftof.inference.evaluate_holdout`)."""


def default_output(source: str | os.PathLike[str]) -> Path:
    """Return the default results folder of an input: `<input>.eval` beside it."""
    path = Path(source)
    return path.with_name(path.name + ".eval")


def _is_evaluation(folder: Path) -> bool:
    """Return whether a folder's metrics.json says it is an evaluation folder."""
    return json_format(folder / METRICS_JSON) == EVAL_FORMAT


EVALUATION_OUTPUT = OutputKind(
    "an evaluation folder",
    "selftof evaluate",
    folder=True,
    recognise=folder_recogniser(
        _is_evaluation,
        (METRICS_JSON, METRICS_CSV, POSE_CSV, f"{FIGURES}/"),
        f"no {METRICS_JSON} of a selftof evaluation",
    ),
)
"""What `run_evaluation` writes, for `selftof.io.outputs`."""


def _check_methods(cfg: EvaluateConfig, model: str | os.PathLike[str] | None) -> None:
    unknown = [m for m in cfg.methods if m not in METHODS]
    if unknown:
        raise UsageError(f"unknown method {unknown[0]!r}; choose from {', '.join(METHODS)}")
    if MODEL_METHOD in cfg.methods and model is None:
        raise UsageError(f"method {MODEL_METHOD} needs a trained model: pass --model CKPT")
    if model is not None and MODEL_METHOD not in cfg.methods:
        raise UsageError(f"--model is given but --methods does not name {MODEL_METHOD}")


def _results_json(
    evaluation: Evaluation | None,
    cfg: EvaluateConfig,
    info: dict[str, Any],
    pose: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Return everything `metrics.json` holds (no time, no host: reproducible); without
    ground truth (`evaluation` None) no result rows and no curves."""
    head = {
        "format": EVAL_FORMAT,
        "version": EVAL_VERSION,
        "created_by": f"selftof {__version__}",
        **info,
    }
    if evaluation is None:
        return {**head, "frames": 0, "settings": to_dict(cfg), "results": [], "pose": pose}
    curves = []
    for rate in evaluation.drop_rates:
        for name, label, _ in evaluation.methods:
            curves.append(
                {
                    "method": name,
                    "label": label,
                    "drop_rate": rate,
                    **evaluation.depth_bins[(name, rate)].to_dict(),
                }
            )
    return {
        **head,
        "frames": evaluation.frames,
        "frames_without_zones": evaluation.frames_without_zones,
        "settings": to_dict(cfg),
        "results": [row.to_dict() for row in evaluation.rows],
        "error_vs_depth": {
            "bin_edges_m": [float(e) for e in evaluation.depth_edges_m],
            "region": "all",
            "curves": curves,
        },
        "pose": pose,
    }


def _figures(evaluation: Evaluation, cfg: EvaluateConfig, folder: Path, name: str) -> list[Path]:
    """Draw the error maps and the error-against-depth plot into `folder`."""
    folder.mkdir()
    written = []
    labels = {m: label for m, label, _ in evaluation.methods}
    for snap in evaluation.snapshots:
        panels = [MethodPanel(labels[m], snap.predictions[m], snap.abs_rel[m]) for m in labels]
        valid_before = int(snap.tof_valid.sum() + snap.dropped.sum())
        heading = (
            f"{name}, frame {snap.row} | SR {rate_text(snap.drop_rate)}: "
            f"{int(snap.dropped.sum())} of {valid_before} valid zones dropped (crossed)"
        )
        image = error_map_figure(
            snap.image_rgb,
            snap.gt_depth_m,
            snap.tof_depth_m,
            snap.tof_valid,
            snap.dropped,
            panels,
            heading,
            cfg.figures,
        )
        file = folder / f"error_maps_{snap.row:05d}_sr{rate_text(snap.drop_rate)}.png"
        written.append(_write_png(file, image))
    plot_panels = []
    for rate in evaluation.drop_rates:
        curves = [
            Curve(label, evaluation.depth_bins[(m, rate)].abs_rel())
            for m, label, _ in evaluation.methods
        ]
        pixels = evaluation.depth_bins[(evaluation.methods[0][0], rate)].pixels
        title = f"SR {rate_text(rate)}: {REGION_TEXT['all']} pixels, {evaluation.frames} frames"
        plot_panels.append((title, curves, pixels))
    plot = error_vs_depth_figure(evaluation.depth_edges_m, plot_panels, cfg.figures)
    written.append(_write_png(folder / "error_vs_depth.png", plot))
    return written


def _dataset_info(frames: GroundTruthFrames) -> dict[str, Any]:
    """Return what the results record of the dataset: size, grid and sources with hashes."""
    m = frames.manifest
    return {
        "created_by": m.get("created_by"),
        "frames": m.get("frames"),
        "gt_frames": m.get("gt_frames"),
        "image_size": {"height": frames.image_size[0], "width": frames.image_size[1]},
        "grid": {"rows": frames.grid[0], "cols": frames.grid[1]},
        "sources": [
            {"path": s.get("path"), "files": s.get("files"), "topics": s.get("topics")}
            for s in m.get("sources", [])
        ],
    }


def run_evaluation(
    source: str | os.PathLike[str],
    cfg: EvaluateConfig | None = None,
    *,
    out_dir: str | os.PathLike[str] | None = None,
    model: str | os.PathLike[str] | None = None,
    device: str = "auto",
    ingest: IngestConfig | None = None,
    size_from_model: bool = False,
    force: bool = False,
    progress: ProgressCallback | None = None,
    ingest_progress: ProgressCallback | None = None,
    methods: list[DepthEstimator] | None = None,
) -> EvaluateSummary:
    """Evaluate the methods of `cfg` on a dataset folder or a log and write the results folder.

    `source`: a dataset folder from `selftof ingest`, or a log (ingested with `ingest`, default
    `IngestConfig()`, into a temporary dataset; with `size_from_model` at the model's input
    size instead of the config's). `model`: a checkpoint or run directory, for the `selftof`
    method. `out_dir` defaults to `<source>.eval`. `methods`, for tests and tools, are extra
    ready-made methods scored after those `cfg` names.
    """
    cfg = cfg or EvaluateConfig()
    src = Path(source)
    if not src.exists():
        raise InputError(f"{src} does not exist")
    _check_methods(cfg, model)
    out = Path(out_dir) if out_dir is not None else default_output(src)
    boxes = ingest.layout.boxes_path if ingest is not None else None
    inputs = (src, model, boxes)
    check_output(out, EVALUATION_OUTPUT, inputs=inputs, force=force)
    is_dataset = src.is_dir() and (src / MANIFEST).is_file()
    info: dict[str, Any] = {"input": {"path": str(src), "kind": "dataset"}, "model": None}
    loaded = _load_model(model, device, info) if model is not None else None
    if loaded is not None:
        flip = loaded.config.flip_average if cfg.flip_average is None else cfg.flip_average
        info["model"]["flip_average"] = flip
    with staged_output(out, EVALUATION_OUTPUT, inputs=inputs, force=force) as tmp:
        tmp.mkdir()
        root = src
        if not is_dataset:
            ingest_cfg = ingest or IngestConfig()
            if size_from_model and loaded is not None:
                height, width = loaded.input_size
                layout = dataclasses.replace(ingest_cfg.layout, width=width, height=height)
                ingest_cfg = dataclasses.replace(ingest_cfg, layout=layout)
            root = tmp / "dataset"
            ingest_logs([src], root, ingest_cfg, ingest_progress)
            info["input"] = {"path": str(src), "kind": "log", "ingest": to_dict(ingest_cfg)}
        try:
            scene = GroundTruthFrames(root, cfg.split, require_gt=False)
            frames = GroundTruthFrames(root, cfg.split) if scene.has_gt else None
        except DatasetError as err:
            if is_dataset:
                raise
            raise InputError(f"{src}: {str(err).replace(str(root), 'the ingested log')}") from err
        if frames is None and not cfg.holdout_max_frames:
            raise InputError(
                f"{src} has no ground-truth depth and the zone hold-out is off "
                "(--holdout-frames 0): nothing to score"
            )
        info["dataset"] = _dataset_info(frames or scene)
        chosen: list[DepthEstimator] = []
        for name in cfg.methods:
            if name == MODEL_METHOD:
                assert loaded is not None
                chosen.append(_model_method(loaded, scene, cfg.flip_average))
            else:
                chosen.extend(cfg.baseline_methods(name))
        chosen.extend(methods or [])
        evaluation = _ground_truth_evaluation(src, frames, chosen, cfg, progress)
        holdout: list[HoldoutRow] = []
        if cfg.holdout_max_frames:
            holdout = evaluate_holdout(
                scene,
                chosen,
                cfg.holdout,
                batch_size=cfg.batch_size,
                max_frames=cfg.holdout_max_frames,
            )
            if evaluation is None and not any(row.metrics for row in holdout):
                raise InputError(
                    f"{src} has no ground-truth depth, and no frame has the {MIN_VALID_ZONES} "
                    "valid zones the zone hold-out needs: nothing to score"
                )
        pose_rows: list[PoseRow] = []
        pose_note: str | None = None
        if model is not None and loaded is not None:
            pose_rows, pose_note = _pose_rows(root, model, device, loaded, scene, cfg)
        pose_info = None
        if model is not None:
            pose_info = {
                "protocol": POSE_PROTOCOL,
                "note": pose_note,
                "results": [row.to_dict() for row in pose_rows],
            }
        if not is_dataset:
            shutil.rmtree(root)
        results = _results_json(evaluation, cfg, info, pose_info)
        results["zone_holdout"] = [row.to_dict() for row in holdout]
        if evaluation is not None:
            results["best_classic"] = [
                b.to_dict() for b in best_classic(evaluation.rows, _classic_keys(chosen))
            ]
        files = [atomic_write_json(tmp / METRICS_JSON, results, allow_nan=False)]
        if evaluation is not None:
            files.append(atomic_write(tmp / METRICS_CSV, rows_to_csv(evaluation.rows)))
        if pose_rows:
            files.append(atomic_write(tmp / POSE_CSV, pose_rows_to_csv(pose_rows)))
        if evaluation is not None:
            files += _figures(evaluation, cfg, tmp / FIGURES, src.name)
    tables = []
    if evaluation is not None and frames is not None:
        tables.append(_ground_truth_table(src, evaluation, frames, chosen, cfg))
    else:
        tables.append(
            f"{src}: no ground-truth depth; {len(scene)} frames (split {cfg.split}), scored "
            "against the ToF zones they did not see"
        )
    if holdout:
        tables.append(format_holdout_table(holdout, cfg.holdout))
    if pose_rows:
        pose_title = (
            f"relative pose ({pose_rows[0].pairs} frame pairs of {pose_rows[0].triplets} "
            "triplets with ground-truth poses): rot = angle of R_pred^T R_gt, tr = angle between "
            "translations, degrees"
        )
        tables.append(format_pose_table(pose_rows, pose_title))
    elif pose_note:
        tables.append(f"pose: {pose_note}")
    return EvaluateSummary(
        out_dir=out,
        table="\n\n".join(tables),
        evaluation=evaluation,
        files=tuple(out / f.relative_to(tmp) for f in files),
        pose_rows=tuple(pose_rows),
        pose_note=pose_note,
        holdout_rows=tuple(holdout),
    )


def _ground_truth_evaluation(
    src: Path,
    frames: GroundTruthFrames | None,
    methods: Sequence[DepthEstimator],
    cfg: EvaluateConfig,
    progress: ProgressCallback | None,
) -> Evaluation | None:
    """Score the methods against ground truth (None when the dataset has none)."""
    if frames is None:
        return None
    evaluation = evaluate_frames(frames, methods, cfg, progress)
    if evaluation.frames == 0:
        raise InputError(f"{src}: no frame with ground truth has a valid ToF zone")
    if not any(row.frames for row in evaluation.rows):
        lo, hi = cfg.protocol.min_depth_m, cfg.protocol.max_depth_m
        raise InputError(
            f"{src}: no pixel of the {evaluation.frames} frames has ground truth within "
            f"{lo:g}-{hi:g} m (--min-depth, --max-depth): nothing to score"
        )
    return evaluation


def _ground_truth_table(
    src: Path,
    evaluation: Evaluation,
    frames: GroundTruthFrames,
    methods: Sequence[DepthEstimator],
    cfg: EvaluateConfig,
) -> str:
    """Return the ground-truth result table with its title and the best-classic lines."""
    title = (
        f"{src}: {evaluation.frames} frames with ground truth (split {cfg.split}), "
        f"{frames.image_size[1]}x{frames.image_size[0]} px, {frames.grid[0]}x{frames.grid[1]} "
        "zones; metrics per image, then the mean"
    )
    if evaluation.frames_without_zones:
        title += f"; {evaluation.frames_without_zones} frames without a valid zone skipped"
    if cfg.paper_protocol:
        from selftof.inference.evaluate_paper import paper_title

        title += "\n" + paper_title(frames)
    table = format_table(evaluation.rows, title)
    best = best_classic(evaluation.rows, _classic_keys(methods))
    if best:
        labels = {name: label for name, label, _ in evaluation.methods}
        table += "\n\n" + format_best_classic(best, labels)
    return table


def _pose_rows(
    root: Path,
    model: str | os.PathLike[str],
    device: str,
    loaded: LoadedModel,
    frames: GroundTruthFrames,
    cfg: EvaluateConfig,
) -> tuple[list[PoseRow], str | None]:
    """Return the PoseNet's pose rows, or none and why (no PoseNet, no poses, no triplet)."""
    from selftof.device import resolve_device
    from selftof.inference.evaluate_pose import evaluate_poses
    from selftof.models.loading import init_pose_trained, load_pose_net

    if not frames.manifest.get("has_pose"):
        return [], "the dataset has no ground-truth poses (ingest a log with a pose topic)"
    pose = load_pose_net(model, resolve_device(device))
    if pose is None:
        return [], (
            f"{loaded.path.name} holds no PoseNet (a DepthNet-only export): no pose errors; "
            "give a training run's model.pt or run directory"
        )
    if not init_pose_trained(loaded.path):
        return [], (
            f"the PoseNet in {loaded.path.name} was never trained (a supervised run, or one that "
            "warped with recorded or aligned poses): no pose errors"
        )
    rows = evaluate_poses(
        root,
        pose,
        method=MODEL_METHOD,
        label=loaded.config.name,
        drop_rates=cfg.drop_rates,
        seed=cfg.seed,
        split=cfg.split,
        max_triplets=cfg.max_frames,
        batch_size=cfg.batch_size,
    )
    if not rows or rows[0].pairs == 0:
        return [], f"no triplet of split {cfg.split!r} has ground-truth poses for all three frames"
    return rows, None


def _classic_keys(methods: Sequence[DepthEstimator]) -> list[str]:
    """Return the result keys of the classic methods among `methods`."""
    return [m.name for m in methods if isinstance(m, BaselineEstimator)]


def _load_model(model: str | os.PathLike[str], device: str, info: dict[str, Any]) -> LoadedModel:
    """Load the model and record where it came from (torch is imported only here)."""
    from selftof.device import resolve_device
    from selftof.models.loading import load_depth_model

    loaded = load_depth_model(Path(model), resolve_device(device))
    info["model"] = {
        "path": str(loaded.path),
        "sha256": loaded.sha256,
        "step": loaded.step,
        "preset": loaded.config.name,
        "scale_recovery": loaded.config.scale_recovery,
        "input_size": {"height": loaded.input_size[0], "width": loaded.input_size[1]},
        "config": to_dict(loaded.config),
    }
    return loaded


def _model_method(
    loaded: LoadedModel, frames: GroundTruthFrames, flip_average: bool | None
) -> DepthEstimator:
    """Return the loaded model as a method for these frames (checks the zone grid)."""
    from selftof.inference.estimate import ModelEstimator

    return ModelEstimator(loaded, grid=frames.grid, flip_average=flip_average)
