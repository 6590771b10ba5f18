"""Load a trained DepthNet (and its config) from a checkpoint or a run directory."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from selftof.config import from_dict
from selftof.errors import CheckpointError, SelftofError
from selftof.io.checkpoint import file_sha256, load_checkpoint
from selftof.models.config import ModelConfig
from selftof.models.depth_net import DepthNet, build_depth_net

__all__ = ["LoadedModel", "load_depth_model", "resolve_model_file"]

MODEL_FILE = "model.pt"
"""The final weights a training run writes into its run directory."""
LAST_CHECKPOINT = Path("checkpoints") / "last.pt"
"""The training state a run keeps up to date (resumable)."""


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


def resolve_model_file(path: str | Path) -> Path:
    """Return the checkpoint a path names: the file itself, or a run directory's `model.pt`,
    else its `checkpoints/last.pt`."""
    path = Path(path)
    if path.is_dir():
        for candidate in (path / MODEL_FILE, path / LAST_CHECKPOINT):
            if candidate.is_file():
                return candidate
        raise CheckpointError(f"{path} holds neither {MODEL_FILE} nor {LAST_CHECKPOINT}")
    if not path.exists():
        raise CheckpointError(f"checkpoint {path} does not exist")
    return path


def load_depth_model(path: str | Path, device: torch.device | str = "cpu") -> LoadedModel:
    """Load the DepthNet of a selftof checkpoint (training state or final model) in eval mode."""
    file = resolve_model_file(path)
    data = load_checkpoint(file)
    config = data.get("config")
    state = data.get("model")
    if not isinstance(config, dict) or not isinstance(state, dict) or "model" not in config:
        raise CheckpointError(f"{file} holds no model config and weights")
    try:
        model_cfg = from_dict(ModelConfig, config["model"], "checkpoint model config")
    except SelftofError as err:
        raise CheckpointError(f"{file}: {err}") from err
    net = build_depth_net(model_cfg)
    prefix = "depth_net."
    depth_state = {k[len(prefix) :]: v for k, v in state.items() if k.startswith(prefix)}
    try:
        net.load_state_dict(depth_state)
    except RuntimeError as err:
        raise CheckpointError(
            f"{file}: weights do not fit the saved config ({str(err).splitlines()[0]})"
        ) from err
    net.eval().to(device)
    return LoadedModel(
        net=net,
        config=model_cfg,
        input_size=(int(config.get("height", 256)), int(config.get("width", 256))),
        path=file,
        sha256=file_sha256(file),
        step=int(data.get("step", 0)),
        train_config=config,
    )
