"""What `selftof enhance` takes and reports: `EnhanceConfig` (every setting besides the paths)
and `EnhanceSummary` (what `enhance_log` wrote)."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from selftof.config import check_frame_memory, parse_size
from selftof.data.config import IngestConfig
from selftof.data.stream import StreamSyncConfig
from selftof.errors import UsageError
from selftof.evaluation.baselines import BaselineConfig
from selftof.evaluation.methods import METHODS, MODEL_METHOD
from selftof.inference.pipeline import (
    MB,
)
from selftof.io.detect import sibling_topic
from selftof.types import Intrinsics

__all__ = ["BACKENDS", "EnhanceConfig", "EnhanceSummary", "parse_output_size"]

OUTPUT_BYTES_PER_PIXEL = 32
"""Memory held per depth pixel of a frame in flight (depth, its message, resampling buffers),
so an output size that cannot fit is refused before any work."""
BACKENDS: tuple[str, ...] = ("torch", "onnxruntime")
"""What runs a trained model."""


@dataclass(frozen=True)
class EnhanceConfig:
    """What `enhance_log` does, besides the paths."""

    method: str = MODEL_METHOD
    """selftof (a trained DepthNet, `model`) or a baseline: nearest, bilinear, guided."""
    model: str | None = None
    """Checkpoint file, training run directory or `default`, for method selftof; None: the
    model bundled with selftof (`selftof.models.bundled`)."""
    ingest: IngestConfig = field(default_factory=IngestConfig)
    """Topics, intrinsics, zone layout, ToF validity and sync tolerance, as ingest takes them
    (ground truth is left out; triplets play no part). The layout's size is the baselines'
    working size; a model runs at its own input size."""
    depth_topic: str = "/selftof/depth"
    """Topic of the enhanced depth images."""
    camera_info_topic: str | None = None
    """Topic of their CameraInfo; None: `camera_info` beside the depth topic."""
    points: bool = False
    """Also write the depth as a point cloud."""
    points_topic: str | None = None
    """Topic of the point clouds; None: `points` beside the depth topic."""
    points_stride: int = 2
    """Take every n-th pixel in each direction for the point cloud."""
    points_rgb: bool = True
    """Colour the points with the camera image (PCL's packed `rgb` field)."""
    output_size: str = "model"
    """Depth image size: `model` (the model's input, or the layout's size for baselines),
    `native` (the zone region at the camera's resolution) or `WxH` pixels."""
    batch_size: int = 8
    """Frames per network call."""
    device: str = "auto"
    """auto (a GPU when there is one), cpu, cuda or cuda:N."""
    precision: str = "auto"
    """auto (bf16 where the hardware runs it fast), fp32 or bf16."""
    backend: Literal["torch", "onnxruntime"] = "torch"
    """What runs the model: torch (a checkpoint, run or export), or onnxruntime (an ONNX graph
    from `selftof export --format onnx`, on the CPU in fp32; the `onnx` extra)."""
    threads: int | None = None
    """CPU threads for the network; None: torch's default (one per core). Reading and writing
    take two more threads, so fewer than the cores can be faster on a many-core machine."""
    flip_average: bool | None = None
    """Average each frame's depth with its mirror image's, at twice the network's compute
    (`selftof.models.config.ModelConfig.flip_average`); None: as the model's config says. An
    ONNX graph has it built in or not (`selftof export`)."""
    baseline: BaselineConfig = field(default_factory=BaselineConfig)
    stream: StreamSyncConfig = field(default_factory=StreamSyncConfig)
    queue_mb: float = 64.0
    """Most bytes held between the reader and the network, and between the network and the
    writer: room for a few batches of frames read ahead, so reading hides behind compute."""
    max_backlog_mb: float = 256.0
    """Most message bytes held back while frames wait for their ToF pair; past it the oldest
    frame is paired with what has arrived."""
    compression: Literal["zstd", "lz4", "none"] = "zstd"
    """Chunk compression of the output MCAP."""

    def __post_init__(self) -> None:
        """Reject settings that cannot work."""
        if self.method not in METHODS:
            raise UsageError(f"unknown method {self.method!r}; choose {', '.join(METHODS)}")
        if self.batch_size < 1 or self.points_stride < 1:
            raise UsageError("batch size and points stride must be at least 1")
        if self.threads is not None and self.threads < 1:
            raise UsageError(f"threads must be at least 1, got {self.threads}")
        if self.queue_mb <= 0 or self.max_backlog_mb <= 0:
            raise UsageError("queue_mb and max_backlog_mb must be positive")
        if not self.depth_topic:
            raise UsageError("the depth topic needs a name")
        if not re.fullmatch(r"auto|cpu|cuda(:\d+)?", self.device):
            raise UsageError(f"unknown device {self.device!r}; choose auto, cpu, cuda or cuda:N")
        if self.precision not in ("auto", "fp32", "bf16"):
            raise UsageError(f"unknown precision {self.precision!r}; choose auto, fp32 or bf16")
        if self.backend not in BACKENDS:
            raise UsageError(f"unknown backend {self.backend!r}; choose {', '.join(BACKENDS)}")
        size = parse_output_size(self.output_size)
        if isinstance(size, tuple):
            check_frame_memory(*size, OUTPUT_BYTES_PER_PIXEL, "--output-size", self.batch_size)

    @property
    def info_topic(self) -> str:
        """Return the CameraInfo topic of the depth images."""
        return self.camera_info_topic or sibling_topic(self.depth_topic, "camera_info")

    @property
    def cloud_topic(self) -> str:
        """Return the point cloud topic."""
        return self.points_topic or sibling_topic(self.depth_topic, "points")


def parse_output_size(text: str) -> str | tuple[int, int]:
    """Return "model", "native" or (width, height) from an output-size setting (`WxH` or `N`,
    `selftof.config.parse_size`'s grammar)."""
    if text in ("model", "native"):
        return text
    try:
        return parse_size(text, "--output-size")
    except UsageError:
        raise UsageError(
            f"--output-size takes model, native, N or WxH (pixels, width first), got {text!r}"
        ) from None


@dataclass(frozen=True)
class EnhanceSummary:
    """What `enhance_log` wrote."""

    output: Path
    method: str
    model_path: str | None
    model_sha256: str | None
    camera_frames: int
    """Camera messages read."""
    enhanced: int
    """Frames whose depth image has depth."""
    no_tof: int
    """Frames without a ToF frame within the tolerance (all-NaN depth written)."""
    no_zones: int
    """Frames whose ToF frame has no valid zone, or no zone that gives a scale (all NaN)."""
    corrupt: int
    """Camera messages that could not be decoded, or of another size (no depth written)."""
    messages_copied: int
    channels_copied: int
    byte_exact: bool
    """Whether the copied messages keep the input's bytes (not for ROS 1 bags)."""
    depth_size: tuple[int, int]
    """(width, height) of the depth images."""
    depth_intrinsics: Intrinsics
    topics: tuple[str, ...]
    """The channels added."""
    output_bytes: int
    seconds: float
    device: str
    precision: str
    salvage: str | None = None
    model: str | None = None
    """One line naming the model (`LoadedModel.describe`), for method selftof."""

    @property
    def frames_per_s(self) -> float:
        """Return camera frames handled per second, end to end."""
        return self.camera_frames / self.seconds if self.seconds > 0 else 0.0

    def to_text(self) -> str:
        """Return a few readable lines: what was enhanced, skipped, copied, and how fast."""
        model = f", {self.model}" if self.model else ""
        width, height = self.depth_size
        lines = [
            f"wrote {self.output} ({self.output_bytes / MB:.1f} MiB): {self.enhanced} of "
            f"{self.camera_frames} camera frames enhanced with {self.method}{model}",
            f"added {', '.join(self.topics)}: {width}x{height} 32FC1 metres, NaN where no depth",
        ]
        skipped = [
            (self.no_tof, "without a ToF frame in time (NaN depth)"),
            (self.no_zones, "without a usable zone (NaN depth)"),
            (self.corrupt, "unreadable or of another size (no depth)"),
        ]
        parts = [f"{n} {what}" for n, what in skipped if n]
        if parts:
            lines.append("skipped: " + "; ".join(parts))
        how = "byte for byte" if self.byte_exact else "converted from ROS 1 to CDR"
        lines.append(
            f"copied {self.messages_copied} messages on {self.channels_copied} channels ({how})"
        )
        lines.append(
            f"throughput: {self.frames_per_s:.1f} frames/s ({self.seconds:.1f} s) on "
            f"{self.device}, {self.precision}"
        )
        if self.salvage:
            lines.append(f"salvaged: {self.salvage}")
        return "\n".join(lines)
