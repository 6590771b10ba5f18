"""Load trained nets: a DepthNet for inference, or a training start (`--init`) for fine-tuning.

A model is named by a checkpoint file, a training run directory (its `model.pt`, else its
`checkpoints/last.pt`), or `default`: the model bundled with the package (`selftof.models.bundled`),
whose sha256 is checked against its manifest on every load. Any of them may be a full training
checkpoint (DepthNet + PoseNet) or a slim inference file from `selftof export` (DepthNet only,
fp16 or fp32 weights; fp16 is cast back to fp32 on load). Fine-tuning from a DepthNet-only
file starts its PoseNet fresh (`load_init_weights`).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import nn

from selftof.config import from_dict
from selftof.errors import CheckpointError, SelftofError, UsageError
from selftof.io.checkpoint import file_sha256, load_checkpoint
from selftof.io.outputs import OutputKind, folder_recogniser
from selftof.models.bundled import (
    DEFAULT_MODEL,
    SHA_SHOWN,
    DefaultManifest,
    check_default_sha256,
    default_model_file,
    is_default_name,
)
from selftof.models.config import ModelConfig
from selftof.models.depth_net import DepthNet, build_depth_net
from selftof.models.pose_net import PoseNet, build_pose_net

log = logging.getLogger(__name__)

__all__ = [
    "DEFAULT_MODEL",
    "RUN_OUTPUT",
    "DepthCheckpoint",
    "InitReport",
    "LoadedModel",
    "LoadedPoseNet",
    "init_model_config",
    "init_pose_from_depth",
    "init_pose_trained",
    "load_depth_model",
    "load_init_weights",
    "load_pose_net",
    "load_state",
    "model_config",
    "read_depth_checkpoint",
    "resolve_model_file",
    "run_is_usable",
    "with_flip_average",
]

MODEL_FILE = "model.pt"
"""The final weights a training run writes into its run directory."""
LAST_CHECKPOINT = Path("checkpoints") / "last.pt"
"""The training state a run keeps up to date (resumable)."""
RUN_CONFIG = "config.json"
"""The resolved config a training run writes first: what marks a folder as a run."""
RUN_FILES = (
    RUN_CONFIG,
    "datasets.json",
    MODEL_FILE,
    "metrics.jsonl",
    f"{LAST_CHECKPOINT.parent}/",
    "tensorboard/",
    ".*.tmp",
)
"""Every entry a training run directory holds."""
DEPTH_PREFIX = "depth_net."
POSE_PREFIX = "pose_net."
DEFAULT_INPUT_SIZE = 256
"""Input height and width of a checkpoint that records none (the paper's 256x256)."""

DETAIL_CHARS = 160
"""Most characters of torch's loading error quoted in a message."""

ModelName = str | os.PathLike[str]
"""A checkpoint file, a run directory, or `default`."""


def _is_run(folder: Path) -> bool:
    """Return whether `folder` holds a training run's config."""
    try:
        config = json.loads((folder / RUN_CONFIG).read_text())
    except (OSError, ValueError):
        return False
    return isinstance(config, dict) and isinstance(config.get("model"), dict)


RUN_OUTPUT = OutputKind(
    "a training run",
    "selftof train",
    folder=True,
    recognise=folder_recogniser(_is_run, RUN_FILES, f"no {RUN_CONFIG} of a selftof run"),
    make_parents=True,
    exists_message="{path} already holds a run; --resume {path} to continue it, --force to start "
    "over, or choose another -o",
)
"""A training run directory, for `selftof.io.outputs`: `--force` replaces only a run's folder
holding nothing else; missing parent folders are made."""


def run_is_usable(folder: Path) -> bool:
    """Return whether a run directory holds weights worth keeping (a checkpoint or the model)."""
    return (folder / LAST_CHECKPOINT).is_file() or (folder / MODEL_FILE).is_file()


@dataclass(frozen=True)
class LoadedModel:
    """A DepthNet ready for inference, with where it came from."""

    net: DepthNet
    config: ModelConfig
    input_size: tuple[int, int]
    """(height, width) the model was trained at."""
    path: Path
    sha256: str
    step: int
    train_config: dict[str, Any]
    bundled: str | None = None
    """The bundled model's name when this is the default model, else None."""
    weights_precision: str = "fp32"
    """How the file stores the weights (fp16 or fp32); the net runs in fp32 either way."""
    provenance: dict[str, Any] = field(default_factory=dict)
    """What an exported file was made from (source file, its sha256, step); {} otherwise."""

    def describe(self, flip_average: bool | None = None) -> str:
        """Return one line naming the model: where it is, variant, input size, sha256 prefix,
        and whether each frame is averaged with its mirror image (`flip_average`, None: as
        the config says)."""
        height, width = self.input_size
        rows, cols = self.config.grid
        where = f"bundled default model {self.bundled}" if self.bundled else str(self.path)
        flip = self.config.flip_average if flip_average is None else flip_average
        return (
            f"{where} ({self.config.name}, {width}x{height} px input, {rows}x{cols} zones, "
            f"{self.weights_precision} weights, step {self.step}, "
            f"{'flip-averaged, ' if flip else ''}sha256 {self.sha256[:SHA_SHOWN]})"
        )


@dataclass(frozen=True)
class DepthCheckpoint:
    """A checkpoint's DepthNet part, read and checked, not yet built into a net."""

    path: Path
    data: dict[str, Any]
    """The whole checkpoint as loaded."""
    config: ModelConfig
    depth_state: dict[str, torch.Tensor]
    """The DepthNet's state dict (keys without the `depth_net.` prefix)."""
    sha256: str
    manifest: DefaultManifest | None
    """The bundled model's manifest when the file is the default model."""

    @property
    def input_size(self) -> tuple[int, int]:
        """Return the (height, width) the model was trained at."""
        return _input_size(self.data["config"])

    @property
    def has_pose(self) -> bool:
        """Return whether the checkpoint also holds a PoseNet (a training checkpoint)."""
        return any(k.startswith(POSE_PREFIX) for k in self.data["model"])

    @property
    def weights_precision(self) -> str:
        """Return fp16 when the DepthNet's floating weights are stored in half precision."""
        half = any(v.dtype == torch.float16 for v in self.depth_state.values())
        return "fp16" if half else "fp32"


def _input_size(config: Mapping[str, Any]) -> tuple[int, int]:
    """Return the (height, width) a checkpoint's training config records (256x256 if none)."""
    size = DEFAULT_INPUT_SIZE
    return int(config.get("height", size)), int(config.get("width", size))


def _locate(name: ModelName) -> tuple[Path, DefaultManifest | None]:
    """Return the checkpoint a model name stands for, and the manifest if it is the default."""
    if is_default_name(name):
        return default_model_file()
    path = Path(name)
    if path.is_dir():
        for candidate in (path / MODEL_FILE, path / LAST_CHECKPOINT):
            if candidate.is_file():
                return candidate, None
        raise CheckpointError(f"{path} holds neither {MODEL_FILE} nor {LAST_CHECKPOINT}")
    if not path.exists():
        # A name on the command line that is not there is a usage error, as click's are.
        raise UsageError(
            f"checkpoint {path} does not exist (give a run directory, a checkpoint or "
            f"{DEFAULT_MODEL})"
        )
    return path, None


def resolve_model_file(path: ModelName) -> Path:
    """Return the checkpoint a model name stands for: the file itself, a run directory's
    `model.pt` (else its `checkpoints/last.pt`), or the bundled model for `default` (whose
    sha256 is checked here)."""
    file, manifest = _locate(path)
    if manifest is not None:
        check_default_sha256(manifest, file_sha256(file))
    return file


def model_config(file: Path, config: Any) -> ModelConfig:
    """Return the ModelConfig a checkpoint's (or an ONNX export's) config dict records."""
    if not isinstance(config, dict) or not isinstance(config.get("model"), dict):
        raise CheckpointError(f"{file} holds no model config")
    try:
        return from_dict(ModelConfig, config["model"], "checkpoint model config")
    except SelftofError as err:
        raise CheckpointError(f"{file}: {err}") from err


def read_depth_checkpoint(path: ModelName) -> DepthCheckpoint:
    """Read the DepthNet part of a checkpoint (training state, final model or exported file)."""
    file, manifest = _locate(path)
    sha256 = file_sha256(file)
    if manifest is not None:
        # Hash the bytes before unpickling them: a damaged bundle says so, not something odd.
        check_default_sha256(manifest, sha256)
    data, config, depth_state = _parse_checkpoint(file, DEPTH_PREFIX)
    if not depth_state:
        raise CheckpointError(f"{file} holds no DepthNet weights")
    return DepthCheckpoint(file, data, config, depth_state, sha256, manifest)


def with_flip_average(ckpt: DepthCheckpoint, flip_average: bool | None) -> DepthCheckpoint:
    """Return the checkpoint with its model config's `flip_average` set (None: as it is), in
    the config and in the data an export writes, so the exported file says it."""
    if flip_average is None or flip_average == ckpt.config.flip_average:
        return ckpt
    config = dataclasses.replace(ckpt.config, flip_average=flip_average)
    train_config = {**ckpt.data["config"]}
    train_config["model"] = {**train_config["model"], "flip_average": flip_average}
    data = {**ckpt.data, "config": train_config}
    return dataclasses.replace(ckpt, data=data, config=config)


def _parse_checkpoint(
    file: Path, prefix: str
) -> tuple[dict[str, Any], ModelConfig, dict[str, torch.Tensor]]:
    """Read a checkpoint file: its data, its model config and the weights under `prefix` with
    the prefix taken off (empty when it has none)."""
    data = load_checkpoint(file)
    state = data.get("model")
    if not isinstance(state, dict):
        raise CheckpointError(f"{file} holds no model config and weights")
    config = model_config(file, data.get("config"))
    n = len(prefix)
    return data, config, {k[n:]: v for k, v in state.items() if k.startswith(prefix)}


def load_state(net: nn.Module, state: Mapping[str, torch.Tensor], file: Path, what: str) -> None:
    """Load a state dict strictly (fp16 values are cast to the net's fp32 on copy)."""
    try:
        net.load_state_dict(state)
    except RuntimeError as err:
        # torch's first line only names the module; the second says which keys or shapes.
        lines = [line.strip() for line in str(err).splitlines() if line.strip()]
        detail = lines[1] if len(lines) > 1 else lines[0] if lines else type(err).__name__
        raise CheckpointError(
            f"{file} does not fit this model config ({what} weights: {detail[:DETAIL_CHARS]})"
        ) from err


def load_depth_model(path: ModelName, device: torch.device | str = "cpu") -> LoadedModel:
    """Load the DepthNet of a selftof checkpoint (or `default`) in eval mode, in fp32."""
    ckpt = read_depth_checkpoint(path)
    net = build_depth_net(ckpt.config)
    load_state(net, ckpt.depth_state, ckpt.path, "DepthNet")
    net.eval().to(device)
    provenance = ckpt.data.get("provenance")
    return LoadedModel(
        net=net,
        config=ckpt.config,
        input_size=ckpt.input_size,
        path=ckpt.path,
        sha256=ckpt.sha256,
        step=int(ckpt.data.get("step", 0)),
        train_config=ckpt.data["config"],
        bundled=ckpt.manifest.name if ckpt.manifest is not None else None,
        weights_precision=ckpt.weights_precision,
        provenance=provenance if isinstance(provenance, dict) else {},
    )


@dataclass(frozen=True)
class LoadedPoseNet:
    """A PoseNet ready for inference, with where it came from."""

    net: PoseNet
    config: ModelConfig
    input_size: tuple[int, int]
    """(height, width) the model was trained at."""
    path: Path


def load_pose_net(path: ModelName, device: torch.device | str = "cpu") -> LoadedPoseNet | None:
    """Load the PoseNet of a training checkpoint or run directory in eval mode; None when the
    checkpoint holds no PoseNet weights (an exported DepthNet)."""
    file = resolve_model_file(path)
    data, config, pose_state = _parse_checkpoint(file, POSE_PREFIX)
    if not pose_state:
        return None
    net = build_pose_net(config)
    load_state(net, pose_state, file, "PoseNet")
    return LoadedPoseNet(net.eval().to(device), config, _input_size(data["config"]), file)


def init_model_config(path: ModelName) -> ModelConfig:
    """Return the ModelConfig of the checkpoint a fine-tuning run starts from.

    The file is memory-mapped, so a large training checkpoint is not read whole for its config
    (the bundled model is hashed first, so a damaged one says so).
    """
    file = resolve_model_file(path)
    data = load_checkpoint(file, mmap=True)
    return model_config(file, data.get("config"))


def init_pose_trained(file: Path) -> bool:
    """Return whether a resolved checkpoint file holds a PoseNet that was trained: not so for a
    DepthNet-only file, nor for a supervised run's (frozen as initialised). Memory-mapped, as
    `init_model_config` reads it."""
    data = load_checkpoint(file, mmap=True)
    if "pose_trained" in data:  # an export says so
        return bool(data["pose_trained"])
    cfg = data.get("config")
    supervised = isinstance(cfg, dict) and cfg.get("objective") == "supervised"
    has_pose = any(k.startswith(POSE_PREFIX) for k in data.get("model", {}))
    return has_pose and not supervised


@dataclass(frozen=True)
class InitReport:
    """What a training start took from its init checkpoint."""

    path: Path
    sha256: str
    pose: str
    """Where the PoseNet's weights came from: `checkpoint` (its own), `fresh` (random, as a new
    run's) or `from-depth` (`init_pose_from_depth`)."""

    def describe(self) -> str:
        """Return one line on where the weights came from."""
        pose = {
            "checkpoint": "PoseNet from the checkpoint",
            "fresh": "PoseNet freshly initialised (the file holds none)",
            "from-depth": "PoseNet encoders and fusion from the DepthNet's, pose decoder fresh",
        }[self.pose]
        return f"initialised from {self.path} (sha256 {self.sha256[:SHA_SHOWN]}): DepthNet, {pose}"


def load_init_weights(
    system: nn.Module, path: ModelName, pose_from_depth: bool = False
) -> InitReport:
    """Load a fine-tuning start into a training system (a module with `depth_net`, `pose_net`).

    A training checkpoint loads whole (DepthNet, PoseNet and anything else the system holds). A
    DepthNet-only file (an export, such as the bundled default model) loads the DepthNet; the
    PoseNet keeps the fresh initialisation a new run gives it, or with `pose_from_depth` takes
    the DepthNet's encoders (`init_pose_from_depth`).

    Fresh is the default because it measured at least as well (benchmarks/default_model.py,
    room 77 from a 56-step SelfToF*: abs_rel 0.1514 before; after 12 steps 0.1316 fresh vs
    0.1380 from the DepthNet, photometric 0.2451 vs 0.2448), and because the spread first
    convolution answers to the sum of the two frames only: the PoseNet starts blind to the
    motion it has to find, which a fine-tune of a few hundred steps can ill afford.
    """
    depth_net, pose_net = getattr(system, "depth_net", None), getattr(system, "pose_net", None)
    if not isinstance(depth_net, DepthNet) or not isinstance(pose_net, PoseNet):
        raise TypeError(f"{type(system).__name__} has no depth_net and pose_net")
    ckpt = read_depth_checkpoint(path)
    if ckpt.has_pose:
        state = _with_fresh_gate(system, ckpt.data["model"], DEPTH_PREFIX + GATE_PREFIX)
        load_state(system, state, ckpt.path, "training")
        return InitReport(ckpt.path, ckpt.sha256, "checkpoint")
    depth_state = _with_fresh_gate(depth_net, ckpt.depth_state, GATE_PREFIX)
    load_state(depth_net, depth_state, ckpt.path, "DepthNet")
    if not pose_from_depth:
        return InitReport(ckpt.path, ckpt.sha256, "fresh")
    init_pose_from_depth(pose_net, depth_net)
    return InitReport(ckpt.path, ckpt.sha256, "from-depth")


GATE_PREFIX = "decoder.gate."
"""The DepthNet's state-dict prefix of the blend base's gate (`DepthDecoder.gate`)."""


def _with_fresh_gate(
    net: nn.Module, state: Mapping[str, torch.Tensor], prefix: str
) -> Mapping[str, torch.Tensor]:
    """Return `state` with `net`'s own gate weights added when `net` has a blend gate (keys under
    `prefix`) and `state` has none: a `guided` or `bilinear` checkpoint then starts a blend run,
    its gate where the config's `residual_blend_start` puts it. Otherwise `state` unchanged."""
    own = {k: v for k, v in net.state_dict().items() if k.startswith(prefix)}
    if not own or any(k.startswith(prefix) for k in state):
        return state
    log.info("the init checkpoint has no blend gate: it starts at the config's share")
    return {**state, **own}


def _spread(
    source: Mapping[str, torch.Tensor], target: Mapping[str, torch.Tensor]
) -> dict[str, torch.Tensor]:
    """Return `source` shaped for `target`: a conv weight with n times the input channels gets
    the source's weights repeated n times and divided by n (Monodepth2's rule for a pose encoder
    over two stacked images), so n identical inputs give the source's response."""
    out: dict[str, torch.Tensor] = {}
    for key, want in target.items():
        have = source.get(key)
        if have is None:
            raise CheckpointError(f"the DepthNet has no {key} to initialise the PoseNet with")
        if have.shape == want.shape:
            out[key] = have.detach().clone()
            continue
        n = want.shape[1] // have.shape[1] if have.dim() == 4 and have.shape[1] else 0
        same_rest = (have.shape[0], *have.shape[2:]) == (want.shape[0], *want.shape[2:])
        if n < 2 or have.shape[1] * n != want.shape[1] or not same_rest:
            raise CheckpointError(
                f"cannot spread {key} of shape {tuple(have.shape)} over {tuple(want.shape)}"
            )
        out[key] = have.detach().repeat(1, n, 1, 1) / n
    return out


def init_pose_from_depth(pose_net: PoseNet, depth_net: DepthNet) -> None:
    """Initialise a PoseNet from a trained DepthNet (an option of `load_init_weights`).

    The RGB encoder takes the DepthNet's ResNet18 with its first convolution spread over the two
    stacked frames (weights repeated and halved: the paper's and Monodepth2's rule for ImageNet
    weights); the ToF encoder likewise takes the DepthNet's with its first (1x1) convolution
    spread over the two frames' zones; the fusion takes the DepthNet's fusion at the same
    (last, 512-channel) scale. The pose decoder keeps its fresh initialisation: the DepthNet has
    none to give, and its x0.01 output scale starts it near the identity motion.
    """
    _copy_spread(depth_net.encoder, pose_net.encoder)
    if pose_net.tof_encoder is not None and depth_net.tof_encoder is not None:
        _copy_spread(depth_net.tof_encoder, pose_net.tof_encoder)
    if pose_net.fusion is not None and len(depth_net.fusions):
        _copy_spread(depth_net.fusions[-1], pose_net.fusion)


def _copy_spread(source: nn.Module, target: nn.Module) -> None:
    """Load `source`'s state into `target`, spreading first convolutions where they differ."""
    target.load_state_dict(_spread(source.state_dict(), target.state_dict()))
