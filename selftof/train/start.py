"""How a training run starts: its settings (a new run, a resumed one or a fine-tune from
`--init`) and its first weights.

`plan_run` turns what a user asked for into a `RunStart` (the command line calls it and prints
what it says); `start_weights` gives the system the weights the run starts from.
"""

from __future__ import annotations

import dataclasses
import json
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from selftof.config import apply_overrides, from_dict, parse_size
from selftof.device import resolve_device
from selftof.errors import UsageError
from selftof.io.checkpoint import load_checkpoint
from selftof.io.outputs import check_output
from selftof.models import load_pretrained
from selftof.models.loading import (
    RUN_OUTPUT,
    init_model_config,
    init_pose_from_depth,
    init_pose_trained,
    load_init_weights,
    resolve_model_file,
)
from selftof.train.config import TrainConfig, finetune_settings, train_preset
from selftof.train.system import SelfToFSystem

__all__ = [
    "DATASETS_FILE",
    "RunStart",
    "check_settings",
    "load_run_datasets",
    "load_train_config",
    "match_init_head",
    "plan_run",
    "start_weights",
]

log = logging.getLogger("selftof.train")

DATASETS_FILE = "datasets.json"
"""The dataset folders a run was started on, in its run directory."""


@dataclass(frozen=True)
class RunStart:
    """A training run as settled before it starts."""

    cfg: TrainConfig
    run_dir: Path
    datasets: tuple[Path, ...]
    resume: bool
    """Continue the run in `run_dir` from its last checkpoint."""
    init_file: Path | None
    """The checkpoint a fine-tune starts from (resolved), None otherwise."""
    inputs: tuple[Any, ...]
    """What the run reads, which its directory must never be or lie in."""
    finetune: tuple[str, ...] = ()
    """The fine-tuning settings an `--init` run got (`key=value`), the user's own left alone."""
    pose_trained: bool = False
    """Whether the init checkpoint's PoseNet was trained (which fine-tuning settings apply)."""


def load_run_datasets(run_dir: Path) -> list[Path]:
    """Return the dataset folders a run was started on (for `--resume` without datasets)."""
    path = run_dir / DATASETS_FILE
    if not path.is_file():
        raise UsageError(f"{run_dir} does not list its datasets; give them on the command line")
    return [Path(p) for p in json.loads(path.read_text())["datasets"]]


def load_train_config(run_dir: Path) -> TrainConfig:
    """Read the resolved config of an existing run directory."""
    path = run_dir / "config.json"
    if not path.is_file():
        raise UsageError(f"{run_dir} is not a selftof run directory (no config.json)")
    return from_dict(TrainConfig, json.loads(path.read_text()))


def check_settings(cfg: TrainConfig) -> None:
    """Refuse run settings the trainer cannot use, however given (options or --set): a device
    that does not exist, negative workers, steps or seed."""
    for key in ("num_workers", "max_steps", "save_every_steps", "seed"):
        if getattr(cfg, key) < 0:
            raise UsageError(f"{key} must not be negative, got {getattr(cfg, key)}")
    if cfg.device not in (None, "auto"):
        resolve_device(cfg.device)


def _changes(options: Mapping[str, Any], size: str | None) -> dict[str, Any]:
    """Return the config fields the options set (None: not given)."""
    changes: dict[str, Any] = {}
    if options.get("max_steps") is not None and options.get("epochs") is None:
        # A step needs at least one sample: max_steps epochs always reach max_steps, so the
        # steps asked for are the steps trained (a short session has epochs of a step or two);
        # validation stays about 20 times a run, as 20 epochs gave.
        options = {**options, "epochs": options["max_steps"]}
        changes["val_every_steps"] = max(1, options["max_steps"] // 20)
    changes.update({key: value for key, value in options.items() if value is not None})
    if size:
        changes["width"], changes["height"] = parse_size(size)
    return changes


def plan_run(
    datasets: Sequence[Path],
    run_dir: Path | None,
    *,
    preset: str = "paper",
    variant: str = "selftof",
    options: Mapping[str, Any] | None = None,
    lr: float | None = None,
    size: str | None = None,
    overrides: Sequence[str] = (),
    init: str | None = None,
    resume: Path | None = None,
    force: bool = False,
) -> RunStart:
    """Settle a run from what the user gave: the config, directory, datasets and start.

    `options`: TrainConfig fields by name (None: not given); `max_steps` alone sets as many
    epochs (each has a step at least) and validation every twentieth of the steps. A resumed
    run keeps its saved config (the options apply, its seed stays) and datasets unless given;
    a new one takes the preset and variant, and `--init`'s model config. `overrides` are
    `--set KEY=VALUE` texts, applied last. A new run's directory must be free for it
    (`selftof.io.outputs.check_output`, `force`), and a fine-tune gets the fine-tuning settings
    (`finetune_settings`) the user did not set.
    """
    changes = _changes(options or {}, size)
    if resume is not None:
        if run_dir is not None and run_dir.resolve() != resume.resolve():
            raise UsageError("--resume continues in its own run directory; drop -o")
        run_dir = resume
        cfg = load_train_config(resume)
        cfg = dataclasses.replace(cfg, **{k: v for k, v in changes.items() if k != "seed"})
        if not datasets:
            datasets = tuple(load_run_datasets(resume))
    else:
        if run_dir is None:
            raise UsageError("give the run directory with -o RUN_DIR (or --resume RUN_DIR)")
        if not datasets:
            raise UsageError("give at least one DATASET folder written by `selftof ingest`")
        cfg = train_preset(preset, variant)
        if lr is not None:
            cfg = dataclasses.replace(cfg, optim=dataclasses.replace(cfg.optim, lr=lr))
        cfg = dataclasses.replace(cfg, **changes)
        if init is not None:
            cfg = dataclasses.replace(cfg, model=init_model_config(init))
    cfg = apply_overrides(cfg, list(overrides))
    check_settings(cfg)
    if cfg.pose_source == "aligned" and init is None and resume is None:
        raise UsageError(
            "pose_source=aligned aligns each triplet on the depth of the model the run starts "
            "from: give --init (e.g. --init default)"
        )
    init_file = resolve_model_file(init) if init is not None else None
    inputs = (*datasets, init_file, cfg.pretrained if cfg.pretrained != "imagenet" else None)
    if resume is None:
        check_output(run_dir, RUN_OUTPUT, inputs=inputs, force=force)
    applied: list[str] = []
    pose_trained = False
    if init_file is not None and resume is None:
        user_keys = {o.partition("=")[0].strip() for o in overrides}
        pose_trained = init_pose_trained(init_file)
        cfg, applied = finetune_settings(cfg, user_keys, pose_trained)
    return RunStart(
        cfg,
        run_dir,
        tuple(datasets),
        resume is not None,
        init_file,
        inputs,
        tuple(applied),
        pose_trained,
    )


def start_weights(
    system: SelfToFSystem, cfg: TrainConfig, last_path: Path, resume: bool, init: Path | None
) -> dict[str, Any] | None:
    """Give a new system its first weights; return the checkpoint a resumed run continues.

    A new run takes `cfg.pretrained` (ImageNet by default) for both nets. A resumed one takes
    its last checkpoint whole. A fine-tune takes `init` (a training checkpoint, or a
    DepthNet-only export such as the bundled `default`, whose PoseNet then starts fresh), its
    residual head kept at its base (`match_init_head`); a supervised_pose run on an untrained
    PoseNet starts it from the DepthNet's encoders (`init_pose_from_depth`) unless
    `cfg.pose_init` is fresh.
    """
    if cfg.pretrained and not resume and init is None:
        load_pretrained(system.depth_net, cfg.pretrained)
        load_pretrained(system.pose_net, cfg.pretrained)
    if resume:
        state = load_checkpoint(last_path)
        system.load_state_dict(state["model"])
        return state
    if init is not None:
        log.info("%s", load_init_weights(system, init).describe())
        match_init_head(system, init_model_config(init).head, cfg.model.head)
        if (
            cfg.objective == "supervised_pose"
            and cfg.pose_init == "depth"
            and not init_pose_trained(init)
        ):
            # An untrained PoseNet learns its poses faster from the trained DepthNet's features.
            init_pose_from_depth(system.pose_net, system.depth_net)
            log.info("PoseNet encoders and fusion from the DepthNet's, pose decoder fresh")
    return None


def match_init_head(system: SelfToFSystem, init_head: str, head: str) -> None:
    """Keep a residual run's start at its base when its init checkpoint has the other head.

    The weights load whole either way (the heads share their parameters); the last conv of an
    absolute head predicts sigmoid logits, not a log-depth correction, so a residual run zeroes
    it again. A residual checkpoint into an absolute run keeps its weights, with a warning.
    """
    if init_head == head:
        return
    if head == "residual":
        system.depth_net.start_at_base()
        log.warning(
            "the init checkpoint has the %s head: the residual head starts at zero", init_head
        )
    else:
        log.warning("the init checkpoint has the %s head, this run the %s head", init_head, head)
