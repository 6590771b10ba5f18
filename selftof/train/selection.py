"""Ground-truth-free validation signals, and keeping the best weights of a fine-tune by them.

Two signals on the validation frames, neither reading ground truth:

- the zone hold-out (`selftof.evaluation.holdout`): a seeded quarter of each target frame's valid
  zones hidden from the DepthNet, its MMS-scaled depth over them against the sensor's readings
  (abs_rel and metres). With `TrainConfig.reserve_holdout_zones` training never uses those
  zones, and it is measured on frames spread over the whole dataset instead;
- the validation photometric loss (self-supervised runs): the reprojection error on the
  validation triplets, either the training objective's term or (`masked`) Monodepth2's
  per-pixel minimum over the sources with the pixels no motion explains as well left out, so
  occluded, out-of-view and static pixels do not dilute what a better depth changes.

`BestKeeper` measures them at the start of a run and at each validation, and keeps a copy of the
weights that scored best on the zone hold-out, so a fine-tune (`selftof train --init ...`) ends
with the best weights it passed through, which may be the ones it started from. With the rule
`start_or_last` it compares only the two ends: the last weights when the validation photometric
loss fell by at least `min_photometric_gain` and by `photometric_sigmas` standard errors over
the validation triplets (the images confirm the change), and, with `require_holdout`, the
hold-out at the end is no worse; else the start's. With a blend share (`TrainConfig.keep_blend`)
it also measures, once at the end, the weights between the two ends (`blend_states`: each
weight `(1 - share) x start + share x last`, as WiSE-FT interpolates a fine-tune with its start),
and keeps whichever of the last and the blended weights the images confirm with the lower
photometric loss. The minimum of many noisy measurements is
partly noise (on held-out rooms the best-of-every-validation kept earlier, worse weights than
the last: docs/model-card.md, "Fine-tuning on a session with aligned poses"). The zone hold-out
does not tell on its own: the fine-tune ties the depth to the zones, and on a clean room the
hold-out improved while the true abs_rel got 12 % worse, and on held-out rooms it got worse
while the true abs_rel improved by 5-18 % (same file, "With the masked photometric
confirmation").
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import torch
from torch.utils.data import DataLoader

from selftof.evaluation.holdout import HoldoutConfig, HoldoutScore, hidden_zones
from selftof.losses.config import LossConfig
from selftof.models.predict import metric_depth
from selftof.train.system import SelfToFSystem

__all__ = [
    "KEEP_RULES",
    "BestKeeper",
    "KeepRule",
    "Prepare",
    "SignalPoint",
    "blend_states",
    "holdout_signal",
    "masked_photometric",
    "photometric_fall",
    "photometric_triplets",
]

KeepRule = Literal["best", "start_or_last"]
KEEP_RULES: tuple[KeepRule, ...] = ("best", "start_or_last")

Prepare = Callable[[dict[str, Any]], dict[str, Any]]
"""Moves a loader batch to the device and resizes it to the model input (the trainer's)."""


@dataclass(frozen=True)
class SignalPoint:
    """The signals at one step (None: not measurable on this run's validation data)."""

    step: int
    holdout_abs_rel: float | None
    holdout_mae_m: float | None
    photometric: float | None
    photometric_triplets: tuple[float, ...] = ()
    """Each validation triplet's photometric loss (its mean is `photometric`)."""

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-ready dict."""
        return {
            "step": self.step,
            "holdout_abs_rel": self.holdout_abs_rel,
            "holdout_mae_m": self.holdout_mae_m,
            "photometric": self.photometric,
            "photometric_triplets": len(self.photometric_triplets),
        }


def _frames_done(count: int, limit: int) -> bool:
    return bool(limit) and count >= limit


def holdout_signal(
    system: SelfToFSystem,
    batches: DataLoader[dict[str, Any]],
    prepare: Prepare,
    max_frames: int,
    autocast: torch.dtype | None,
    cfg: HoldoutConfig | None = None,
    by_frame: bool = False,
) -> dict[str, float] | None:
    """Return the zone hold-out summary (`HoldoutScore.summary`) of the DepthNet on the target
    frames of `batches` (`prepare(batch)` moves and resizes one), at most `max_frames` (0: all).
    Seeded by each sample's `index`, so every call hides the same zones; `by_frame`: by the
    target frame's dataset row instead (`frame_rows`), as `selftof evaluate` and
    `TrainConfig.reserve_holdout_zones` hide them."""
    cfg = cfg or HoldoutConfig()
    score = HoldoutScore()
    frames = 0
    was_training = system.training
    system.eval()
    with torch.no_grad():
        for raw in batches:
            batch = prepare(raw)
            mid = batch["images"].shape[1] // 2
            zones = batch["tof_depth_m"][:, mid]
            valid = batch["tof_valid"][:, mid]
            rows = raw["frame_rows"][:, mid] if by_frame else raw["index"]
            hidden_np = hidden_zones(valid.cpu().numpy(), rows.numpy(), cfg.share, cfg.seed)
            hidden = torch.from_numpy(hidden_np).to(valid.device)
            shown = valid & ~hidden
            seen = torch.where(shown, zones, torch.zeros_like(zones))
            device = batch["images"].device
            with torch.autocast(
                device.type, dtype=autocast or torch.float32, enabled=bool(autocast)
            ):
                depth_m, _, _ = metric_depth(
                    system.depth_net, batch["images"][:, mid], seen[:, None], shown[:, None]
                )
            score.add(depth_m[:, 0].float().cpu().numpy(), zones.cpu().numpy(), hidden_np, cfg)
            frames += len(zones)
            if _frames_done(frames, max_frames):
                break
    system.train(was_training)
    return score.summary()


def photometric_triplets(
    system: SelfToFSystem,
    batches: DataLoader[dict[str, Any]],
    prepare: Prepare,
    max_frames: int,
    autocast: torch.dtype | None,
    masked: bool = False,
) -> list[float] | None:
    """Return the photometric loss term of each validation triplet, in the loader's order
    (self-supervised runs; None for other objectives or without triplets): the system's own, or
    with `masked` the per-pixel minimum over the sources, auto-masked (`masked_photometric`)."""
    if system.objective != "self_supervised":
        return None
    loss_cfg = masked_photometric(system.loss_cfg) if masked else None
    values: list[float] = []
    was_training = system.training
    system.eval()
    with torch.no_grad():
        for raw in batches:
            batch = prepare(raw)
            if batch["images"].shape[1] != 3:
                values = []
                break
            device = batch["images"].device
            for i in range(batch["images"].shape[0]):
                one = {k: v[i : i + 1] if torch.is_tensor(v) else v for k, v in batch.items()}
                with torch.autocast(
                    device.type, dtype=autocast or torch.float32, enabled=bool(autocast)
                ):
                    values.append(float(system(one, loss_cfg)["photometric"]))
            if _frames_done(len(values), max_frames):
                break
    system.train(was_training)
    return values or None


def photometric_fall(start: SignalPoint, point: SignalPoint) -> tuple[float, float]:
    """Return the share by which the photometric loss fell from `start` to `point`, and its
    standard error over the validation triplets (each triplet's fall, as a share of the start's
    mean; inf with fewer than two triplets measured at both). Needs both photometric losses."""
    if start.photometric is None or point.photometric is None or not start.photometric:
        raise ValueError("photometric_fall needs the photometric loss at both points")
    fall = 1.0 - point.photometric / start.photometric
    pairs = len(start.photometric_triplets)
    if pairs < 2 or len(point.photometric_triplets) != pairs:
        return fall, math.inf
    per_triplet = [
        (a - b) / start.photometric
        for a, b in zip(start.photometric_triplets, point.photometric_triplets, strict=True)
    ]
    mean = sum(per_triplet) / pairs
    variance = sum((x - mean) ** 2 for x in per_triplet) / (pairs - 1)
    return fall, math.sqrt(variance / pairs)


def blend_states(
    start: dict[str, torch.Tensor], last: dict[str, torch.Tensor], share: float
) -> dict[str, torch.Tensor]:
    """Return the weights `(1 - share) x start + share x last` of two state dicts of one network
    (every floating tensor, BatchNorm's running statistics too; others, such as BatchNorm's
    batch counts, are the last's). Between a fine-tune's two ends the blend keeps most of a gain
    and little of a loss (WiSE-FT; measured in docs/model-card.md, "The blend of start and
    last")."""
    if not 0.0 < share < 1.0:
        raise ValueError(f"a blend share must be in (0, 1), got {share}")
    if start.keys() != last.keys():
        raise ValueError("blend_states needs two state dicts of the same network")
    out: dict[str, torch.Tensor] = {}
    for name, value in last.items():
        first = start[name]
        if value.is_floating_point():
            mixed = first.detach().float().to(value.device) * (1.0 - share)
            out[name] = (mixed + value.detach().float() * share).to(value.dtype)
        else:
            out[name] = value.detach().clone()
    return out


def masked_photometric(loss_cfg: LossConfig) -> LossConfig:
    """Return `loss_cfg` with the per-pixel minimum over the sources and the auto-mask: the
    photometric error a depth change can move (Monodepth2's reasons for both: a pixel occluded
    or out of view in one source is scored by the other; one that no motion explains as well,
    a static camera, something moving with it, a textureless wall, is left out)."""
    return dataclasses.replace(loss_cfg, min_reprojection=True, auto_mask=True)


class BestKeeper:
    """Measure the signals at each validation; keep the weights best by the zone hold-out.

    The photometric loss is measured on `batches` (the validation triplets); the hold-out on
    `holdout_batches` when given (with `by_frame`: the run's reserved zones, hidden by frame
    row), else on `batches` too. `rule`: `best`, the best of every measurement; `start_or_last`,
    the latest measured weights unless their hold-out is worse than the start's or their
    photometric loss is not at least `min_photometric_gain` (a share) below the start's, then
    the start's (read `best_state` after the last measurement, with the system's weights still
    the last measured). Without a photometric loss (not self-supervised) the hold-out decides.
    With `masked_photometric` the photometric loss is measured masked (`masked_photometric`);
    without `require_holdout`, start_or_last lets the photometric loss decide alone. After the
    last measurement, `measure_blend` adds the blend of the start and the last weights as a
    third candidate.
    """

    def __init__(
        self,
        system: SelfToFSystem,
        batches: DataLoader[dict[str, Any]],
        prepare: Prepare,
        max_frames: int,
        autocast: torch.dtype | None,
        keep: bool,
        holdout_batches: DataLoader[dict[str, Any]] | None = None,
        by_frame: bool = False,
        rule: KeepRule = "best",
        min_photometric_gain: float = 0.0,
        masked_photometric: bool = False,
        require_holdout: bool = True,
        photometric_sigmas: float = 0.0,
    ) -> None:
        if rule not in KEEP_RULES:
            raise ValueError(f"unknown keep rule {rule!r}; choose from {KEEP_RULES}")
        if not 0.0 <= min_photometric_gain < 1.0:
            raise ValueError(f"min_photometric_gain must be in [0, 1), got {min_photometric_gain}")
        self.rule = rule
        self.min_photometric_gain = min_photometric_gain
        self.masked_photometric = masked_photometric
        self.require_holdout = require_holdout
        if not photometric_sigmas >= 0.0 or math.isinf(photometric_sigmas):
            raise ValueError(
                f"photometric_sigmas must be >= 0 and finite, got {photometric_sigmas}"
            )
        self.photometric_sigmas = photometric_sigmas
        self.system = system
        self.batches = batches
        self.holdout_batches = holdout_batches if holdout_batches is not None else batches
        self.by_frame = by_frame
        self.prepare = prepare
        self.max_frames = max_frames
        self.autocast = autocast
        self.keep = keep
        self.points: list[SignalPoint] = []
        self.best: SignalPoint | None = None
        self._best_state: dict[str, torch.Tensor] | None = None
        self._start: SignalPoint | None = None
        """start_or_last: the first measurable point, whose weights `_best_state` holds."""
        self.blend: SignalPoint | None = None
        """start_or_last with `measure_blend`: the blended weights' signals."""
        self.blend_share: float | None = None
        self._blend_state: dict[str, torch.Tensor] | None = None

    def _signals(self, step: int) -> SignalPoint:
        """Both signals of the system's weights as they are now."""
        holdout = holdout_signal(
            self.system,
            self.holdout_batches,
            self.prepare,
            self.max_frames,
            self.autocast,
            by_frame=self.by_frame,
        )
        photometric = photometric_triplets(
            self.system,
            self.batches,
            self.prepare,
            self.max_frames,
            self.autocast,
            masked=self.masked_photometric,
        )
        return SignalPoint(
            step,
            holdout["abs_rel"] if holdout else None,
            holdout["mae_m"] if holdout else None,
            None if photometric is None else sum(photometric) / len(photometric),
            tuple(photometric or ()),
        )

    def measure(self, step: int) -> SignalPoint:
        """Measure both signals now; keep the weights if they are the best so far."""
        point = self._signals(step)
        self.points.append(point)
        if not self.keep or point.holdout_abs_rel is None:
            return point
        if self.rule == "start_or_last":
            if self._start is None:
                self._start = point
                self._best_state = copy.deepcopy(self.system.state_dict())
            self.best = point if self.confirms(point) else self._start
            return point
        best = self.best.holdout_abs_rel if self.best is not None else None
        if best is None or point.holdout_abs_rel < best:
            self.best = point
            self._best_state = copy.deepcopy(self.system.state_dict())
        return point

    def measure_blend(self, share: float) -> SignalPoint | None:
        """start_or_last, after the last measurement: measure the blend of the starting and the
        last weights (`blend_states`, `share` of the last) and keep, of the last and the blended
        weights, the confirmed one with the lower photometric loss (neither: the start). The
        system's weights stay the last. None (nothing measured) unless the run trained a step
        since a start measured at step 0 (a resumed run's first measurement is not its start)
        and the photometric loss is measurable."""
        start, state = self._start, self._best_state
        if (
            self.rule != "start_or_last"
            or not self.keep
            or start is None
            or state is None
            or start.step != 0
            or start.photometric is None
            or self.points[-1] is start
        ):
            return None
        last = self.points[-1]
        last_state = copy.deepcopy(self.system.state_dict())
        blended = blend_states(state, last_state, share)
        self.system.load_state_dict(blended)
        try:
            point = self._signals(last.step)
        finally:
            self.system.load_state_dict(last_state)
        if point.photometric is None:
            return None
        self.blend, self.blend_share, self._blend_state = point, share, blended
        confirmed = [p for p in (last, point) if self.confirms(p) and p.photometric is not None]
        self.best = min(confirmed, key=lambda p: float(p.photometric or 0.0), default=start)
        return point

    def kept_weights(self) -> Literal["start", "last", "blend"] | None:
        """start_or_last: which weights `best_state` holds (None for the rule `best`)."""
        if self.rule != "start_or_last" or self.best is None:
            return None
        if self.best is self._start:
            return "start"
        return "blend" if self.best is self.blend else "last"

    def confirms(self, point: SignalPoint) -> bool:
        """start_or_last: whether `point` may replace the start: its hold-out is not worse
        (with `require_holdout`) and its photometric loss fell by at least
        `min_photometric_gain` (the start itself: yes)."""
        start = self._start
        if start is None or point is start:
            return True
        holdouts = (start.holdout_abs_rel, point.holdout_abs_rel)
        if (
            self.require_holdout
            and holdouts[0] is not None
            and holdouts[1] is not None
            and holdouts[1] > holdouts[0]
        ):
            return False
        if self.min_photometric_gain and start.photometric and point.photometric is not None:
            fall, se = photometric_fall(start, point)
            if fall < self.min_photometric_gain:
                return False
            return not self.photometric_sigmas or fall >= self.photometric_sigmas * se
        return True

    def _fall_report(self, point: SignalPoint, prefix: str = "") -> dict[str, float]:
        """The photometric fall from the first point to `point` and its standard error (none
        when either is unmeasured; a standard error of inf is left out: not JSON)."""
        first = self.points[0]
        if first.photometric is None or point.photometric is None or not first.photometric:
            return {}
        fall, se = photometric_fall(first, point)
        out = {f"{prefix}photometric_fall": fall}
        if math.isfinite(se):
            out[f"{prefix}photometric_fall_se"] = se
        return out

    def best_state(self) -> dict[str, torch.Tensor] | None:
        """Return the kept weights (None when not keeping, or nothing was measurable)."""
        kept = self.kept_weights()
        if kept == "blend":
            return self._blend_state
        if kept == "last":
            return self.system.state_dict()  # the last measured weights, as they are now
        return self._best_state

    def report(self) -> dict[str, Any] | None:
        """Return {"start", "best", "last", "kept"} points (None before any measurement), with
        start_or_last which weights were kept (`kept_weights`) and the blend's point if
        measured."""
        if not self.points:
            return None
        blend: dict[str, Any] = {}
        if self.blend is not None:
            blend = {
                "blend": self.blend.to_dict(),
                "blend_share": self.blend_share,
                **self._fall_report(self.blend, "blend_"),
            }
        return {
            "start": self.points[0].to_dict(),
            "best": self.best.to_dict() if self.best is not None else None,
            "last": self.points[-1].to_dict(),
            "kept": self.keep and self.best is not None,
            "rule": self.rule,
            "min_photometric_gain": self.min_photometric_gain,
            "photometric": "masked" if self.masked_photometric else "loss",
            "require_holdout": self.require_holdout,
            "photometric_sigmas": self.photometric_sigmas,
            "kept_weights": self.kept_weights() if self.keep else None,
            **self._fall_report(self.points[-1]),
            **blend,
        }
