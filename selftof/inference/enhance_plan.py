"""Planning the enhancement of a log: topics and layouts as ingest plans them, the estimator
(loaded, with where it works and its provenance), and the pairing settled as ingest settles it.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from selftof.config import to_dict
from selftof.data.config import IngestConfig
from selftof.data.layout import ZoneLayout
from selftof.data.plan import LogPlan, plan_log, try_decode_tof
from selftof.data.sync import LOG_TIME_WARNING, time_base
from selftof.errors import InputError, UsageError
from selftof.evaluation.methods import MODEL_METHOD
from selftof.inference.enhance_config import EnhanceConfig, parse_output_size
from selftof.inference.estimate import BaselineEstimator, DepthEstimator, ModelEstimator
from selftof.inference.pipeline import SyncPlan
from selftof.io.decode import message_stamp_ns
from selftof.io.detect import NONE
from selftof.io.errors import DecodeError
from selftof.io.reader import Decoder, LogMessage, LogReader
from selftof.types import Intrinsics

__all__ = ["EnhancePlan", "Estimation", "plan_enhance"]

log = logging.getLogger("selftof.inference.enhance")
"""Enhance's own logger: a warning while planning reads as one from `enhance_log`."""


def _sync_plan(
    reader: LogReader,
    first_camera: LogMessage,
    tof: str,
    layout: ZoneLayout,
    cfg: IngestConfig,
) -> SyncPlan:
    """Settle the pairing as ingest does (`selftof.data.sync.time_base`), from a pass over the
    ToF topic.

    The ToF stamps are read first (all of them, unless the tolerance is given: then the first);
    camera stamps are judged by the first frame, as reading them all would cost a second pass
    over the images.
    """
    try:
        camera_stamps = [message_stamp_ns(first_camera.decode())]
    except DecodeError:
        camera_stamps = []
    tof_stamps: list[int] = []
    tof_log: list[int] = []
    stream = reader.messages([tof])
    try:
        for message in stream:
            zones = try_decode_tof(message, cfg)
            if zones is not None and zones.grid == layout.grid:
                tof_stamps.append(zones.stamp_ns)
                tof_log.append(message.log_time_ns)
                if cfg.sync.tolerance_s is not None:
                    break
    finally:
        stream.close()
    if not tof_stamps:
        raise InputError(f"{reader.path}: no readable ToF message on {tof}")
    base = time_base(camera_stamps, tof_stamps, tof_log, cfg.sync.tolerance_s)
    if base.use_log_time:
        log.warning(LOG_TIME_WARNING, reader.path)
    counts = {t.name: t.count for t in reader.topics()}
    return SyncPlan(base.use_log_time, base.tolerance_ns, counts.get(first_camera.topic))


def _output_layout(layout: ZoneLayout, size: str | tuple[int, int]) -> ZoneLayout:
    """Return the layout of the depth images: the working layout at the output size."""
    if size == "model":
        return layout
    if size == "native":
        region = layout.region
        width, height = max(1, round(region.width)), max(1, round(region.height))
    else:
        assert isinstance(size, tuple)
        width, height = size
    return replace(layout, width=width, height=height)


# -- the run ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Estimation:
    """The depth estimator, where it works, and what to record about it."""

    estimator: DepthEstimator
    work_layout: ZoneLayout
    """Where the estimator works: the model input, or the output for baselines."""
    out_layout: ZoneLayout
    """Where the depth images lie."""
    device: str
    precision: str
    model_path: str | None = None
    model_sha256: str | None = None
    model_record: dict[str, str] = field(default_factory=dict)
    model: str | None = None
    """One line naming the model."""


def _estimation(
    cfg: EnhanceConfig,
    layout_for: Callable[[int, int], ZoneLayout],
    announce: Callable[[str], None] | None,
) -> Estimation:
    """Load the model (or set up the baseline) and return it with the layout it works at;
    tell `announce` which model it is."""
    if cfg.method != MODEL_METHOD:
        layout = layout_for(cfg.ingest.layout.width, cfg.ingest.layout.height)
        out_layout = _output_layout(layout, parse_output_size(cfg.output_size))
        # Baselines need no model input: they work straight at the output size.
        baseline = BaselineEstimator(cfg.method, cfg.baseline)
        return Estimation(baseline, out_layout, out_layout, "cpu", "fp32")
    if cfg.backend == "onnxruntime":
        return _onnx_estimation(cfg, layout_for, announce)
    from selftof.device import autocast_dtype, resolve_device
    from selftof.models.bundled import DEFAULT_MODEL, read_manifest
    from selftof.models.loading import load_depth_model
    from selftof.models.onnx import is_onnx_file

    if cfg.model is not None and is_onnx_file(cfg.model):
        raise UsageError(
            f"{cfg.model} is an ONNX graph; run it with --backend onnxruntime (or give a "
            "checkpoint, a run or an export .pt to the torch backend)"
        )
    if cfg.model is None and not read_manifest().bundled:
        raise UsageError(
            "method selftof needs a trained model and none is bundled with this selftof: pass "
            "--model RUN_DIR_OR_CKPT, or use --method nearest, bilinear or guided"
        )
    device = resolve_device(cfg.device)
    model = load_depth_model(cfg.model or DEFAULT_MODEL, device)
    described = model.describe(cfg.flip_average)
    if announce is not None:
        announce(described)
    if model.config.scale_recovery == "none" or not model.config.uses_tof:
        raise UsageError(
            f"{model.path}: a {model.config.name} model has no metric scale from the zones; "
            "enhance needs a SelfToF / SelfToF* model"
        )
    layout = _model_layout(model.path, model.config, model.input_size, layout_for)
    dtype = autocast_dtype(cfg.precision, device)
    channels_last = dtype is not None or device.type == "cuda"
    estimator = ModelEstimator(model, device, dtype, channels_last, flip_average=cfg.flip_average)
    record = _model_record(model, described, {"model_bundled": model.bundled or ""})
    precision = "fp32" if dtype is None else str(dtype).removeprefix("torch.")
    out_layout = _output_layout(layout, parse_output_size(cfg.output_size))
    return Estimation(
        estimator,
        layout,
        out_layout,
        str(device),
        precision,
        str(model.path),
        model.sha256,
        record,
        described,
    )


def _model_record(model: Any, described: str, extra: dict[str, str]) -> dict[str, str]:
    """Return the provenance entries of a loaded model (a checkpoint's or an ONNX graph's),
    `extra` after the first."""
    height, width = model.input_size
    return {
        "model": described,
        **extra,
        "model_path": str(model.path),
        "model_sha256": model.sha256,
        "model_weights": model.weights_precision,
        "model_provenance": json.dumps(model.provenance),
        "model_step": str(model.step),
        "model_preset": model.config.name,
        "model_config": json.dumps(to_dict(model.config)),
        "model_input_size": f"{width}x{height}",
    }


def _model_layout(
    path: Path,
    config: Any,
    input_size: tuple[int, int],
    layout_for: Callable[[int, int], ZoneLayout],
) -> ZoneLayout:
    """Return the layout at a model's input size; refuse a log whose zones it was not made for."""
    height, width = input_size
    layout = layout_for(width, height)
    if layout.model_grid != tuple(config.grid):
        rows, cols = config.grid
        raise InputError(
            f"{path} expects {rows}x{cols} zones; the log's ToF gives "
            f"{layout.model_grid[0]}x{layout.model_grid[1]}"
        )
    return layout


def _onnx_estimation(
    cfg: EnhanceConfig,
    layout_for: Callable[[int, int], ZoneLayout],
    announce: Callable[[str], None] | None,
) -> Estimation:
    """Set up an ONNX graph from `selftof export --format onnx` on onnxruntime (CPU, fp32)."""
    from selftof.inference.estimate import OnnxEstimator
    from selftof.models.onnx import is_onnx_file, read_onnx_model

    if cfg.model is None or not is_onnx_file(cfg.model):
        raise UsageError(
            "--backend onnxruntime runs an ONNX graph: pass --model MODEL.onnx (made with "
            "selftof export RUN -o MODEL.onnx --format onnx)"
        )
    if cfg.device not in ("auto", "cpu"):
        raise UsageError(f"--backend onnxruntime runs on the CPU, not --device {cfg.device}")
    if cfg.precision not in ("auto", "fp32"):
        raise UsageError(f"--backend onnxruntime runs in fp32, not --precision {cfg.precision}")
    model = read_onnx_model(cfg.model)
    if cfg.flip_average is not None and cfg.flip_average != model.config.flip_average:
        built = "averages" if model.config.flip_average else "does not average"
        raise UsageError(
            f"{model.path} {built} each frame with its mirror image, built into the graph: "
            "leave out --flip-average/--no-flip-average, or run the checkpoint with --backend torch"
        )
    described = model.describe()
    if announce is not None:
        announce(described)
    layout = _model_layout(model.path, model.config, model.input_size, layout_for)
    estimator = OnnxEstimator(model, cfg.threads)
    record = {
        **_model_record(model, described, {"model_backend": cfg.backend}),
        "model_opset": str(model.opset),
    }
    out_layout = _output_layout(layout, parse_output_size(cfg.output_size))
    return Estimation(
        estimator,
        layout,
        out_layout,
        "cpu",
        "fp32",
        str(model.path),
        model.sha256,
        record,
        described,
    )


def _first(reader: LogReader, topic: str) -> LogMessage:
    """Return a topic's first message (its decoder is the one `open_log` uses for the topic)."""
    first = reader.first(topic)
    if first is None:
        raise InputError(f"{reader.path}: {topic} has no messages")
    return first


@dataclass(frozen=True)
class EnhancePlan:
    """A log, opened and settled: topics, layouts, intrinsics, pairing, the estimator."""

    log_path: Path
    reader: LogReader
    ingest: IngestConfig
    ingest_plan: LogPlan
    """Ingest's plan of the log (detection, layout, camera intrinsics)."""
    estimation: Estimation
    sync: SyncPlan
    camera: str
    tof: str
    decoders: dict[str, Decoder]
    """Topic -> the decoder of its messages."""

    @property
    def camera_k(self) -> Intrinsics:
        """Return the camera's intrinsics (at its own resolution)."""
        return self.ingest_plan.k_source

    @property
    def depth_k(self) -> Intrinsics:
        """Return the intrinsics of the depth images."""
        return self.estimation.out_layout.intrinsics(self.camera_k)


def plan_enhance(
    log_path: Path,
    reader: LogReader,
    cfg: EnhanceConfig,
    announce: Callable[[str], None] | None = None,
) -> EnhancePlan:
    """Choose topics and layouts as ingest does, load the estimator, settle the pairing."""
    # Ground truth plays no part; leaving it out keeps detection from asking which depth
    # image is ground truth in a log that is enhanced already.
    ingest = replace(cfg.ingest, topics=replace(cfg.ingest.topics, gt=NONE))
    plans: list[LogPlan] = []

    def layout_for(width: int, height: int) -> ZoneLayout:
        """Plan the log with ingest's code for a working size; return its layout."""
        sized = replace(ingest, layout=replace(ingest.layout, width=width, height=height))
        plans.append(plan_log(log_path, reader, sized))
        return plans[-1].layout

    estimation = _estimation(cfg, layout_for, announce)
    plan = plans[-1]
    camera, tof = plan.detection.topic("camera"), plan.detection.topic("tof")
    assert camera is not None and tof is not None
    firsts = {topic: _first(reader, topic) for topic in (camera, tof)}
    sync = _sync_plan(reader, firsts[camera], tof, plan.layout, ingest)
    decoders = {topic: first.decoder for topic, first in firsts.items()}
    return EnhancePlan(log_path, reader, ingest, plan, estimation, sync, camera, tof, decoders)
