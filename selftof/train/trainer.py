"""The training loop: SelfToF / SelfToF* on ingested datasets, self-supervised or supervised.

Resumable exactly (weights, optimiser, step, RNG, and a data order that is a pure function of the
seed and the epoch), observable (progress callback, JSONL metrics, TensorBoard when installed,
per-epoch validation against ground truth when the dataset has it), and the same code under
`torchrun` (DistributedDataParallel, SyncBatchNorm, a distributed sampler, rank-0 checkpoints).
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import random
import signal
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from torch.utils.data import ConcatDataset, DataLoader, Dataset, DistributedSampler, Sampler

from selftof.config import from_dict, to_dict
from selftof.data.store import read_manifest
from selftof.device import autocast_dtype
from selftof.errors import UsageError
from selftof.evaluation.metrics import depth_metrics, mean_metrics
from selftof.evaluation.pose import pose_errors
from selftof.geometry.camera import scale_intrinsics
from selftof.io.checkpoint import load_checkpoint, save_checkpoint
from selftof.io.outputs import atomic_write_json
from selftof.models import MaskedBatchNorm2d, load_pretrained
from selftof.models.loading import (
    LAST_CHECKPOINT,
    MODEL_FILE,
    init_model_config,
    init_pose_from_depth,
    init_pose_trained,
    load_init_weights,
)
from selftof.models.predict import metric_depth
from selftof.train.augment import drop_zones, fixed_mask_generator, hflip_sample, photometric
from selftof.train.config import TrainConfig
from selftof.train.distributed import DistInfo, init_distributed, shutdown_distributed
from selftof.train.errors import TrainError
from selftof.train.metrics_log import MetricsLog
from selftof.train.selection import BestKeeper, SignalPoint
from selftof.train.system import SOURCE_OFFSETS, SelfToFSystem

__all__ = [
    "CHECKPOINT_KIND",
    "StepReport",
    "TrainError",
    "TrainSummary",
    "load_run_datasets",
    "load_train_config",
    "train",
]

log = logging.getLogger("selftof.train")

CHECKPOINT_KIND = "train"
DATASETS_FILE = "datasets.json"


@dataclass(frozen=True)
class StepReport:
    """What the loop tells its progress callback after each optimiser step."""

    step: int
    total_steps: int
    epoch: int
    losses: dict[str, float]
    steps_per_s: float


@dataclass(frozen=True)
class TrainSummary:
    """How a run ended."""

    run_dir: Path
    steps: int
    epochs_done: int
    interrupted: bool
    checkpoint: Path | None
    model_file: Path | None
    last_val: dict[str, float] | None
    tensorboard: bool
    seconds: float
    selection: dict[str, Any] | None = None
    """The ground-truth-free signals at the start, best and last validation
    (`BestKeeper.report`), and whether `model_file` holds the best weights; None when the run
    had no validation frames."""


class _Augmented(Dataset[dict[str, Any]]):
    """Wrap a triplet dataset with flips and zone drops drawn from (seed, epoch, index) alone, so
    the data a step sees does not depend on workers, ranks or interruptions."""

    def __init__(self, base: Dataset[dict[str, Any]], cfg: TrainConfig) -> None:
        self.base = base
        self.cfg = cfg

    def __len__(self) -> int:
        return len(self.base)  # type: ignore[arg-type]

    def __getitem__(self, key: tuple[int, int]) -> dict[str, Any]:
        """Return sample `index` augmented as for `epoch`; `key` is (epoch, index) (_Epochs)."""
        epoch, index = key
        sample = self.base[index]
        gen = torch.Generator().manual_seed(
            (self.cfg.seed * 1_000_003 + epoch) * 10_000_019 + index
        )
        if float(torch.rand((), generator=gen)) < self.cfg.hflip_p:
            sample = hflip_sample(sample)
        if self.cfg.photometric_aug > 0 and float(torch.rand((), generator=gen)) < (
            self.cfg.photometric_aug
        ):
            sample = photometric(sample, gen)
        if self.cfg.drop_mask == "fixed":
            gen = fixed_mask_generator(self.cfg.seed, index)
        return drop_zones(sample, self.cfg.drop_rate, gen)


class _Epochs(Sampler[tuple[int, int]]):
    """The (epoch, index) keys of every remaining step of a run, epoch after epoch, in the order
    the DistributedSampler gives each epoch: one DataLoader (one set of worker processes) serves
    the whole run, where a loader per epoch paid the workers' start-up every epoch (4 s beside
    1.4 s steps, on 3-step epochs, measured on this machine)."""

    def __init__(
        self,
        sampler: DistributedSampler[Any],
        first_epoch: int,
        skip_steps: int,
        steps_per_epoch: int,
        per_rank_batch: int,
        epochs: int,
    ) -> None:
        self.sampler = sampler
        self.first_epoch = first_epoch
        self.skip = skip_steps * per_rank_batch
        self.per_epoch = steps_per_epoch * per_rank_batch
        self.epochs = epochs

    def __iter__(self) -> Iterator[tuple[int, int]]:
        for epoch in range(self.first_epoch, self.first_epoch + self.epochs):
            self.sampler.set_epoch(epoch)
            order: list[int] = list(iter(self.sampler))[: self.per_epoch]
            start = self.skip if epoch == self.first_epoch else 0
            yield from ((epoch, index) for index in order[start:])

    def __len__(self) -> int:
        return max(0, self.epochs * self.per_epoch - self.skip)


DatasetSource = Path | Dataset[dict[str, Any]]
"""A dataset folder written by ingest, or (for benchmarks and tests) a ready Dataset whose items
follow the same sample layout; a ready Dataset serves the training split only."""


def _open_datasets(
    sources: Sequence[DatasetSource], split: str, samples: str = "triplets", poses: bool = False
) -> Dataset[dict[str, Any]] | None:
    from selftof.data.dataset import TripletDataset

    parts: list[Dataset[dict[str, Any]]] = []
    for source in sources:
        if isinstance(source, Dataset):
            if split == "train":
                parts.append(source)
        else:
            parts.append(TripletDataset(source, split=split, samples=samples, poses=poses))
    parts = [p for p in parts if len(p) > 0]  # type: ignore[arg-type]
    if not parts:
        return None
    return parts[0] if len(parts) == 1 else ConcatDataset(parts)


def _require_ground_truth(train_set: Dataset[dict[str, Any]]) -> None:
    """Raise unless every part of the training set has ground-truth depth (supervised runs)."""
    parts = train_set.datasets if isinstance(train_set, ConcatDataset) else [train_set]
    for part in parts:
        has_gt = getattr(part, "has_gt", None)
        if has_gt is None:  # a ready Dataset: look at an item
            has_gt = "gt_depth_m" in part[0]
        if not has_gt:
            raise _no_ground_truth(getattr(part, "root", type(part).__name__))


def _no_ground_truth(name: object) -> TrainError:
    return TrainError(
        f"{name} has no ground-truth depth, which objective=supervised trains on; "
        "train it self-supervised, or ingest a session with ground truth (simulated)"
    )


def _match_init_head(system: SelfToFSystem, init_head: str, head: str) -> None:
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


def _convert_sync_batchnorm(module: nn.Module) -> nn.Module:
    """Turn plain BatchNorm2d into SyncBatchNorm; leave the ToF encoder's masked BatchNorm alone
    (its statistics must come from valid zones only, which SyncBatchNorm does not know)."""
    for name, child in module.named_children():
        if isinstance(child, MaskedBatchNorm2d):
            continue
        if type(child) is nn.BatchNorm2d:
            sync = nn.SyncBatchNorm(
                child.num_features,
                child.eps,
                child.momentum,
                child.affine,
                child.track_running_stats,
            )
            if child.affine:
                with torch.no_grad():
                    sync.weight.copy_(child.weight)
                    sync.bias.copy_(child.bias)
            if child.track_running_stats:
                assert child.running_mean is not None and child.running_var is not None
                sync.running_mean = child.running_mean
                sync.running_var = child.running_var
                sync.num_batches_tracked = child.num_batches_tracked
            setattr(module, name, sync)
        else:
            _convert_sync_batchnorm(child)
    return module


def _lr_at(cfg: TrainConfig, step: int, total_steps: int) -> float:
    optim = cfg.optim
    lr = optim.lr if step < optim.drop_at * total_steps else optim.lr_final
    if optim.warmup_steps > 0 and step < optim.warmup_steps:
        lr *= (step + 1) / optim.warmup_steps
    return lr


EPOCH_SAVE_MIN_S = 60.0
"""An epoch end saves a checkpoint only when the last save is at least this old: on a small
dataset (a few steps an epoch) a save per epoch, optimiser state included, cost more than the
steps. Periodic saves (save_every_steps), the end of the run and Ctrl-C always save."""


def _param_groups(system: SelfToFSystem) -> list[dict[str, Any]]:
    """The optimiser's two groups, `depth` (the DepthNet) and `pose` (the rest), each with its
    own learning rate; frozen parameters (the PoseNet of a supervised run) stay out."""
    depth_ids = {id(p) for p in system.depth_net.parameters()}
    trainable = [p for p in system.parameters() if p.requires_grad]
    groups = [
        {"name": "depth", "params": [p for p in trainable if id(p) in depth_ids]},
        {"name": "pose", "params": [p for p in trainable if id(p) not in depth_ids]},
    ]
    return [g for g in groups if g["params"]]


def _group_lr_scale(cfg: TrainConfig, group: str, step: int) -> float:
    """The share of the schedule's learning rate a parameter group gets at `step` (0-based)."""
    if group != "depth":
        return 1.0
    if step < cfg.optim.freeze_depth_steps:
        return 0.0
    return cfg.optim.depth_lr_scale


def _to_device(
    batch: dict[str, Any], device: torch.device, size: tuple[int, int], channels_last: bool
) -> dict[str, Any]:
    """Move a batch to the device and resize it to the model input size if it differs."""
    out = {
        k: (v.to(device, non_blocking=True) if torch.is_tensor(v) else v) for k, v in batch.items()
    }
    images = out["images"]
    b, n, c, h, w = images.shape
    if (h, w) != size:
        flat = images.reshape(b * n, c, h, w)
        flat = F.interpolate(flat, size=size, mode="bilinear", align_corners=False, antialias=True)
        out["images"] = flat.reshape(b, n, c, *size)
        out["K"] = scale_intrinsics(out["K"], size[1] / w, size[0] / h)
        if "gt_depth_m" in out:
            out["gt_depth_m"] = F.interpolate(out["gt_depth_m"], size=size, mode="nearest")
    if channels_last:
        b, n, c, h, w = out["images"].shape
        flat = out["images"].reshape(b * n, c, h, w).contiguous(memory_format=torch.channels_last)
        out["images"] = flat.reshape(b, n, c, h, w)
    return out


def _rng_state() -> dict[str, Any]:
    np_state: tuple[Any, ...] = tuple(np.random.get_state())
    return {
        "torch": torch.get_rng_state(),
        "python": list(random.getstate()[1]),
        "python_pos": random.getstate()[2],
        "numpy_keys": torch.from_numpy(np.asarray(np_state[1], dtype=np.int64)),
        "numpy_pos": int(np_state[2]),
    }


def _set_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    random.setstate((3, tuple(state["python"]), state["python_pos"]))
    keys = state["numpy_keys"].numpy().astype(np.uint32)
    np.random.set_state(("MT19937", keys, state["numpy_pos"], 0, 0.0))


def _seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % (2**32))
    torch.manual_seed(seed)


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


class _StopFlag:
    """Turn SIGINT/SIGTERM into a request to save and stop after the current step."""

    def __init__(self) -> None:
        self.requested = False
        self._previous: dict[int, Any] = {}

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.requested:  # a second signal: stop at once
            raise KeyboardInterrupt
        self.requested = True
        log.warning("signal %d: saving a checkpoint and stopping after this step", signum)

    def __enter__(self) -> _StopFlag:
        for sig in (signal.SIGINT, signal.SIGTERM):
            # Outside the main thread signals cannot be caught: leave them alone.
            with contextlib.suppress(ValueError):
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


def _validate(
    system: SelfToFSystem,
    loader: DataLoader[dict[str, Any]],
    cfg: TrainConfig,
    device: torch.device,
    autocast: torch.dtype | None,
) -> dict[str, float] | None:
    """Evaluate the MMS-scaled depth of the target frames against ground truth (scale-aware);
    for supervised_pose, the PoseNet's relative poses against the true ones."""
    if cfg.objective == "supervised_pose":
        return _validate_pose(system, loader, cfg, device, autocast)
    rows: list[dict[str, float] | None] = []
    system.eval()
    with torch.no_grad():
        for batch in loader:
            if "gt_depth_m" not in batch:
                return None
            batch = _to_device(batch, device, (cfg.height, cfg.width), False)
            mid = batch["images"].shape[1] // 2  # triplets or single frames
            target = batch["images"][:, mid]
            zones = batch["tof_depth_m"][:, mid : mid + 1]
            valid = batch["tof_valid"][:, mid : mid + 1]
            with torch.autocast(
                device.type, dtype=autocast or torch.float32, enabled=bool(autocast)
            ):
                depth_m, _, _ = metric_depth(system.depth_net, target, zones, valid)
            gt = batch["gt_depth_m"].float().cpu().numpy()
            pred = depth_m.float().cpu().numpy()
            rows.extend(depth_metrics(p[0], g[0]) for p, g in zip(pred, gt, strict=True))
            if cfg.val_max_frames and len(rows) >= cfg.val_max_frames:
                break
    system.train()
    if not any(r is not None for r in rows):
        return None
    return mean_metrics(rows)


def _validate_pose(
    system: SelfToFSystem,
    loader: DataLoader[dict[str, Any]],
    cfg: TrainConfig,
    device: torch.device,
    autocast: torch.dtype | None,
) -> dict[str, float] | None:
    """Score both source pairs of the validation triplets: rotation and translation direction
    errors in degrees (selftof.evaluation.pose), translation error in metres."""
    preds: list[np.ndarray] = []
    truths: list[np.ndarray] = []
    system.eval()
    with torch.no_grad():
        for batch in loader:
            world_T_cam = batch["world_T_cam"].double()
            batch = _to_device(batch, device, (cfg.height, cfg.width), False)
            zones, valid = batch["tof_depth_m"].unsqueeze(2), batch["tof_valid"].unsqueeze(2)
            with torch.autocast(
                device.type, dtype=autocast or torch.float32, enabled=bool(autocast)
            ):
                poses = system.source_poses(batch["images"], zones, valid)
            for off, pred in zip(SOURCE_OFFSETS, poses, strict=True):
                preds.append(pred.double().cpu().numpy())
                truths.append(
                    (torch.linalg.inv(world_T_cam[:, 1 + off]) @ world_T_cam[:, 1]).numpy()
                )
            if cfg.val_max_frames and 2 * sum(len(p) for p in preds) >= cfg.val_max_frames:
                break
    system.train()
    pred_T, gt_T = np.concatenate(preds), np.concatenate(truths)
    known = np.isfinite(gt_T).reshape(len(gt_T), -1).all(axis=1)
    summary = pose_errors(pred_T[known], gt_T[known]).summary() if known.any() else None
    if summary is None:
        return None
    error_m = np.linalg.norm(pred_T[known, :3, 3] - gt_T[known, :3, 3], axis=1)
    return {**summary, "translation_m": float(np.mean(error_m)), "count": float(known.sum())}


def _final_validation(
    system: SelfToFSystem,
    val_loader: DataLoader[dict[str, Any]] | None,
    cfg: TrainConfig,
    device: torch.device,
    autocast: torch.dtype | None,
    keeper: BestKeeper | None,
    last_val: dict[str, float] | None,
    step: int,
) -> dict[str, float] | None:
    """Validate once more at the end when no validation has run yet, and measure the signals
    when the last measurement is older than the last step (a run keeping its best weights)."""
    if val_loader is None:
        return last_val
    measured = keeper is not None and keeper.points and keeper.points[-1].step == step
    if keeper is not None and not measured:
        last_val = _validate(system, val_loader, cfg, device, autocast)
        return {**(last_val or {}), **_signal_values(keeper.measure(step))}
    if last_val is None:
        return _validate(system, val_loader, cfg, device, autocast)
    return last_val


def _signal_values(point: SignalPoint) -> dict[str, float]:
    """The measurable ground-truth-free signals of a point, for the metrics log."""
    values = {
        "holdout_abs_rel": point.holdout_abs_rel,
        "holdout_mae_m": point.holdout_mae_m,
        "photometric_val": point.photometric,
    }
    return {k: v for k, v in values.items() if v is not None}


def train(
    datasets: Sequence[DatasetSource],
    run_dir: Path,
    cfg: TrainConfig,
    resume: bool = False,
    init: Path | None = None,
    progress: Callable[[StepReport], None] | None = None,
) -> TrainSummary:
    """Train on `datasets` into `run_dir`; return how the run ended.

    `resume` continues the run in `run_dir` from its last checkpoint (its saved config wins);
    `init` starts from another checkpoint's weights (fine-tuning). Call it the same way in every
    process of a `torchrun` launch.
    """
    start_time = time.monotonic()
    dist = init_distributed(cfg.device)
    try:
        return _train(datasets, run_dir, cfg, resume, init, progress, dist, start_time)
    finally:
        shutdown_distributed()


def _train(
    datasets: Sequence[DatasetSource],
    run_dir: Path,
    cfg: TrainConfig,
    resume: bool,
    init: Path | None,
    progress: Callable[[StepReport], None] | None,
    dist: DistInfo,
    start_time: float,
) -> TrainSummary:
    device = dist.device
    if cfg.batch_size % dist.world_size:
        raise UsageError(
            f"batch size {cfg.batch_size} does not split over {dist.world_size} processes"
        )
    per_rank_batch = cfg.batch_size // dist.world_size
    samples = cfg.sample_kind
    poses = cfg.objective == "supervised_pose"
    for source in datasets:
        # Say what is missing before the dataset does.
        if not isinstance(source, Path):
            continue
        manifest = read_manifest(source)
        if samples == "frames" and not manifest.get("has_gt"):
            raise _no_ground_truth(source)
        if poses and not manifest.get("has_pose"):
            raise TrainError(
                f"{source} has no ground-truth poses, which objective=supervised_pose trains "
                "on; ingest a session with a pose topic (simulated sessions have one)"
            )
    train_set = _open_datasets(datasets, "train", samples, poses)
    if train_set is None:
        raise TrainError(f"the datasets hold no training {samples}")
    if cfg.objective == "supervised":
        _require_ground_truth(train_set)
    val_set = _open_datasets(datasets, "val", samples, poses)
    if len(train_set) < cfg.batch_size:  # type: ignore[arg-type]
        raise TrainError(
            f"{len(train_set)} training {samples} are fewer than one batch of "  # type: ignore[arg-type]
            f"{cfg.batch_size}; lower --batch-size or ingest more"
        )

    _seed_everything(cfg.seed)
    system = SelfToFSystem(cfg.model, cfg.loss, cfg.objective)
    if cfg.pretrained and not resume and init is None:
        load_pretrained(system.depth_net, cfg.pretrained)
        load_pretrained(system.pose_net, cfg.pretrained)
    step = 0
    epoch = 0
    state: dict[str, Any] | None = None
    last_path = run_dir / LAST_CHECKPOINT
    if resume:
        state = load_checkpoint(last_path)
        system.load_state_dict(state["model"])
        step, epoch = int(state["step"]), int(state["epoch"])
    elif init is not None:
        # A training checkpoint, or a DepthNet-only export such as the bundled `default`.
        log.info("%s", load_init_weights(system, init).describe())
        _match_init_head(system, init_model_config(init).head, cfg.model.head)
        if cfg.objective == "supervised_pose" and not init_pose_trained(init):
            # An untrained PoseNet learns its poses faster from the trained DepthNet's features.
            init_pose_from_depth(system.pose_net, system.depth_net)
            log.info("PoseNet encoders and fusion from the DepthNet's, pose decoder fresh")
    system.to(device)
    if cfg.channels_last:
        system.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
    if dist.distributed and device.type == "cuda":
        # PyTorch's SyncBatchNorm runs on GPUs only; CPU (gloo) runs keep per-process statistics.
        _convert_sync_batchnorm(system)
    model: nn.Module = system
    if dist.distributed:
        model = nn.parallel.DistributedDataParallel(
            system, device_ids=[device.index] if device.type == "cuda" else None
        )
    optimizer = torch.optim.Adam(
        _param_groups(system),
        lr=cfg.optim.lr,
        betas=cfg.optim.betas,
        weight_decay=cfg.optim.weight_decay,
    )
    autocast = autocast_dtype(cfg.precision, device)
    scaler = torch.amp.GradScaler(device.type, enabled=autocast is torch.float16)
    if state is not None:
        try:
            optimizer.load_state_dict(state["optimizer"])
        except ValueError as exc:
            raise TrainError(
                f"cannot resume {last_path}: its optimiser state does not fit this selftof's "
                f"({exc}); start a new run from its weights with --init {last_path}"
            ) from exc
        if state.get("scaler"):
            scaler.load_state_dict(state["scaler"])
        _set_rng_state(state["rng"])

    augmented = _Augmented(train_set, cfg)
    sampler: DistributedSampler[dict[str, Any]] = DistributedSampler(
        augmented,
        num_replicas=dist.world_size,
        rank=dist.rank,
        shuffle=True,
        seed=cfg.seed,
        drop_last=True,
    )
    steps_per_epoch = len(sampler) // per_rank_batch
    total_steps = steps_per_epoch * cfg.epochs
    if cfg.max_steps:
        total_steps = min(total_steps, cfg.max_steps)
    loader_kwargs: dict[str, Any] = {
        "batch_size": per_rank_batch,
        "num_workers": cfg.num_workers,
        "pin_memory": device.type == "cuda",
        "drop_last": True,
    }
    if cfg.num_workers > 0:
        loader_kwargs["persistent_workers"] = False
        loader_kwargs["prefetch_factor"] = 4
    val_loader = (
        DataLoader(val_set, batch_size=per_rank_batch, shuffle=False, num_workers=0)
        if val_set is not None and dist.is_main
        else None
    )

    if dist.is_main:
        run_dir.mkdir(parents=True, exist_ok=True)
        if not resume:
            atomic_write_json(run_dir / "config.json", to_dict(cfg))
            atomic_write_json(
                run_dir / DATASETS_FILE,
                {"datasets": [str(p) for p in datasets if isinstance(p, Path)]},
            )
    metrics = MetricsLog(run_dir) if dist.is_main else None
    keeper: BestKeeper | None = None
    if val_loader is not None and cfg.objective != "supervised_pose":
        keep = cfg.keep_best == "on" or (cfg.keep_best == "auto" and init is not None)
        keeper = BestKeeper(
            system,
            val_loader,
            lambda b: _to_device(b, device, (cfg.height, cfg.width), False),
            cfg.val_max_frames,
            autocast,
            keep=keep,
        )
        if not resume and (keep or init is not None):
            start = keeper.measure(step)
            if metrics is not None:
                metrics.write("signal", step, epoch, _signal_values(start))
    last_val_step = step

    def save(epoch_now: int) -> Path | None:
        if not dist.is_main:
            return None
        return save_checkpoint(
            last_path,
            {
                "kind": CHECKPOINT_KIND,
                "config": to_dict(cfg),
                "model": system.state_dict(),
                "optimizer": optimizer.state_dict(),
                "scaler": scaler.state_dict() if scaler.is_enabled() else {},
                "rng": _rng_state(),
                "step": step,
                "epoch": epoch_now,
                "datasets": [str(p) for p in datasets if isinstance(p, Path)],
            },
        )

    interrupted = False
    saved: Path | None = last_path if resume else None
    saved_step = step if resume else -1
    last_val: dict[str, float] | None = None
    window_start = time.monotonic()
    window_steps = 0
    sums: dict[str, float] = {}

    last_save_s = time.monotonic() if resume else -math.inf

    def save_now() -> None:
        nonlocal saved, saved_step, last_save_s
        last_save_s = time.monotonic()
        if saved_step != step:
            saved = save(epoch) or saved
            saved_step = step

    epochs_left = -(-total_steps // steps_per_epoch) - epoch if steps_per_epoch else 0
    keys = _Epochs(
        sampler, epoch, step - epoch * steps_per_epoch, steps_per_epoch, per_rank_batch, epochs_left
    )
    loader = DataLoader(augmented, sampler=keys, **loader_kwargs)
    try:
        with _StopFlag() as stop:
            if step < total_steps:
                for batch in loader:
                    batch = _to_device(batch, device, (cfg.height, cfg.width), cfg.channels_last)
                    lr = _lr_at(cfg, step, total_steps)
                    for group in optimizer.param_groups:
                        group["lr"] = lr * _group_lr_scale(cfg, group["name"], step)
                    with torch.autocast(
                        device.type, dtype=autocast or torch.float32, enabled=autocast is not None
                    ):
                        losses = model(batch)
                    total = losses["total"]
                    if not torch.isfinite(total.detach()):
                        where = f"; the last good checkpoint is {saved}" if saved else ""
                        raise TrainError(
                            f"the loss became {float(total.detach())} at step {step + 1}{where}. "
                            "Check the data (NaN zones, blank images) or lower the learning rate"
                        )
                    optimizer.zero_grad(set_to_none=True)
                    scaler.scale(total).backward()
                    scaler.step(optimizer)
                    scaler.update()
                    step += 1
                    window_steps += 1
                    values = {k: float(v.detach()) for k, v in losses.items()}
                    for k, v in values.items():
                        sums[k] = sums.get(k, 0.0) + v
                    rate = window_steps / max(time.monotonic() - window_start, 1e-9)
                    if progress is not None and dist.is_main:
                        progress(StepReport(step, total_steps, epoch, values, rate))
                    if metrics is not None and step % cfg.log_every_steps == 0:
                        metrics.write(
                            "step", step, epoch, {**values, "lr": lr, "steps_per_s": rate}
                        )
                    if cfg.save_every_steps and step % cfg.save_every_steps == 0:
                        save_now()
                    if stop.requested:
                        interrupted = True
                    if step - epoch * steps_per_epoch >= steps_per_epoch:
                        epoch += 1
                        if metrics is not None:
                            n = max(window_steps, 1)
                            means = {k: v / n for k, v in sums.items()}
                            metrics.write("epoch", step, epoch, means)
                        sums.clear()
                        window_start, window_steps = time.monotonic(), 0
                        due = step - last_val_step >= cfg.val_every_steps
                        if val_loader is not None and due:
                            last_val_step = step
                            last_val = _validate(system, val_loader, cfg, device, autocast)
                            if keeper is not None:
                                signals = _signal_values(keeper.measure(step))
                                last_val = {**(last_val or {}), **signals}
                            if last_val is not None and metrics is not None:
                                metrics.write("val", step, epoch, last_val)
                        if time.monotonic() - last_save_s >= EPOCH_SAVE_MIN_S:
                            save_now()
                    if interrupted or step >= total_steps:
                        break
            save_now()
            if dist.is_main and not interrupted:
                last_val = _final_validation(
                    system, val_loader, cfg, device, autocast, keeper, last_val, step
                )
                if last_val is not None and metrics is not None and keeper is not None:
                    metrics.write("val", step, epoch, last_val)
    finally:
        if metrics is not None:
            metrics.close()
    model_file: Path | None = None
    if dist.is_main and not interrupted:
        best = keeper.best_state() if keeper is not None else None
        chosen = keeper.best if keeper is not None and best is not None else None
        record: dict[str, Any] = {
            "kind": "model",
            "config": to_dict(cfg),
            "model": best if best is not None else system.state_dict(),
            "step": chosen.step if chosen is not None else step,
            "epoch": epoch,
        }
        if keeper is not None and keeper.report() is not None:
            record["selection"] = keeper.report()
        model_file = save_checkpoint(run_dir / MODEL_FILE, record)
    return TrainSummary(
        run_dir=run_dir,
        steps=step,
        epochs_done=epoch,
        interrupted=interrupted,
        checkpoint=saved,
        model_file=model_file,
        last_val=last_val,
        tensorboard=bool(metrics and metrics.tensorboard),
        seconds=time.monotonic() - start_time,
        selection=keeper.report() if keeper is not None else None,
    )
