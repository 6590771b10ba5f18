"""The training config and its presets: `paper` (the published recipe) and `cpu` (a laptop).

The whole resolved config (model and losses included) is saved as `config.json` in the run
directory and inside every checkpoint; `selftof.config.apply_overrides` changes any field from
the command line (`--set optim.lr=3e-4`, `--set model.gff_scale_logits=true`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Literal

from selftof.config import apply_overrides
from selftof.errors import UsageError
from selftof.losses.config import LossConfig
from selftof.models.config import ModelConfig, model_preset
from selftof.train.variants import variant as find_variant

PoseSource = Literal["posenet", "dataset", "aligned"]
"""Where the self-supervised warp takes the camera motion from (TrainConfig.pose_source)."""
POSE_SOURCES: tuple[PoseSource, ...] = ("posenet", "dataset", "aligned")

__all__ = [
    "ALIGNED_POSE_FINETUNE",
    "FINETUNE",
    "FRESH_POSE_FINETUNE",
    "POSE_SOURCES",
    "RECORDED_POSE_FINETUNE",
    "TRAINED_POSE_FINETUNE",
    "TRAIN_PRESETS",
    "OptimConfig",
    "PoseSource",
    "TrainConfig",
    "apply_variant",
    "finetune_settings",
    "train_preset",
]


@dataclass(frozen=True)
class OptimConfig:
    """Adam with one step down of the learning rate (the paper: 1e-4, then 1e-5 for the last 10 of
    40 epochs)."""

    lr: float = 1e-4
    """Learning rate before the drop."""
    lr_final: float = 1e-5
    """Learning rate after the drop."""
    drop_at: float = 0.75
    """Fraction of the run after which the learning rate drops (30 of 40 epochs)."""
    betas: tuple[float, float] = (0.9, 0.999)
    """Adam's betas."""
    weight_decay: float = 0.0
    """Adam's weight decay (the paper uses none)."""
    warmup_steps: int = 0
    """Linear warm-up from 0 over this many steps (0: none, as the paper)."""
    depth_lr_scale: float = 1.0
    """The DepthNet's learning rate as a share of the schedule's (1: the paper). For fine-tuning
    an initialised DepthNet beside a fresh PoseNet, e.g. 0.1: the PoseNet learns at the full rate,
    the DepthNet moves slowly."""
    freeze_depth_steps: int = 0
    """Hold the DepthNet's weights for this many first steps while the PoseNet trains (0: none).
    A fresh PoseNet's first poses are wrong, and the photometric loss would then pull a good
    initialised DepthNet (`--init default`) towards them; this lets the poses catch up first.
    BatchNorm statistics still adapt to the new data meanwhile."""


@dataclass(frozen=True)
class TrainConfig:
    """Everything one training run needs besides the datasets."""

    preset: str = "paper"
    """Preset the config came from (for the record; the fields decide)."""
    model: ModelConfig = field(default_factory=lambda: model_preset("selftof"))
    """The networks."""
    loss: LossConfig = field(default_factory=LossConfig)
    """Loss weights and switches."""
    optim: OptimConfig = field(default_factory=OptimConfig)
    """Optimiser and schedule."""
    height: int = 256
    """Model input height in pixels (a multiple of 32); the dataset is resized to it if needed."""
    width: int = 256
    """Model input width in pixels (a multiple of 32)."""
    batch_size: int = 32
    """Global batch size, split over the processes (the paper: 4 GPUs x 8)."""
    epochs: int = 40
    """Passes over the training triplets."""
    max_steps: int = 0
    """Stop after this many optimiser steps (0: run all epochs)."""
    hflip_p: float = 0.5
    """Probability of mirroring a sample (images, zones and intrinsics together)."""
    drop_rate: float = 0.0
    """Per-sample zone drop rate (the same mask for all frames; never all zones)."""
    drop_mask: Literal["per_epoch", "fixed"] = "per_epoch"
    """How a sample's drop mask is drawn: per_epoch (default) a new one each epoch; fixed one
    per sample for the whole run, as the published code's sparsity training (seeded by
    (seed, sample) alone)."""
    num_workers: int = 4
    """DataLoader worker processes per training process."""
    seed: int = 0
    """Seed of weights, shuffling and augmentation."""
    save_every_steps: int = 500
    """Save a checkpoint this often (and at an epoch end when the last save is a minute old, at
    the end, and on SIGINT/SIGTERM)."""
    log_every_steps: int = 10
    """Write a metrics record this often."""
    precision: Literal["auto", "fp32", "bf16", "fp16"] = "auto"
    """Autocast: auto = bf16 where the device supports it (AMX CPUs, recent GPUs), else fp32."""
    channels_last: bool = True
    """Use the channels-last memory format (faster convolutions on CPU and GPU)."""
    pretrained: str = ""
    """ImageNet ResNet18 weights for the RGB encoders: "" (none), "imagenet", or a path."""
    device: str = "auto"
    """Device to train on: auto (a GPU if any, else the CPU), cpu, cuda, cuda:1, ..."""
    val_max_frames: int = 200
    """Validation frames evaluated per epoch at most (0: all)."""
    objective: Literal["self_supervised", "supervised", "supervised_pose"] = "self_supervised"
    """What the DepthNet learns from: the paper's self-supervised losses (no ground truth), or
    L1 on ground-truth depth after scale recovery (the paper's "+S" upper bound; every training
    dataset needs ground truth, e.g. a simulated session). A supervised run leaves the PoseNet
    as initialised (no gradient reaches it) and saves it so, for a self-supervised `--init`.
    supervised_pose trains the PoseNet alone on ground-truth relative poses (rotation angle +
    `loss.pose_translation_weight` x translation error; every dataset needs poses, e.g. a
    simulated session) with the DepthNet frozen: a pretraining of the PoseNet for fine-tunes
    (`--init`). A PoseNet without trained weights in the init checkpoint starts from the
    DepthNet's encoders (`selftof.models.loading.init_pose_from_depth`) unless `pose_init`
    says fresh."""
    pose_init: Literal["depth", "fresh"] = "depth"
    """objective=supervised_pose from an `--init` file without a trained PoseNet: start the
    PoseNet's encoders and fusion from the DepthNet's (`depth`), or from random weights
    (`fresh`: its first convolution then sees the two frames apart from the first step)."""
    pose_source: PoseSource = "posenet"
    """Where the self-supervised warp takes the camera motion from: the PoseNet's prediction (the
    paper); the camera poses the datasets recorded (`dataset`: `world_T_cam`, a PoseStamped of the
    camera optical frame in the log, from motion capture, visual-inertial odometry or the
    simulator; every training and validation triplet needs a pose for each of its frames); or
    poses found before the run by direct photometric alignment of each triplet on the `--init`
    model's depth (`aligned`: no pose topic needed; selftof.train.pose_alignment). With `dataset`
    and `aligned` the PoseNet is not trained."""
    align_steps: int = 100
    """pose_source=aligned: Adam steps per pyramid level of each pair's alignment (3 levels).
    Fewer align faster and less exactly (selftof.train.pose_alignment)."""
    align_max_triplets: int = 0
    """pose_source=aligned: align and train on at most this many training triplets, evenly
    spaced over the datasets (0: all). Alignment takes a few seconds a triplet on one CPU
    thread, so a long log's thousands take hours; a 300-step fine-tune of batch 8 sees 2,400
    samples. Not measured for accuracy (the sessions measured have under 110 triplets)."""
    align_from_posenet: bool = True
    """pose_source=aligned from an init file with a trained PoseNet (the bundled default): each
    pair's alignment starts at the PoseNet's motion where that explains the images better than
    no motion, else at the identity (false: always the identity)."""
    align_max_ambiguity: float = 0.3
    """pose_source=aligned: train only on the aligned motions the images pin down, each with a
    `motion_ambiguity` at most this (0.3: known to about a third of the translation along the
    least certain direction; selftof.train.pose_alignment; which triplets: `align_pinned`). A
    depth trained on a guessed motion learns the guess: texture-poor or dark sessions, and a
    robot standing still, give such triplets. When fewer than a batch pass, the run trains no
    step and keeps the start weights. 0: keep every triplet."""
    align_pinned: Literal["both", "either"] = "either"
    """pose_source=aligned with `align_max_ambiguity` > 0: which triplets train. either: those
    with at least one pinned motion, each triplet's photometric loss taken over its pinned
    sources alone (a triplet with one weighs as much as one with two;
    `selftof.losses.photometric.photometric_loss`' `source_used`); both: only those whose two
    motions are pinned (the default until 2026-12-24; measured in docs/model-card.md, "Training
    on every pinned motion")."""
    samples: Literal["auto", "triplets", "frames"] = "auto"
    """What a training sample is: a triplet (what self-supervision needs), or one frame with
    ground truth (every such frame, not only triplet targets); auto: frames for the supervised
    objective, triplets for the self-supervised one."""
    photometric_aug: float = 0.0
    """Probability that a sample's images get a photometric augmentation (colour jitter, blur,
    sensor noise, JPEG; `selftof.train.augment.photometric`), so a model trained on simulated
    images meets images unlike the simulator's; 0: off (the paper has none besides flips)."""
    keep_best: Literal["auto", "on", "off", "start_or_last"] = "auto"
    """Keep the weights best by the zone hold-out on the validation frames
    (`selftof.train.selection`): measured at the start and at every validation, and `model.pt`
    is the best of them, which may be the starting weights; `start_or_last`: the last weights,
    unless the hold-out at the end is worse than at the start or the photometric loss does not
    confirm them (`keep_photometric_gain`), then the starting ones (two measurements compared,
    not the minimum of many noisy ones); auto: on for a run started with
    `--init` (a fine-tune), off otherwise. The last checkpoint stays the last weights (resume)."""
    keep_photometric_gain: float = 0.01
    """keep_best=start_or_last: the last weights need the validation photometric loss
    (`keep_photometric`) to have fallen by at least this share of its start (0.01: 1 %), so the
    images confirm the change; 0: no confirmation (the last weights, or with
    `keep_requires_holdout` the zone hold-out alone decides). The share was read off nine
    simulated sessions (docs/model-card.md): those the fine-tune truly improved moved the
    training loss's term by 2-11 %, a clean room it made 12 % worse by 0.1 %."""
    keep_photometric_sigmas: float = 2.0
    """keep_best=start_or_last: the photometric fall must also be at least this many standard
    errors (each validation triplet's fall, start against end): a fall the triplets do not
    agree on is noise, not a confirmation, and with fewer than two validation triplets nothing
    is confirmed. 0: the share alone (`keep_photometric_gain`)."""
    keep_requires_holdout: bool = False
    """keep_best=start_or_last: also require the zone hold-out at the end to be no worse than at
    the start (the rule before 2026-12-24). Off: the hold-out is measured, reported and warned
    about, and the photometric confirmation alone decides, because on sessions with enough
    validation triplets the hold-out got worse on fine-tunes that made the true depth 5-18 %
    better and never caught one the photometric rule confirmed (docs/model-card.md)."""
    keep_blend: float = 0.0
    """keep_best=start_or_last: also measure, at the end, the blend of the starting and last
    weights with this share of the last (each weight `(1 - share) x start + share x last`, as
    WiSE-FT blends a fine-tune with its start), and keep whichever of the last and the blended
    weights the photometric loss confirms and scores lower (neither: the start). 0 (the
    default): the two ends only. Measured (docs/model-card.md, "The blend of start and last"):
    with 0.5 the issue's six sessions gained 7.98 % on average against 5.9 %, but on a new
    session the images confirmed a blend that was 7.8 % worse (held-96), where the two ends
    alone kept the start; so it is not on by default."""
    keep_photometric: Literal["masked", "loss"] = "masked"
    """Which validation photometric loss `keep_photometric_gain` reads: `masked`, the per-pixel
    minimum over the two sources with the pixels that no motion explains as well left out
    (Monodepth2's minimum reprojection and auto-mask, whatever losses the run trains with), so
    occluded, out-of-view and static pixels, which no depth can explain better, do not dilute
    the change; `loss`, the training loss's photometric term."""
    reserve_holdout_zones: bool = False
    """Withhold from training the zones the zone hold-out hides (`selftof.evaluation.holdout`
    with its defaults, a seeded quarter of each frame's valid zones, keyed by the frame's row):
    training never shows them to the network nor compares its depth with them. The hold-out on
    the run's own frames then tests zones the run never used: keep-best measures it over the
    whole dataset (training and validation triplets), not only the validation frames, and
    `selftof evaluate` on the same dataset afterwards hides the same zones."""
    val_every_steps: int = 0
    """Validate (and measure the hold-out) at an epoch end only when this many steps have passed
    since the last validation (0: at every epoch end); fine-tunes on a short session have epochs
    of a few steps."""

    @property
    def sample_kind(self) -> Literal["triplets", "frames"]:
        """The samples this run trains on (`samples` with auto resolved)."""
        if self.samples == "auto":
            return "frames" if self.objective == "supervised" else "triplets"
        return self.samples

    def __post_init__(self) -> None:
        """Reject settings that cannot train."""
        if self.height % 32 or self.width % 32 or self.height <= 0 or self.width <= 0:
            raise UsageError(
                f"height and width must be multiples of 32, got {self.height}x{self.width}"
            )
        if self.batch_size < 1 or self.epochs < 1:
            raise UsageError("batch_size and epochs must be at least 1")
        if not 0.0 <= self.drop_rate < 1.0:
            raise UsageError(f"drop_rate must be in [0, 1), got {self.drop_rate}")
        if self.drop_mask not in ("per_epoch", "fixed"):
            raise UsageError(f"drop_mask must be per_epoch or fixed, got {self.drop_mask!r}")
        rates = (self.optim.lr, self.optim.lr_final)
        if not all(math.isfinite(r) and r > 0 for r in rates):
            raise UsageError(f"learning rates must be positive numbers, got {rates}")
        if not (math.isfinite(self.optim.depth_lr_scale) and self.optim.depth_lr_scale >= 0):
            raise UsageError(
                f"optim.depth_lr_scale must be a number >= 0, got {self.optim.depth_lr_scale}"
            )
        if self.optim.freeze_depth_steps < 0 or self.optim.warmup_steps < 0:
            raise UsageError("optim.freeze_depth_steps and optim.warmup_steps must be >= 0")
        if self.optim.freeze_depth_steps and self.objective != "self_supervised":
            raise UsageError(
                "optim.freeze_depth_steps holds the DepthNet while the PoseNet trains; "
                f"objective={self.objective} trains one net only, so holding the DepthNet "
                "would train nothing or change nothing"
            )
        if not 0.0 <= self.hflip_p <= 1.0:
            raise UsageError(f"hflip_p must be in [0, 1], got {self.hflip_p}")
        if self.keep_best not in ("auto", "on", "off", "start_or_last"):
            raise UsageError(
                f"keep_best must be auto, on, off or start_or_last, got {self.keep_best!r}"
            )
        if not 0.0 <= self.keep_photometric_gain < 1.0:
            raise UsageError(
                f"keep_photometric_gain must be a share in [0, 1) (0.01: 1 %), got "
                f"{self.keep_photometric_gain}"
            )
        if not 0.0 <= self.keep_photometric_sigmas < math.inf:
            raise UsageError(
                "keep_photometric_sigmas must be a finite number of standard errors >= 0 (2: "
                f"two), got {self.keep_photometric_sigmas}"
            )
        if not 0.0 <= self.keep_blend < 1.0:
            raise UsageError(
                "keep_blend must be the last weights' share of the blend, in [0, 1) (0.5: "
                f"halfway; 0: no blend), got {self.keep_blend}"
            )
        if self.keep_photometric not in ("masked", "loss"):
            raise UsageError(
                f"keep_photometric must be masked or loss, got {self.keep_photometric!r}"
            )
        if self.val_every_steps < 0:
            raise UsageError(f"val_every_steps must be >= 0, got {self.val_every_steps}")
        if not 0.0 <= self.photometric_aug <= 1.0:
            raise UsageError(f"photometric_aug must be in [0, 1], got {self.photometric_aug}")
        if self.align_max_triplets < 0:
            raise UsageError(
                f"align_max_triplets must be >= 0 (0: all), got {self.align_max_triplets}"
            )
        if self.align_steps < 1:
            raise UsageError(f"align_steps must be >= 1, got {self.align_steps}")
        if not 0.0 <= self.align_max_ambiguity < math.inf:
            raise UsageError(
                f"align_max_ambiguity must be a number >= 0 (0: keep every triplet), got "
                f"{self.align_max_ambiguity}"
            )
        if self.align_pinned not in ("both", "either"):
            raise UsageError(f"align_pinned must be both or either, got {self.align_pinned!r}")
        if self.pose_init not in ("depth", "fresh"):
            raise UsageError(f"pose_init must be depth or fresh, got {self.pose_init!r}")
        if self.pose_source not in POSE_SOURCES:
            raise UsageError(
                f"pose_source must be one of {', '.join(POSE_SOURCES)}, got {self.pose_source!r}"
            )
        if self.pose_source != "posenet" and self.optim.freeze_depth_steps:
            raise UsageError(
                "optim.freeze_depth_steps holds the DepthNet while the PoseNet trains; with "
                f"pose_source={self.pose_source} the PoseNet does not train, so the hold would "
                "train nothing"
            )
        if self.pose_source != "posenet" and self.objective != "self_supervised":
            raise UsageError(
                f"pose_source={self.pose_source} gives the self-supervised warp its poses; "
                f"objective={self.objective} does not warp"
            )
        if self.samples == "frames" and self.objective != "supervised":
            raise UsageError(
                "samples=frames trains on single frames, which only objective=supervised can "
                "learn from; self-supervision needs triplets, as supervised_pose does"
            )


def _cpu_preset() -> TrainConfig:
    # Small enough to learn something on a 2-core laptop CPU in minutes: 128x128 input (zones of
    # 16x16 px), batch 8, bf16 autocast on AMX, one loader worker.
    return TrainConfig(
        preset="cpu",
        height=128,
        width=128,
        batch_size=8,
        epochs=20,
        num_workers=1,
        save_every_steps=100,
        log_every_steps=5,
        val_max_frames=64,
    )


TRAIN_PRESETS: dict[str, Any] = {
    "paper": TrainConfig,
    "cpu": _cpu_preset,
}


def apply_variant(cfg: TrainConfig, name: str) -> TrainConfig:
    """Return `cfg` with the named variant's network, loss and training changes
    (`selftof.train.variants`).

    The model is the variant's base model preset with its changes (other model settings of
    `cfg` are not kept: a row is its whole network); loss and training changes go on top of
    `cfg`'s own.
    """
    chosen = find_variant(name)
    # model_preset's own first argument is called `name`: rename the model after the variant.
    model = dataclasses.replace(model_preset(chosen.base, **chosen.model), name=chosen.name)
    loss = dataclasses.replace(cfg.loss, **chosen.loss)
    return dataclasses.replace(cfg, model=model, loss=loss, **chosen.train)


def train_preset(name: str, variant: str = "selftof", **changes: Any) -> TrainConfig:
    """Return the named training preset with the named variant (a model preset, `selftof`,
    `selftof-star`, `monodepth2`, or an ablation row, `td-dc`, `sde-gff`, ...:
    selftof.train.variants) and optional field changes."""
    if name not in TRAIN_PRESETS:
        raise UsageError(
            f"unknown training preset {name!r}; choose from {', '.join(TRAIN_PRESETS)}"
        )
    cfg: TrainConfig = TRAIN_PRESETS[name]()
    return dataclasses.replace(apply_variant(cfg, variant), **changes)


FRESH_POSE_FINETUNE: dict[str, str] = {
    "optim.freeze_depth_steps": "40",
    "optim.depth_lr_scale": "0.1",
    "loss.depth_consistency_weight": "1.0",
}
"""The fine-tuning settings for a trained DepthNet beside an untrained PoseNet (`--init default`),
as `--set` values: hold the DepthNet while the PoseNet catches up, then train it slowly and tied
to the zones. Measured with benchmarks/default_model.py --recipe on a new room (docs/model-card.md):
without the zone tie (the paper's weight 0.01) the same steps made abs_rel 2-3x worse."""


FINETUNE: dict[str, str] = {
    "keep_best": "on",
    "val_every_steps": "25",
}
"""What every fine-tune (`--init`) gets: the weights best by the zone hold-out are kept, measured
every 25 steps (a short session's epochs are a few steps; a measurement costs a few)."""

TRAINED_POSE_FINETUNE: dict[str, str] = {
    "optim.freeze_depth_steps": "0",
    "optim.depth_lr_scale": "0.1",
    "loss.depth_consistency_weight": "1.0",
}
"""The fine-tuning settings beside a trained PoseNet (an export with one, `--pose-from`): no
hold, since its poses are there from the first step; the DepthNet still learns slowly and tied to
the zones. Not measured yet: FRESH_POSE_FINETUNE without its hold, until a PoseNet pretraining
gives poses worth measuring them with (docs/model-card.md, "Fine-tuning on a session")."""


RECORDED_POSE_FINETUNE: dict[str, str] = {
    "optim.freeze_depth_steps": "0",
    "optim.depth_lr_scale": "1.0",
    "loss.depth_consistency_weight": "1.0",
    "loss.smoothness_weight": "0.001",
    "loss.auto_mask": "true",
    "loss.min_reprojection": "true",
    "drop_rate": "0.2",
    "keep_best": "off",
}
"""The fine-tuning settings with the datasets' recorded poses (`pose_source=dataset`): the
DepthNet at the full rate from the first step, Monodepth2's occlusion and static-pixel handling
(per-pixel minimum reprojection, auto-mask) and its light smoothness (0.001 rather than the
paper's 0.1), zones dropped as the bundled model was trained (20 %), and the last weights kept.
Measured on four simulated sessions, 300 cpu-preset steps from the bundled model
(benchmarks/finetune_study.py, docs/model-card.md "Fine-tuning with perfect poses"): with the
paper's losses instead, the same poses made held-92 3.4 % worse but simple-1 15.3 % better
(against +4.2 %): which losses suit which scene is not settled. The zone hold-out on the
validation frames swung widely during these fine-tunes (0.093 -> 0.047 -> 0.092 on one), so the
last weights, the ones measured, are kept."""


ALIGNED_POSE_FINETUNE: dict[str, str] = {
    "optim.freeze_depth_steps": "0",
    "optim.depth_lr_scale": "1.0",
    "loss.depth_consistency_weight": "1.0",
    "loss.smoothness_weight": "0.1",
    "loss.auto_mask": "false",
    "loss.min_reprojection": "false",
    "drop_rate": "0.2",
    "keep_best": "start_or_last",
    "reserve_holdout_zones": "true",
}
"""The fine-tuning settings with poses aligned on the init model's depth (`pose_source=aligned`,
what `--init` from a model without a trained PoseNet gets): the DepthNet at the full rate, tied
to the zones (1.0), the paper's photometric losses (smoothness 0.1, no auto-mask, no per-pixel
minimum), zones dropped as the bundled model was trained (20 %); the zones the hold-out hides
are withheld from training, and the last weights are kept only when the images confirm them
(`start_or_last`: the masked validation photometric loss 1 % and two standard errors lower,
`keep_photometric_gain`, `keep_photometric_sigmas`; with `keep_blend` their blend with the
starting weights is a third candidate; the zone hold-out reported, not deciding). With
`align_max_ambiguity` (a TrainConfig default) only triplets whose motion the images pin down
are trained on. Measured (benchmarks/finetune_study.py, docs/model-card.md
"Fine-tuning on a session with aligned poses"; 300 cpu-preset steps from the bundled model):
figures there, per session and rule. Before
the gate, a clean room (`--scene simple`) got 28 % worse and the hold-out did not see it; the
best of every validation (`keep_best=on`) kept earlier, worse weights than the last on three
held-out rooms; on a validation clean room the hold-out improved while the depth got 12 %
worse, and only the photometric loss (0.1 % lower) said the images did not confirm it."""


def finetune_settings(
    cfg: TrainConfig, keep: set[str], pose_trained: bool
) -> tuple[TrainConfig, list[str]]:
    """Return `cfg` with the fine-tuning settings of an `--init` run, except the keys in `keep`
    (set by the user), and the `key=value` texts applied: FINETUNE, and for the self-supervised
    objective RECORDED_POSE_FINETUNE with `pose_source=dataset`, ALIGNED_POSE_FINETUNE with
    `pose_source=aligned` (which every init gets unless the user sets pose_source: with a
    trained PoseNet in the init, the alignment starts from its motions, `align_from_posenet`),
    and with `pose_source=posenet` set by the user FRESH_POSE_FINETUNE for an untrained PoseNet,
    else TRAINED_POSE_FINETUNE."""
    settings = dict(FINETUNE)
    self_supervised = cfg.objective == "self_supervised"
    if self_supervised and cfg.pose_source == "posenet" and "pose_source" not in keep:
        settings["pose_source"] = "aligned"
        settings.update(ALIGNED_POSE_FINETUNE)
    elif self_supervised and cfg.pose_source == "posenet" and not pose_trained:
        settings.update(FRESH_POSE_FINETUNE)
    elif self_supervised and cfg.pose_source == "aligned":
        settings.update(ALIGNED_POSE_FINETUNE)
    elif self_supervised and cfg.pose_source == "dataset":
        settings.update(RECORDED_POSE_FINETUNE)
    elif self_supervised:
        settings.update(TRAINED_POSE_FINETUNE)
    applied = [f"{k}={v}" for k, v in settings.items() if k not in keep]
    return apply_overrides(cfg, applied), applied
