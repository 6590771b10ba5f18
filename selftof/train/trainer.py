"""The training loop: SelfToF / SelfToF* on ingested datasets, self-supervised or supervised.

Resumable exactly (weights, optimiser, step, RNG, and a data order that is a pure function of the
seed and the epoch), observable (progress callback, JSONL metrics, TensorBoard when installed,
per-epoch validation against ground truth when the dataset has it), and the same code under
`torchrun` (DistributedDataParallel, SyncBatchNorm, a distributed sampler, rank-0 checkpoints).

`_Trainer` is the loop in small methods on a `_Run` record (nerfstudio's shape): setup (data,
system, optimiser, loaders), `step`, `end_epoch`, `save`, and `finish` (the model file). How a
run starts (settings, first weights) is `selftof.train.start`'s; the data it feeds on is
`selftof.train.batches`', its validation `selftof.train.validation`'s.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np
import numpy.typing as npt
import torch
from torch import nn
from torch.utils.data import DataLoader, Dataset, DistributedSampler, Subset

from selftof.config import to_dict
from selftof.device import autocast_dtype
from selftof.io.checkpoint import save_checkpoint
from selftof.io.outputs import atomic_file, atomic_write_json
from selftof.models.loading import LAST_CHECKPOINT, MODEL_FILE, init_pose_trained
from selftof.train.batches import (
    Augmented,
    DatasetSource,
    EpochKeys,
    holdout_frames,
    loader_kwargs,
    open_training_data,
    to_device,
)
from selftof.train.config import TrainConfig
from selftof.train.distributed import (
    DistInfo,
    convert_sync_batchnorm,
    init_distributed,
    shutdown_distributed,
)
from selftof.train.errors import TrainError
from selftof.train.metrics_log import MetricsLog
from selftof.train.pose_alignment import AlignedPoses, align_triplets
from selftof.train.rng import rng_state, seed_everything, set_rng_state
from selftof.train.schedule import group_lr_scale, lr_at, param_groups
from selftof.train.selection import BestKeeper
from selftof.train.start import DATASETS_FILE, start_weights
from selftof.train.stop import StopFlag
from selftof.train.system import SelfToFSystem
from selftof.train.validation import final_validation, signal_values, validate

__all__ = [
    "CHECKPOINT_KIND",
    "StepReport",
    "TrainError",
    "TrainSummary",
    "train",
]

log = logging.getLogger("selftof.train")

CHECKPOINT_KIND = "train"
ALIGNED_POSES_FILE = "aligned_poses.npz"
"""pose_source=aligned: the triplet poses aligned at the run's start (per split), for resuming."""
TRAIN_AMBIGUITY = "train_ambiguity"
"""ALIGNED_POSES_FILE's entry of the training triplets' motion ambiguities (N, 2)."""
EPOCH_SAVE_MIN_S = 60.0
"""An epoch end saves a checkpoint only when the last save is at least this old: on a small
dataset (a few steps an epoch) a save per epoch, optimiser state included, cost more than the
steps. Periodic saves (save_every_steps), the end of the run and Ctrl-C always save."""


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


def train(
    datasets: Sequence[DatasetSource],
    run_dir: Path,
    cfg: TrainConfig,
    resume: bool = False,
    init: Path | None = None,
    progress: Callable[[StepReport], None] | None = None,
    notice: Callable[[str], None] | None = None,
) -> TrainSummary:
    """Train on `datasets` into `run_dir`; return how the run ended.

    `resume` continues the run in `run_dir` from its last checkpoint (its saved config wins);
    `init` starts from another checkpoint's weights (fine-tuning). `notice` gets one-line news
    of the set-up work before the first step (pose alignment); by default it is logged. Call it
    the same way in every process of a `torchrun` launch.
    """
    start_time = time.monotonic()
    dist = init_distributed(cfg.device)
    try:
        trainer = _Trainer(datasets, run_dir, cfg, resume, init, progress, dist, notice)
        return trainer.train(start_time)
    finally:
        shutdown_distributed()


@dataclass
class _Run:
    """What changes as a run goes: where it is, what it saved, what it measured."""

    step: int = 0
    epoch: int = 0
    interrupted: bool = False
    saved: Path | None = None
    """The last checkpoint written (or resumed from)."""
    saved_step: int = -1
    """The step `saved` holds (-1: none yet)."""
    last_save_s: float = -math.inf
    """When the last save was asked for (monotonic seconds)."""
    last_val: dict[str, float] | None = None
    last_val_step: int = 0
    window_start: float = field(default_factory=time.monotonic)
    """When this epoch's steps began (for steps/s)."""
    window_steps: int = 0
    sums: dict[str, float] = field(default_factory=dict)
    """This epoch's summed losses."""


ALIGN_NEWS_S = 30.0
"""Seconds between the alignment's progress notices."""
ALIGN_LONG_MIN = 10.0
"""An alignment with more minutes left than this says how to align fewer triplets."""


def measured_val_triplets(
    val_set: Dataset[dict[str, Any]], cfg: TrainConfig, batch_size: int
) -> Dataset[dict[str, Any]]:
    """The validation triplets a run ever reads: validation and the keep rule's signals stop
    after the batch that reaches `val_max_frames` (the loader is in order), so an aligned
    fine-tune aligns only these; all of them with `val_max_frames=0`."""
    total = len(val_set)  # type: ignore[arg-type]
    if not cfg.val_max_frames:
        return val_set
    read = -(-cfg.val_max_frames // batch_size) * batch_size
    return val_set if read >= total else Subset(val_set, list(range(read)))


def _pose_trained(cfg: TrainConfig, state: dict[str, Any] | None, init: Path | None) -> bool:
    """Whether the run's PoseNet is (or will be) trained, as its checkpoints record it: it learns
    in a supervised_pose run and a self-supervised one on its own poses; otherwise (supervised,
    recorded or aligned poses) it stays as it started, trained only if the init's was."""
    if state is not None and "pose_trained" in state:
        return bool(state["pose_trained"])
    if cfg.objective == "supervised_pose" or (
        cfg.objective == "self_supervised" and cfg.pose_source == "posenet"
    ):
        return True
    return init is not None and init_pose_trained(init)


class _Trainer:
    """One training run, set up on construction; `train` trains it and returns its summary."""

    def __init__(
        self,
        datasets: Sequence[DatasetSource],
        run_dir: Path,
        cfg: TrainConfig,
        resume: bool,
        init: Path | None,
        progress: Callable[[StepReport], None] | None,
        dist: DistInfo,
        notice: Callable[[str], None] | None = None,
    ) -> None:
        self.datasets, self.run_dir, self.cfg = datasets, run_dir, cfg
        self.resume, self.init, self.progress, self.dist = resume, init, progress, dist
        self.notice: Callable[[str], None] = notice if notice is not None else log.info
        if cfg.pose_source == "aligned" and not resume and init is None:
            raise TrainError(
                "pose_source=aligned aligns each triplet on the depth of the model the run "
                "starts from: give --init (e.g. --init default)"
            )
        self.device = dist.device
        self.last_path = run_dir / LAST_CHECKPOINT
        self.size = (cfg.height, cfg.width)
        train_set, val_set = open_training_data(datasets, cfg, dist.world_size)
        self.per_rank_batch = cfg.batch_size // dist.world_size
        seed_everything(cfg.seed)
        self.system = SelfToFSystem(cfg.model, cfg.loss, cfg.objective, cfg.pose_source)
        state = start_weights(self.system, cfg, self.last_path, resume, init)
        self.pose_trained = _pose_trained(cfg, state, init)
        self.run = _Run()
        if state is not None:
            self.run.step, self.run.epoch = int(state["step"]), int(state["epoch"])
        self._place_system()
        self._make_optimizer(state)
        aligned: dict[str, npt.NDArray[np.float64]] = {}
        trains_nothing = False
        if cfg.pose_source == "aligned":
            train_set = self._spaced_train_triplets(train_set)
            if val_set is not None:
                val_set = measured_val_triplets(val_set, cfg, self.per_rank_batch)
            aligned = self._aligned_poses({"train": train_set, "val": val_set})
            pinned_sources = self._pinned_sources(
                aligned.get(TRAIN_AMBIGUITY),
                len(train_set),  # type: ignore[arg-type]
            )
            either = pinned_sources is not None and cfg.align_pinned == "either"
            used = pinned_sources if either else None
            train_set = AlignedPoses(train_set, aligned["train"], used)
            if val_set is not None:
                val_set = AlignedPoses(val_set, aligned["val"])
            train_set, trains_nothing = self._pinned_triplets(train_set, pinned_sources)
        self._make_loaders(train_set, val_set)
        if trains_nothing:
            self.total_steps = self.run.step
        self._start_logs()
        if aligned and not resume and dist.is_main:
            with atomic_file(run_dir / ALIGNED_POSES_FILE) as out:
                np.savez(out, **cast(dict[str, Any], aligned))
        run = self.run
        run.last_val_step = run.step
        if resume:
            run.saved, run.saved_step, run.last_save_s = self.last_path, run.step, time.monotonic()
        run.window_start = time.monotonic()

    def _place_system(self) -> None:
        """Move the system to the device and wrap it for distributed training."""
        system, device = self.system, self.device
        system.to(device)
        if self.cfg.channels_last:
            system.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
        if self.dist.distributed and device.type == "cuda":
            # PyTorch's SyncBatchNorm runs on GPUs only; CPU (gloo) runs keep per-process
            # statistics.
            convert_sync_batchnorm(system)
        self.model: nn.Module = system
        if self.dist.distributed:
            self.model = nn.parallel.DistributedDataParallel(
                system, device_ids=[device.index] if device.type == "cuda" else None
            )

    def _aligned_poses(
        self, splits: dict[str, Dataset[dict[str, Any]] | None]
    ) -> dict[str, npt.NDArray[np.float64]]:
        """Return the aligned triplet poses of each split: read back when resuming (they were
        aligned on the init weights, which a resumed run no longer has), else aligned now."""
        path = self.run_dir / ALIGNED_POSES_FILE
        present = {name: split for name, split in splits.items() if split is not None}
        if self.resume:
            try:
                with np.load(path, allow_pickle=False) as data:
                    tables = {name: np.asarray(data[name], np.float64) for name in present}
                    if TRAIN_AMBIGUITY in data:
                        tables[TRAIN_AMBIGUITY] = np.asarray(data[TRAIN_AMBIGUITY], np.float64)
            except (OSError, KeyError, ValueError) as err:
                raise TrainError(
                    f"cannot resume {self.run_dir}: pose_source=aligned needs the poses its "
                    f"start aligned, {path.name} ({err}); start a new run with --init"
                ) from err
            for name, split in present.items():
                # Runs before measured_val_triplets aligned every validation triplet: the
                # first ones are those it keeps.
                tables[name] = tables[name][: len(split)]  # type: ignore[arg-type]
                if tables[name].shape != (len(split), 3, 4, 4):  # type: ignore[arg-type]
                    raise TrainError(
                        f"cannot resume {self.run_dir}: {path.name} holds poses for "
                        f"{len(tables[name])} {name} triplets, the datasets have "
                        f"{len(split)}"  # type: ignore[arg-type]
                    )
            return tables
        tables = {}
        from_posenet = self.cfg.align_from_posenet and self.pose_trained
        for name, split in present.items():
            total = len(split)  # type: ignore[arg-type]
            start = ", each from the init PoseNet's motion where it fits" if from_posenet else ""
            self.notice(
                f"aligning the camera poses of {total} {name} triplets on the init model's "
                f"depth{start}"
            )
            began = time.monotonic()
            result = align_triplets(
                self.system.depth_net,
                split,
                self.device,
                steps=self.cfg.align_steps,
                progress=self._alignment_news(name, began),
                retry_ambiguity=self.cfg.align_max_ambiguity or math.inf,
                pose_net=self.system.pose_net if from_posenet else None,
            )
            tables[name] = result.world_T_cam
            if name == "train":
                tables[TRAIN_AMBIGUITY] = result.ambiguity
            self.notice(
                f"aligned {total} {name} triplets in {time.monotonic() - began:.0f} s: "
                f"photometric error {float(result.identity_error.mean()):.4f} without motion, "
                f"{float(result.error.mean()):.4f} aligned"
            )
        return tables

    def _spaced_train_triplets(self, train_set: Dataset[dict[str, Any]]) -> Dataset[dict[str, Any]]:
        """At most `align_max_triplets` training triplets, evenly spaced over the datasets (the
        same ones on a resume), so a long log aligns in bounded time; all with 0."""
        cap, total = self.cfg.align_max_triplets, len(train_set)  # type: ignore[arg-type]
        if not cap or total <= cap:
            return train_set
        picks = np.unique(np.round(np.linspace(0, total - 1, cap)).astype(np.int64))
        self.notice(
            f"aligning and training on {len(picks)} of the {total} training triplets, evenly "
            f"spaced (align_max_triplets={cap})"
        )
        return Subset(train_set, picks.tolist())

    def _alignment_news(self, name: str, began: float) -> Callable[[int, int], None]:
        """A progress callback of the alignment's first pass: a notice every ALIGN_NEWS_S with
        the time left, and how to align fewer when that is long."""
        last = [began]

        def news(done: int, total: int) -> None:
            now = time.monotonic()
            if done >= total or now - last[0] < ALIGN_NEWS_S:
                return
            last[0] = now
            left_min = (now - began) / done * (total - done) / 60.0
            hint = ""
            if name == "train" and left_min > ALIGN_LONG_MIN and not self.cfg.align_max_triplets:
                hint = "; --set align_max_triplets=N aligns and trains on an evenly spaced N"
            self.notice(
                f"aligned {done}/{total} {name} triplets in {now - began:.0f} s, about "
                f"{left_min:.0f} min left before the retries{hint}"
            )

        return news

    def _pinned_sources(
        self, ambiguity: npt.NDArray[np.float64] | None, total: int
    ) -> npt.NDArray[np.bool_] | None:
        """(N, 2): whether the images pin down each training source's aligned motion
        (`align_max_ambiguity`); None with the gate off or a resumed run's poses without it."""
        bar = self.cfg.align_max_ambiguity
        if bar == 0 or ambiguity is None or ambiguity.shape != (total, 2):
            return None
        return np.asarray(np.nan_to_num(ambiguity, nan=np.inf) <= bar)

    def _pinned_triplets(
        self, train_set: Dataset[dict[str, Any]], pinned_sources: npt.NDArray[np.bool_] | None
    ) -> tuple[Dataset[dict[str, Any]], bool]:
        """Return the training triplets whose aligned motions the images pin down (both
        sources', or with `align_pinned=either` at least one's), and whether fewer than a batch
        are (then the run trains no step: like a dataset of fewer, which training refuses, but
        the start weights are a result). Every triplet with the gate off or a resumed run's
        poses without it."""
        if pinned_sources is None:
            return train_set, False
        bar, either = self.cfg.align_max_ambiguity, self.cfg.align_pinned == "either"
        total = len(pinned_sources)
        pinned = np.flatnonzero(
            pinned_sources.any(axis=1) if either else pinned_sources.all(axis=1)
        )
        which = "with a source whose" if either else "whose"
        sources = ""
        if either:
            sources = (
                f"; {int(pinned_sources[pinned].sum())} of their {2 * len(pinned)} sources warp "
                "in the photometric loss"
            )
        if len(pinned) == total and bool(pinned_sources.all()):
            self.notice(f"all {total} training triplets' motions are pinned down by their images")
            return train_set, False
        if len(pinned) < self.cfg.batch_size:
            hint = "" if either else "; --set align_pinned=either trains on the triplets with one"
            self.notice(
                f"warning: {len(pinned)} of the {total} training triplets have "
                f"{'a camera motion' if either else 'both camera motions'} pinned down by "
                f"their images (motion ambiguity <= {bar:g}), fewer than one batch of "
                f"{self.cfg.batch_size}: texture-poor or dark frames, or a camera standing still. "
                "A photometric fine-tune would learn guessed motion or a few frames by heart, so "
                "this run trains no step and keeps the start weights (ingest with a smaller "
                "--stride for more triplets; --set align_max_ambiguity=0 trains on every "
                f"one{hint})"
            )
            return train_set, True
        self.notice(
            f"training on the {len(pinned)} of {total} triplets {which} camera motion the "
            f"images pin down (motion ambiguity <= {bar:g}); {total - len(pinned)} left out"
            f"{sources}"
        )
        return Subset(train_set, pinned.tolist()), False

    def _make_optimizer(self, state: dict[str, Any] | None) -> None:
        """Make the optimiser and gradient scaler; a resumed run restores them and the RNG."""
        optim = self.cfg.optim
        self.optimizer = torch.optim.Adam(
            param_groups(self.system),
            lr=optim.lr,
            betas=optim.betas,
            weight_decay=optim.weight_decay,
        )
        self.autocast = autocast_dtype(self.cfg.precision, self.device)
        self.scaler = torch.amp.GradScaler(self.device.type, enabled=self.autocast is torch.float16)
        if state is None:
            return
        try:
            self.optimizer.load_state_dict(state["optimizer"])
        except ValueError as exc:
            raise TrainError(
                f"cannot resume {self.last_path}: its optimiser state does not fit this "
                f"selftof's ({exc}); start a new run from its weights with --init "
                f"{self.last_path}"
            ) from exc
        if state.get("scaler"):
            self.scaler.load_state_dict(state["scaler"])
        set_rng_state(state["rng"])

    def _make_loaders(
        self, train_set: Dataset[dict[str, Any]], val_set: Dataset[dict[str, Any]] | None
    ) -> None:
        """Make the sampler, the step count and the validation loader."""
        cfg, dist = self.cfg, self.dist
        self.augmented = Augmented(train_set, cfg)
        self.sampler: DistributedSampler[dict[str, Any]] = DistributedSampler(
            self.augmented,
            num_replicas=dist.world_size,
            rank=dist.rank,
            shuffle=True,
            seed=cfg.seed,
            drop_last=True,
        )
        self.steps_per_epoch = len(self.sampler) // self.per_rank_batch
        self.total_steps = self.steps_per_epoch * cfg.epochs
        if cfg.max_steps:
            self.total_steps = min(self.total_steps, cfg.max_steps)
        self.val_loader = (
            DataLoader(val_set, batch_size=self.per_rank_batch, shuffle=False, num_workers=0)
            if val_set is not None and dist.is_main
            else None
        )
        frames = (
            holdout_frames(self.datasets, cfg.val_max_frames)
            if cfg.reserve_holdout_zones and dist.is_main
            else None
        )
        self.holdout_loader = (
            DataLoader(frames, batch_size=self.per_rank_batch, shuffle=False, num_workers=0)
            if frames is not None
            else None
        )

    def _start_logs(self) -> None:
        """Write a new run's config and datasets, open the metrics log, set up keep-best."""
        cfg, run_dir = self.cfg, self.run_dir
        if self.dist.is_main:
            run_dir.mkdir(parents=True, exist_ok=True)
            if not self.resume:
                atomic_write_json(run_dir / "config.json", to_dict(cfg))
                atomic_write_json(run_dir / DATASETS_FILE, {"datasets": self._dataset_names()})
        self.metrics = MetricsLog(run_dir) if self.dist.is_main else None
        self.keeper: BestKeeper | None = None
        if self.val_loader is None or cfg.objective == "supervised_pose":
            return
        keep = cfg.keep_best in ("on", "start_or_last") or (
            cfg.keep_best == "auto" and self.init is not None
        )
        self.keeper = BestKeeper(
            self.system,
            self.val_loader,
            lambda b: to_device(b, self.device, self.size, False),
            cfg.val_max_frames,
            self.autocast,
            keep=keep,
            holdout_batches=self.holdout_loader,
            by_frame=cfg.reserve_holdout_zones,
            rule="start_or_last" if cfg.keep_best == "start_or_last" else "best",
            min_photometric_gain=cfg.keep_photometric_gain,
            masked_photometric=cfg.keep_photometric == "masked",
            require_holdout=cfg.keep_requires_holdout,
            photometric_sigmas=cfg.keep_photometric_sigmas,
        )
        confirms = keep and cfg.keep_best == "start_or_last" and cfg.keep_photometric_gain > 0
        val_triplets = len(self.val_loader.dataset)  # type: ignore[arg-type]
        if confirms and val_triplets < cfg.batch_size:
            self.notice(
                f"warning: the photometric loss that confirms this fine-tune is measured on "
                f"only {val_triplets} validation triplet{'s' if val_triplets != 1 else ''}, "
                f"fewer than one batch of {cfg.batch_size}: a noisy check that may keep the "
                "starting weights after a real gain (ingest with a smaller --stride, or a "
                "longer log, for more)"
            )
        if not self.resume and (keep or self.init is not None):
            start = self.keeper.measure(self.run.step)
            if self.metrics is not None:
                self.metrics.write("signal", self.run.step, self.run.epoch, signal_values(start))

    def _dataset_names(self) -> list[str]:
        return [str(p) for p in self.datasets if isinstance(p, Path)]

    def _validate(self) -> dict[str, float] | None:
        assert self.val_loader is not None
        return validate(self.system, self.val_loader, self.cfg, self.device, self.autocast)

    def save(self) -> None:
        """Write the training checkpoint (rank 0), unless it holds this step already."""
        run = self.run
        run.last_save_s = time.monotonic()
        if run.saved_step == run.step:
            return
        if self.dist.is_main:
            record = {
                "kind": CHECKPOINT_KIND,
                "config": to_dict(self.cfg),
                "model": self.system.state_dict(),
                "pose_trained": self.pose_trained,
                "optimizer": self.optimizer.state_dict(),
                "scaler": self.scaler.state_dict() if self.scaler.is_enabled() else {},
                "rng": rng_state(),
                "step": run.step,
                "epoch": run.epoch,
                "datasets": self._dataset_names(),
            }
            run.saved = save_checkpoint(self.last_path, record)
        run.saved_step = run.step

    def step(self, batch: dict[str, Any]) -> None:
        """Take one optimiser step on a batch; report, log and save as the config says."""
        cfg, run = self.cfg, self.run
        batch = to_device(batch, self.device, self.size, cfg.channels_last)
        lr = lr_at(cfg, run.step, self.total_steps)
        for group in self.optimizer.param_groups:
            group["lr"] = lr * group_lr_scale(cfg, group["name"], run.step)
        autocast = self.autocast
        with torch.autocast(
            self.device.type, dtype=autocast or torch.float32, enabled=autocast is not None
        ):
            losses = self.model(batch)
        total = losses["total"]
        if not torch.isfinite(total.detach()):
            where = f"; the last good checkpoint is {run.saved}" if run.saved else ""
            raise TrainError(
                f"the loss became {float(total.detach())} at step {run.step + 1}{where}. "
                "Check the data (NaN zones, blank images) or lower the learning rate"
            )
        self.optimizer.zero_grad(set_to_none=True)
        self.scaler.scale(total).backward()
        self.scaler.step(self.optimizer)
        self.scaler.update()
        run.step += 1
        run.window_steps += 1
        values = {k: float(v.detach()) for k, v in losses.items()}
        for k, v in values.items():
            run.sums[k] = run.sums.get(k, 0.0) + v
        rate = run.window_steps / max(time.monotonic() - run.window_start, 1e-9)
        if self.progress is not None and self.dist.is_main:
            self.progress(StepReport(run.step, self.total_steps, run.epoch, values, rate))
        if self.metrics is not None and run.step % cfg.log_every_steps == 0:
            self.metrics.write(
                "step", run.step, run.epoch, {**values, "lr": lr, "steps_per_s": rate}
            )
        if cfg.save_every_steps and run.step % cfg.save_every_steps == 0:
            self.save()

    def end_epoch(self) -> None:
        """Close an epoch: log its mean losses, validate when due, save when the last is old."""
        run = self.run
        run.epoch += 1
        if self.metrics is not None:
            n = max(run.window_steps, 1)
            self.metrics.write(
                "epoch", run.step, run.epoch, {k: v / n for k, v in run.sums.items()}
            )
        run.sums.clear()
        run.window_start, run.window_steps = time.monotonic(), 0
        due = run.step - run.last_val_step >= self.cfg.val_every_steps
        if self.val_loader is not None and due:
            run.last_val_step = run.step
            run.last_val = self._validate()
            if self.keeper is not None:
                run.last_val = {
                    **(run.last_val or {}),
                    **signal_values(self.keeper.measure(run.step)),
                }
            if run.last_val is not None and self.metrics is not None:
                self.metrics.write("val", run.step, run.epoch, run.last_val)
        if time.monotonic() - run.last_save_s >= EPOCH_SAVE_MIN_S:
            self.save()

    def _train_steps(self, stop: StopFlag) -> None:
        """Step through the remaining batches (one loader for the whole run) until the last
        step or a stop request."""
        run, per_epoch = self.run, self.steps_per_epoch
        if run.step >= self.total_steps:
            return
        epochs_left = -(-self.total_steps // per_epoch) - run.epoch if per_epoch else 0
        skip = run.step - run.epoch * per_epoch
        keys = EpochKeys(self.sampler, run.epoch, skip, per_epoch, self.per_rank_batch, epochs_left)
        kwargs = loader_kwargs(self.cfg, self.per_rank_batch, self.device)
        for batch in DataLoader(self.augmented, sampler=keys, **kwargs):
            self.step(batch)
            if stop.requested:
                run.interrupted = True
            if run.step - run.epoch * per_epoch >= per_epoch:
                self.end_epoch()
            if run.interrupted or run.step >= self.total_steps:
                break

    def _measure_blend(self) -> None:
        """start_or_last with `keep_blend`: measure the blend of the start and the last weights
        as the third candidate (`BestKeeper.measure_blend`), and log its signals."""
        keeper, cfg = self.keeper, self.cfg
        if not (keeper and keeper.keep and cfg.keep_best == "start_or_last" and cfg.keep_blend):
            return
        began = time.monotonic()
        point = keeper.measure_blend(cfg.keep_blend)
        if point is None:
            return
        self.notice(
            f"measured the blend of the starting and last weights ({cfg.keep_blend:.0%} of the "
            f"last) on the validation triplets in {time.monotonic() - began:.0f} s"
        )
        if self.metrics is not None:
            values = {**signal_values(point), "blend_share": cfg.keep_blend}
            self.metrics.write("blend", self.run.step, self.run.epoch, values)

    def finish(self) -> Path | None:
        """Write model.pt (rank 0, a run not interrupted): the best weights a keep-best run
        chose, else the last."""
        if not self.dist.is_main or self.run.interrupted:
            return None
        keeper = self.keeper
        best = keeper.best_state() if keeper is not None else None
        chosen = keeper.best if keeper is not None and best is not None else None
        record: dict[str, Any] = {
            "kind": "model",
            "config": to_dict(self.cfg),
            "pose_trained": self.pose_trained,
            "model": best if best is not None else self.system.state_dict(),
            "step": chosen.step if chosen is not None else self.run.step,
            "epoch": self.run.epoch,
        }
        if keeper is not None and keeper.report() is not None:
            record["selection"] = keeper.report()
        return save_checkpoint(self.run_dir / MODEL_FILE, record)

    def train(self, start_time: float) -> TrainSummary:
        """Train the remaining steps, save, validate at the end, write the model file."""
        run = self.run
        try:
            with StopFlag() as stop:
                self._train_steps(stop)
                self.save()
                if self.dist.is_main and not run.interrupted:
                    run.last_val = final_validation(
                        self.system,
                        self.val_loader,
                        self.cfg,
                        self.device,
                        self.autocast,
                        self.keeper,
                        run.last_val,
                        run.step,
                    )
                    if (
                        run.last_val is not None
                        and self.metrics is not None
                        and self.keeper is not None
                    ):
                        self.metrics.write("val", run.step, run.epoch, run.last_val)
                    self._measure_blend()
        finally:
            if self.metrics is not None:
                self.metrics.close()
        model_file = self.finish()
        return TrainSummary(
            run_dir=self.run_dir,
            steps=run.step,
            epochs_done=run.epoch,
            interrupted=run.interrupted,
            checkpoint=run.saved,
            model_file=model_file,
            last_val=run.last_val,
            tensorboard=bool(self.metrics and self.metrics.tensorboard),
            seconds=time.monotonic() - start_time,
            selection=self.keeper.report() if self.keeper is not None else None,
        )
