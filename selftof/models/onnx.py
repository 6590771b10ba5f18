"""Export a DepthNet with its scale recovery as one ONNX graph, and read such a file back.

The graph is `selftof.models.predict.FrameDepth`: inputs `image` (B, H, W, 3) uint8 RGB,
`zones_m` (B, R, C) float32 metres (0 where invalid) and `valid` (B, R, C) bool; output
`depth_m` (B, H, W) float32 metres, all NaN for a frame whose zones give no scale. The batch
is dynamic; H, W, R and C are the model's. The DepthNet, the disparity-to-depth mapping and
MMS (or MS) scale recovery are all inside, so any ONNX runtime gives metric depth from the
camera image and the zones alone. The weights are stored in fp32 inside the one file.

ONNX has no median and no linear solve, so while the export traces the net, medians become a
sort and a pick (the lower middle value, as torch's median takes; NaN entries last and
uncounted, as `nanmedian` does) and the guided filter's 3x3 solves become the closed-form
inverse in float64 (`_ExportableOps`). Masked batch normalisation traces as it runs in eval mode
(running statistics, then the mask). `export_onnx_model` then runs the written file with
onnxruntime on frames with all, some and no valid zones and refuses it unless it matches the
PyTorch net within `CHECK_TOLERANCE_M`.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import torch
from torch.overrides import TorchFunctionMode

from selftof._version import __version__
from selftof.errors import CheckpointError, UsageError
from selftof.io.checkpoint import file_sha256
from selftof.io.outputs import OutputKind, check_output, staged_output
from selftof.models.bundled import SHA_SHOWN, is_default_name
from selftof.models.config import ModelConfig
from selftof.models.depth_net import DepthNet, build_depth_net
from selftof.models.export import source_provenance
from selftof.models.loading import (
    ModelName,
    load_state,
    model_config,
    read_depth_checkpoint,
    with_flip_average,
)
from selftof.models.predict import FrameDepth

__all__ = [
    "CHECK_TOLERANCE_M",
    "ONNX_EXTRA",
    "ONNX_FORMAT",
    "ONNX_INPUTS",
    "ONNX_OPSET",
    "ONNX_OUTPUT",
    "ONNX_OUTPUT_KIND",
    "OnnxExportSummary",
    "OnnxModel",
    "check_onnx_graph",
    "export_onnx_model",
    "is_onnx_file",
    "onnx_session",
    "read_onnx_model",
]

ONNX_OPSET = 18
"""The ONNX opset the graph is written in (onnxruntime >= 1.14 runs it)."""
ONNX_FORMAT = "selftof-onnx-depth"
"""The `selftof.format` metadata entry that marks a graph `selftof export` wrote."""
ONNX_FORMAT_VERSION = 1
ONNX_INPUTS = ("image", "zones_m", "valid")
ONNX_OUTPUT = "depth_m"
CHECK_TOLERANCE_M = 1e-4
"""Largest depth difference (metres) allowed between the graph and the PyTorch net."""
ONNX_EXTRA = (
    "ONNX export and the onnxruntime backend need selftof's onnx extra: pip install 'selftof[onnx]'"
)
CHECK_FRAMES = 3
"""Frames of the export check: all zones valid, some missing, none valid."""
MB = 1e6
_META = "selftof."


def _require(module: str) -> Any:
    """Import an optional dependency of this module, or say which extra brings it."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as err:
        raise UsageError(f"{ONNX_EXTRA} ({module} is not installed)") from err


def is_onnx_file(path: str | os.PathLike[str]) -> bool:
    """Return whether `path` names an ONNX file (by its suffix, as tools read it)."""
    return Path(path).suffix.lower() == ".onnx"


# -- the graph as exported -------------------------------------------------------------------


def _lower_median(x: torch.Tensor, dim: int) -> torch.Tensor:
    """Return the lower middle value along `dim` (torch.median's choice for an even count)."""
    n = x.shape[dim]
    return torch.sort(x, dim=dim).values.narrow(dim, (n - 1) // 2, 1).squeeze(dim)


def _lower_nanmedian(x: torch.Tensor, dim: int) -> torch.Tensor:
    """Return torch.nanmedian's value along `dim`: the lower median of the non-NaN entries,
    NaN where there is none."""
    missing = torch.isnan(x)
    count = (~missing).sum(dim=dim, keepdim=True)
    ordered = torch.sort(torch.where(missing, float("inf"), x), dim=dim).values
    picked = torch.gather(ordered, dim, (count - 1).clamp_min(0) // 2)
    return torch.where(count > 0, picked, float("nan")).squeeze(dim)


def _solve3(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Solve a x = b for a batch of 3x3 systems a (..., 3, 3), b (..., 3, K) by the adjugate,
    in float64 (the guided filter's windows are symmetric positive definite)."""
    m = a.double()
    r = b.double()

    def e(i: int, j: int) -> torch.Tensor:
        return m[..., i, j]

    # Cofactors c_ij; the inverse is the transposed cofactor matrix over the determinant.
    c = [
        [
            e((i + 1) % 3, (j + 1) % 3) * e((i + 2) % 3, (j + 2) % 3)
            - e((i + 1) % 3, (j + 2) % 3) * e((i + 2) % 3, (j + 1) % 3)
            for j in range(3)
        ]
        for i in range(3)
    ]
    det = e(0, 0) * c[0][0] + e(0, 1) * c[0][1] + e(0, 2) * c[0][2]
    rows = [
        c[0][i].unsqueeze(-1) * r[..., 0, :]
        + c[1][i].unsqueeze(-1) * r[..., 1, :]
        + c[2][i].unsqueeze(-1) * r[..., 2, :]
        for i in range(3)
    ]
    x = torch.stack(rows, dim=-2) / det[..., None, None]
    return x.to(torch.promote_types(a.dtype, b.dtype))


def _dim_of(args: tuple[Any, ...], kwargs: dict[str, Any]) -> int | None:
    if len(args) > 1:
        return int(args[1])
    return int(kwargs["dim"]) if "dim" in kwargs else None


class _ExportableOps(TorchFunctionMode):
    """While tracing for ONNX, run median, nanmedian and 3x3 solves as ops ONNX has."""

    def __torch_function__(
        self,
        func: Any,
        types: Any,
        args: tuple[Any, ...] = (),
        kwargs: dict[str, Any] | None = None,
    ) -> Any:
        kwargs = kwargs or {}
        if func in (torch.median, torch.Tensor.median) and _dim_of(args, kwargs) is not None:
            value = _lower_median(args[0], _dim_of(args, kwargs) or 0)
            return torch.return_types.median((value, value))
        if func in (torch.nanmedian, torch.Tensor.nanmedian) and _dim_of(args, kwargs) is not None:
            value = _lower_nanmedian(args[0], _dim_of(args, kwargs) or 0)
            return torch.return_types.nanmedian((value, value))
        if func is torch.linalg.solve and not kwargs and args[0].shape[-2:] == (3, 3):
            return _solve3(*args)
        return func(*args, **kwargs)


def check_frames(
    input_size: tuple[int, int], grid: tuple[int, int], seed: int = 0
) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.float32], npt.NDArray[np.bool_]]:
    """Return the export check's frames: all zones valid, about 40 % missing (one of them
    flagged valid at 0 m), and none valid. Images (B, H, W, 3), zones and validity (B, R, C)."""
    rng = np.random.default_rng(seed)
    height, width = input_size
    images = rng.integers(0, 256, (CHECK_FRAMES, height, width, 3), dtype=np.uint8)
    zones = rng.uniform(0.5, 4.0, (CHECK_FRAMES, *grid)).astype(np.float32)
    valid = np.ones((CHECK_FRAMES, *grid), bool)
    valid[1] = rng.random(grid) > 0.4
    valid[1].flat[0] = True
    zones[1].flat[0] = 0.0
    valid[2] = False
    zones[~valid] = 0.0
    return images, zones, valid


def onnx_session(path: str | os.PathLike[str], threads: int | None = None) -> Any:
    """Return an onnxruntime CPU session of an ONNX file (its warnings quiet); `threads`: the
    intra-op threads (None: onnxruntime's default, one per core)."""
    ort = _require("onnxruntime")
    options = ort.SessionOptions()
    options.log_severity_level = 3
    # Waiting threads sleep, as the selftof command has OpenMP's do (OMP_WAIT_POLICY=PASSIVE):
    # spinning ones take the cores from the reader and writer threads and from other jobs.
    options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    if threads is not None:
        options.intra_op_num_threads = threads
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def check_onnx_graph(
    path: str | os.PathLike[str], net: DepthNet, input_size: tuple[int, int]
) -> float:
    """Return the largest |depth difference| in metres between the ONNX file run by
    onnxruntime and `net` in PyTorch (fp32) on `check_frames`; raise CheckpointError where
    they differ by more than `CHECK_TOLERANCE_M` or disagree on which frames have a scale."""
    images, zones, valid = check_frames(input_size, net.cfg.grid)
    session = onnx_session(path)
    (got,) = session.run(None, dict(zip(ONNX_INPUTS, (images, zones, valid), strict=True)))
    with torch.inference_mode():
        want = FrameDepth(net.eval())(
            torch.from_numpy(images), torch.from_numpy(zones), torch.from_numpy(valid)
        ).numpy()
    if got.shape != want.shape or not np.array_equal(np.isnan(got), np.isnan(want)):
        raise CheckpointError(f"{path}: the ONNX graph's NaN frames differ from the PyTorch net")
    finite = np.isfinite(want)
    error = float(np.abs(got[finite] - want[finite]).max()) if finite.any() else 0.0
    if not error <= CHECK_TOLERANCE_M:
        raise CheckpointError(
            f"{path}: the ONNX graph differs from the PyTorch net by {error:.3g} m (more than "
            f"{CHECK_TOLERANCE_M:g} m)"
        )
    return error


# -- the file ----------------------------------------------------------------------------------


def _metadata(path: Path) -> dict[str, str] | None:
    """Return a readable ONNX file's metadata entries, None if it is no ONNX model."""
    onnx = _require("onnx")
    try:
        model = onnx.load(str(path), load_external_data=False)
    except Exception:  # protobuf raises its own DecodeError, and OSError for unreadable files
        return None
    return {p.key: p.value for p in model.metadata_props}


def _is_onnx_export(path: Path) -> str | None:
    """Return None for a graph `selftof export --format onnx` wrote, else why not."""
    meta = _metadata(path)
    if meta is None:
        return "is not an ONNX model"
    if meta.get(_META + "format") != ONNX_FORMAT:
        return "is an ONNX model that selftof export did not write"
    return None


ONNX_OUTPUT_KIND = OutputKind(
    "an exported ONNX model",
    "selftof export",
    folder=False,
    recognise=_is_onnx_export,
    suffix=".onnx",
)
"""What `export_onnx_model` writes: `force` replaces only a selftof ONNX export."""


@dataclass(frozen=True)
class OnnxExportSummary:
    """What `export_onnx_model` wrote."""

    output: Path
    sha256: str
    bytes: int
    opset: int
    parameters: int
    source: Path
    source_sha256: str
    variant: str
    scale_recovery: str
    input_size: tuple[int, int]
    grid: tuple[int, int]
    step: int
    max_error_m: float
    """Largest depth difference from the PyTorch net on the check frames."""
    flip_average: bool = False
    """Whether the graph averages each frame with its mirror image."""

    def to_text(self) -> str:
        """Return a few readable lines: what was written, from what, and how it was checked."""
        height, width = self.input_size
        rows, cols = self.grid
        return "\n".join(
            [
                f"wrote {self.output} ({self.bytes / MB:.1f} MB, sha256 "
                f"{self.sha256[:SHA_SHOWN]}): ONNX opset {self.opset}, {self.variant} DepthNet "
                f"with {self.scale_recovery.upper()} scale recovery, "
                f"{self.parameters / 1e6:.1f} M parameters in fp32, {width}x{height} px input, "
                f"dynamic batch, step {self.step}",
                f"inputs: image (B, {height}, {width}, 3) uint8 RGB, zones_m (B, {rows}, {cols})"
                f" float32 m, valid (B, {rows}, {cols}) bool; output: depth_m (B, {height}, "
                f"{width}) float32 m, NaN where no zone gives a scale"
                + ("; each frame averaged with its mirror image" if self.flip_average else ""),
                f"checked with onnxruntime on {CHECK_FRAMES} frames (all, some, no valid zones):"
                f" max |depth - PyTorch| {self.max_error_m:.2g} m",
                f"from {self.source} (sha256 {self.source_sha256[:SHA_SHOWN]})",
            ]
        )


def export_onnx_model(
    source: ModelName,
    out: str | os.PathLike[str],
    force: bool = False,
    flip_average: bool | None = None,
) -> OnnxExportSummary:
    """Write the DepthNet of `source` (a run, a checkpoint, an export or `default`) with its
    scale recovery as an ONNX graph at `out` (see the module), checked against PyTorch.

    Written atomically under the output rule of `selftof.io.outputs` (`ONNX_OUTPUT_KIND`):
    never over the source; an existing `out` is replaced only with `force` and only if it is a
    selftof ONNX export. Needs the `onnx` extra (onnx, onnxscript, onnxruntime).
    `flip_average` builds the mirror-image average into the graph or leaves it out
    (`ModelConfig.flip_average`; None: as the source says).
    """
    for module in ("onnx", "onnxscript", "onnxruntime"):
        _require(module)
    ckpt = with_flip_average(read_depth_checkpoint(source), flip_average)
    out = Path(out)
    inputs = (ckpt.path, None if is_default_name(source) else source)
    check_output(out, ONNX_OUTPUT_KIND, inputs=inputs, force=force)
    if ckpt.config.scale_recovery == "none" or not ckpt.config.uses_tof:
        raise UsageError(
            f"{ckpt.path}: a {ckpt.config.name} model has no metric scale from the zones; the "
            "ONNX graph gives metric depth, so it needs a SelfToF / SelfToF* model"
        )
    net = build_depth_net(ckpt.config)
    load_state(net, ckpt.depth_state, ckpt.path, "DepthNet")
    net.eval()
    height, width = ckpt.input_size
    data = ckpt.data
    provenance = source_provenance(ckpt, opset=ONNX_OPSET)
    metadata = {
        "format": ONNX_FORMAT,
        "format_version": str(ONNX_FORMAT_VERSION),
        "selftof_version": __version__,
        "config": json.dumps({**data["config"], "height": height, "width": width}),
        "step": str(int(data.get("step", 0))),
        "provenance": json.dumps(provenance),
    }
    images, zones, valid = check_frames((height, width), ckpt.config.grid)
    program = _trace(net, (images[:2], zones[:2], valid[:2]))
    program.model.metadata_props.update({_META + k: v for k, v in metadata.items()})
    with staged_output(out, ONNX_OUTPUT_KIND, inputs=inputs, force=force) as target:
        program.save(target, external_data=False)
        error = check_onnx_graph(target, net, (height, width))
    return OnnxExportSummary(
        output=out,
        sha256=file_sha256(out),
        bytes=out.stat().st_size,
        opset=ONNX_OPSET,
        parameters=sum(p.numel() for p in net.parameters()),
        source=ckpt.path,
        source_sha256=ckpt.sha256,
        variant=ckpt.config.name,
        scale_recovery=ckpt.config.scale_recovery,
        input_size=(height, width),
        grid=(int(ckpt.config.grid[0]), int(ckpt.config.grid[1])),
        step=int(data.get("step", 0)),
        max_error_m=error,
        flip_average=ckpt.config.flip_average,
    )


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Silence the exporter's progress lines, log warnings and deprecation chatter."""
    logger = logging.getLogger("torch.onnx")
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        with (
            warnings.catch_warnings(),
            open(os.devnull, "w") as sink,
            contextlib.redirect_stdout(sink),
        ):
            warnings.simplefilter("ignore")
            yield
    finally:
        logger.setLevel(level)


def _trace(net: DepthNet, example: tuple[np.ndarray, ...]) -> Any:
    """Trace the exportable graph of `net` for a dynamic batch; return torch's ONNXProgram."""
    graph = FrameDepth(net.eval())
    args = tuple(torch.from_numpy(a) for a in example)
    batch = torch.export.Dim("batch", min=1)
    shapes = {name: {0: batch} for name in ONNX_INPUTS}
    with _quiet(), torch.inference_mode(False), _ExportableOps():
        return torch.onnx.export(
            graph,
            args,
            input_names=list(ONNX_INPUTS),
            output_names=[ONNX_OUTPUT],
            dynamic_shapes=shapes,
            opset_version=ONNX_OPSET,
            dynamo=True,
            verbose=False,
        )


@dataclass(frozen=True)
class OnnxModel:
    """A graph `selftof export --format onnx` wrote, described by its metadata."""

    path: Path
    sha256: str
    config: ModelConfig
    input_size: tuple[int, int]
    """(height, width) of the graph's image input."""
    step: int
    train_config: dict[str, Any]
    provenance: dict[str, Any] = field(default_factory=dict)
    opset: int = ONNX_OPSET
    weights_precision: str = "fp32"

    def describe(self) -> str:
        """Return one line naming the model: file, variant, input size, opset, sha256 prefix."""
        height, width = self.input_size
        rows, cols = self.config.grid
        return (
            f"{self.path} (ONNX opset {self.opset}, {self.config.name}, {width}x{height} px "
            f"input, {rows}x{cols} zones, fp32 weights, step {self.step}, "
            f"{'flip-averaged, ' if self.config.flip_average else ''}"
            f"sha256 {self.sha256[:SHA_SHOWN]})"
        )


def read_onnx_model(path: str | os.PathLike[str]) -> OnnxModel:
    """Read the description of an ONNX file `selftof export --format onnx` wrote."""
    file = Path(path)
    if not file.is_file():
        raise UsageError(f"ONNX model {file} does not exist")
    meta = _metadata(file)
    if meta is None:
        raise CheckpointError(f"{file} is not a readable ONNX model")
    if meta.get(_META + "format") != ONNX_FORMAT:
        raise CheckpointError(
            f"{file} is an ONNX model that selftof export did not write (it needs the graph "
            "with scale recovery: selftof export RUN -o MODEL.onnx --format onnx)"
        )
    version = meta.get(_META + "format_version", "")
    if version != str(ONNX_FORMAT_VERSION):
        raise CheckpointError(
            f"{file}: ONNX export format version {version or '?'}; this selftof reads "
            f"version {ONNX_FORMAT_VERSION} (export it again)"
        )
    try:
        train_config = json.loads(meta[_META + "config"])
        provenance = json.loads(meta.get(_META + "provenance", "{}"))
        step = int(meta.get(_META + "step", "0"))
    except (KeyError, ValueError) as err:
        raise CheckpointError(f"{file}: unreadable selftof metadata ({err})") from err
    config = model_config(file, train_config)
    height, width = int(train_config["height"]), int(train_config["width"])
    return OnnxModel(
        path=file,
        sha256=file_sha256(file),
        config=config,
        input_size=(height, width),
        step=step,
        train_config=train_config,
        provenance=provenance if isinstance(provenance, dict) else {},
        opset=int(provenance.get("opset", ONNX_OPSET)) if isinstance(provenance, dict) else 0,
    )
