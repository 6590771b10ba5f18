"""pose_source=aligned: relative poses by direct photometric alignment on the init model's depth,
found before the run, kept for a resume, and refused without a model to align on."""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pytest
import torch
import torch.nn.functional as F
from trainkit import tiny_train_config

from selftof.data.dataset import TripletDataset
from selftof.errors import UsageError
from selftof.evaluation.pose import rotation_error_deg, translation_direction_error_deg
from selftof.geometry import ShapeError
from selftof.geometry.pose import se3_from_axis_angle
from selftof.geometry.warp import inverse_warp
from selftof.inference.evaluate import EvaluateConfig
from selftof.inference.evaluate_run import run_evaluation
from selftof.io.checkpoint import load_checkpoint
from selftof.losses import total as total_loss_module
from selftof.models.loading import init_pose_trained
from selftof.train import pose_alignment
from selftof.train import trainer as trainer_module
from selftof.train.config import finetune_settings
from selftof.train.pose_alignment import (
    AlignedPoses,
    AlignedTriplets,
    align_relative_poses,
    align_triplets,
    motion_ambiguity,
)
from selftof.train.selection import blend_states
from selftof.train.system import SelfToFSystem
from selftof.train.trainer import (
    ALIGNED_POSES_FILE,
    TRAIN_AMBIGUITY,
    TrainError,
    measured_val_triplets,
    train,
)

SIZE = 64


def _scene(seed: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """A textured source image, a slanted-plane depth (m) and intrinsics, 64x64."""
    gen = torch.Generator().manual_seed(seed)
    coarse = torch.rand(1, 3, 8, 8, generator=gen)
    fine = torch.rand(1, 3, 32, 32, generator=gen)
    image = 0.6 * F.interpolate(coarse, size=(SIZE, SIZE), mode="bicubic", align_corners=False)
    image = image + 0.4 * F.interpolate(fine, size=(SIZE, SIZE), mode="bilinear")
    u = torch.linspace(0.0, 1.0, SIZE).reshape(1, 1, 1, SIZE)
    depth = (2.0 + 1.0 * u).expand(1, 1, SIZE, SIZE).contiguous()
    K = torch.tensor([[[60.0, 0.0, 31.5], [0.0, 60.0, 31.5], [0.0, 0.0, 1.0]]])
    return image.clamp(0, 1), depth, K


def test_alignment_recovers_a_known_motion() -> None:
    source, depth, K = _scene(0)
    truth = se3_from_axis_angle(
        torch.tensor([[0.01, -0.015, 0.005]]), torch.tensor([[0.08, -0.02, 0.03]])
    )
    target = inverse_warp(source, depth, K, truth).image  # what the target camera sees
    result = align_relative_poses(target, source, depth, K)
    pred = result.src_T_tgt.double().numpy()[0]
    true = truth.double().numpy()[0]
    assert rotation_error_deg(pred, true)[0] < 0.2
    assert translation_direction_error_deg(pred[:3, 3], true[:3, 3])[0] < 5.0
    assert math.isclose(np.linalg.norm(pred[:3, 3]), np.linalg.norm(true[:3, 3]), rel_tol=0.1)
    assert float(result.error[0]) < 0.5 * float(result.identity_error[0])


def test_pairs_of_a_batch_are_aligned_independently() -> None:
    source, depth, K = _scene(1)
    motions = [
        se3_from_axis_angle(torch.tensor([[0.0, 0.01, 0.0]]), torch.tensor([[0.05, 0.0, 0.0]])),
        torch.eye(4)[None],
    ]
    targets = torch.cat([inverse_warp(source, depth, K, m).image for m in motions])
    both = align_relative_poses(
        targets, source.repeat(2, 1, 1, 1), depth.repeat(2, 1, 1, 1), K.repeat(2, 1, 1)
    )
    alone = align_relative_poses(targets[1:], source, depth, K)
    assert torch.allclose(both.src_T_tgt[1], alone.src_T_tgt[0], atol=1e-5)
    assert float(both.src_T_tgt[1, :3, 3].norm()) < 0.01  # no motion found where there is none


def test_motion_ambiguity_is_low_on_texture_and_infinite_without_it() -> None:
    source, depth, K = _scene(3)
    axis_angle, translation = torch.tensor([[0.0, 0.01, 0.0]]), torch.tensor([[0.06, 0.0, 0.02]])
    target = inverse_warp(source, depth, K, se3_from_axis_angle(axis_angle, translation)).image
    target = target + 0.01 * torch.randn(target.shape, generator=torch.Generator().manual_seed(0))
    textured = align_relative_poses(target, source, depth, K)
    assert float(textured.ambiguity[0]) < 0.3
    # The same motion measured at the true pose: the texture pins it down there too.
    at_truth = motion_ambiguity(target, source, depth, K, axis_angle, translation)
    assert 0 < float(at_truth[0]) < 0.3
    # A plain grey wall: no motion raises the error, so nothing is pinned down.
    grey = torch.full_like(source, 0.5)
    assert math.isinf(float(motion_ambiguity(grey, grey, depth, K, axis_angle, translation)[0]))
    # A camera standing still has no translation to know.
    still = motion_ambiguity(source, source, depth, K, torch.zeros(1, 3), torch.zeros(1, 3))
    assert math.isinf(float(still[0]))
    # A weaker texture leaves the motion less certain.
    faint = 0.5 + 0.1 * (source - 0.5)
    faint_target = inverse_warp(faint, depth, K, se3_from_axis_angle(axis_angle, translation)).image
    weaker = motion_ambiguity(faint_target, faint, depth, K, axis_angle, translation)
    assert float(weaker[0]) > float(at_truth[0])


def _fine_scene() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """A texture of pixel-sized noise (a narrow basin of convergence), a slanted-plane depth and
    intrinsics, 64x64."""
    gen = torch.Generator().manual_seed(4)
    image = torch.rand(1, 3, SIZE, SIZE, generator=gen)
    u = torch.linspace(0.0, 1.0, SIZE).reshape(1, 1, 1, SIZE)
    depth = (2.0 + 1.0 * u).expand(1, 1, SIZE, SIZE).contiguous()
    K = torch.tensor([[[60.0, 0.0, 31.5], [0.0, 60.0, 31.5], [0.0, 0.0, 1.0]]])
    return image, depth, K


def _motion(size: float) -> torch.Tensor:
    """A sideways move with a turn, `size` times 12 cm and 2.3 degrees."""
    return se3_from_axis_angle(
        torch.tensor([[0.0, 0.04 * size, 0.0]]), torch.tensor([[0.12 * size, 0.0, 0.03 * size]])
    )


def test_a_start_near_the_motion_finds_what_the_identity_misses() -> None:
    source, depth, K = _fine_scene()
    truth = _motion(2.0)
    target = inverse_warp(source, depth, K, truth).image
    from_identity = align_relative_poses(target, source, depth, K)
    started = align_relative_poses(target, source, depth, K, init_src_T_tgt=_motion(1.4))
    true = truth.double().numpy()[0]
    assert rotation_error_deg(from_identity.src_T_tgt.double().numpy()[0], true)[0] > 1.0
    assert rotation_error_deg(started.src_T_tgt.double().numpy()[0], true)[0] < 0.1
    assert float(started.error[0]) < 0.1 * float(from_identity.error[0])
    with pytest.raises(ShapeError, match="init_src_T_tgt"):
        align_relative_poses(target, source, depth, K, init_src_T_tgt=torch.eye(4))


def test_pairs_left_far_off_are_aligned_again_from_the_others_motions(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Triplets 0-3 move 12 cm (found from the identity), 4 and 5 move 24 cm (not): the second
    pass starts those at the motion of the others that fits best and finds theirs."""
    source, depth, K = _fine_scene()
    sizes = [1.0, 1.0, 1.1, 0.9, 2.0, 2.0]
    targets = [inverse_warp(source, depth, K, _motion(size)).image[0] for size in sizes]

    def target_depth(
        _net: Any, items: list[int], _device: Any
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        images = torch.stack([torch.stack([source[0], targets[i], source[0]]) for i in items])
        count = len(items)
        return images, K.expand(count, 3, 3), depth.expand(count, 1, SIZE, SIZE)

    monkeypatch.setattr(pose_alignment, "_target_depth", target_depth)
    calls = []
    original = pose_alignment.align_relative_poses

    def counted(*args: Any, **kwargs: Any) -> Any:
        calls.append(kwargs.get("init_src_T_tgt") is not None)
        return original(*args, **kwargs)

    monkeypatch.setattr(pose_alignment, "align_relative_poses", counted)
    aligned = align_triplets(torch.nn.Identity(), list(range(len(sizes))), batch_size=4)  # type: ignore[arg-type]
    assert calls == [False, False, False, False, True]  # 2 batches x 2 sources, then 1 retry batch
    for row, size in enumerate(sizes):
        for slot in (0, 2):
            src_T_tgt = np.linalg.inv(aligned.world_T_cam[row, slot])
            true = _motion(size).double().numpy()[0]
            assert rotation_error_deg(src_T_tgt, true)[0] < 0.1, (row, slot)
    assert aligned.error.max() < 0.01


class _FixedPoseNet(torch.nn.Module):
    """A stand-in PoseNet that predicts one motion for every pair."""

    def __init__(self, motion: torch.Tensor) -> None:
        super().__init__()
        self.motion = motion

    def src_T_tgt(self, target: torch.Tensor, *_: Any) -> torch.Tensor:
        return self.motion.expand(len(target), 4, 4)


@pytest.mark.parametrize("near", [True, False], ids=["near", "far-off"])
def test_a_pose_net_starts_the_alignment_where_it_fits_better_than_no_motion(
    monkeypatch: pytest.MonkeyPatch, near: bool
) -> None:
    """A 24 cm move the identity misses: a PoseNet near it starts each pair there and the first
    pass finds it; one far off (half a metre back) fits worse than no motion and leaves the
    identity start."""
    source, depth, K = _fine_scene()
    target = inverse_warp(source, depth, K, _motion(2.0)).image[0]

    def target_depth(
        _net: Any, items: list[dict[str, Any]], _device: Any
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        count = len(items)
        images = torch.stack([source[0], target, source[0]]).expand(count, -1, -1, -1, -1)
        return images, K.expand(count, 3, 3), depth.expand(count, 1, SIZE, SIZE)

    monkeypatch.setattr(pose_alignment, "_target_depth", target_depth)
    zones = {"tof_depth_m": torch.ones(3, 8, 8), "tof_valid": torch.ones(3, 8, 8, dtype=torch.bool)}
    triplets = [zones, zones]
    back = se3_from_axis_angle(torch.zeros(1, 3), torch.tensor([[0.0, 0.0, -0.5]]))
    net = _FixedPoseNet(_motion(1.4) if near else back).train()
    started = align_triplets(torch.nn.Identity(), triplets, retry=False, pose_net=net)  # type: ignore[arg-type]
    assert net.training  # its mode is given back
    plain = align_triplets(torch.nn.Identity(), triplets, retry=False)  # type: ignore[arg-type]
    true = _motion(2.0).double().numpy()[0]
    errors = [
        rotation_error_deg(np.linalg.inv(aligned.world_T_cam[0, 2]), true)[0]
        for aligned in (plain, started)
    ]
    assert errors[0] > 1.0  # from the identity: missed
    if near:
        assert errors[1] < 0.1 and started.error.max() < 0.1 * plain.error.min()
    else:
        np.testing.assert_array_equal(started.world_T_cam, plain.world_T_cam)


def test_alignment_checks_its_inputs() -> None:
    source, depth, K = _scene(2)
    with pytest.raises(ShapeError, match="same"):
        align_relative_poses(source, source[:, :, :32], depth, K)
    with pytest.raises(ShapeError, match="depth_m"):
        align_relative_poses(source, source, depth[:, :, :32], K)


def test_aligned_triplet_poses_are_triplet_local(tiny_dataset: Path, init_run: Path) -> None:
    system = SelfToFSystem(tiny_train_config().model, tiny_train_config().loss)
    system.load_state_dict(load_checkpoint(init_run)["model"])
    system.depth_net.train()
    triplets = TripletDataset(tiny_dataset, "train", poses=True)
    result = align_triplets(system.depth_net, triplets, steps=20)
    assert system.depth_net.training  # its mode is given back
    assert result.world_T_cam.shape == (len(triplets), 3, 4, 4)
    assert np.allclose(result.world_T_cam[:, 1], np.eye(4))  # the target at the identity
    assert np.all(result.error <= result.identity_error + 1e-6)
    wrapped = AlignedPoses(triplets, result.world_T_cam)
    assert torch.equal(wrapped[0]["world_T_cam"], torch.from_numpy(result.world_T_cam[0]))
    with pytest.raises(ShapeError, match="poses"):
        AlignedPoses(triplets, result.world_T_cam[:-1])


def test_aligned_fine_tune_saves_its_poses_and_resumes_with_them(
    tiny_dataset: Path, init_run: Path, tmp_path: Path
) -> None:
    cfg = tiny_train_config(
        max_steps=1, pose_source="aligned", align_steps=5, align_max_ambiguity=0.0
    )
    assert cfg.keep_blend == 0.0  # the blend is measured only when asked for
    cfg, _ = finetune_settings(cfg, set(), pose_trained=False)
    cfg = dataclasses.replace(cfg, keep_blend=0.5)
    assert cfg.keep_best == "start_or_last" and cfg.reserve_holdout_zones  # ALIGNED_POSE_FINETUNE
    assert cfg.optim.freeze_depth_steps == 0 and cfg.loss.smoothness_weight == 0.1
    notices: list[str] = []
    run = tmp_path / "run"
    summary = train([tiny_dataset], run, cfg, init=init_run, notice=notices.append)
    assert summary.steps == 1
    assert any(n.startswith("aligned ") and "photometric error" in n for n in notices)
    val_triplets = len(TripletDataset(tiny_dataset, "val"))
    few_val = [n for n in notices if "confirms this fine-tune is measured on only" in n]
    assert bool(few_val) == (val_triplets < cfg.batch_size)
    with np.load(run / ALIGNED_POSES_FILE) as saved:
        poses = saved["train"]
    assert poses.shape == (len(TripletDataset(tiny_dataset, "train")), 3, 4, 4)
    before = load_checkpoint(init_run)["model"]
    saved_model = load_checkpoint(run / "model.pt")
    after = saved_model["model"]
    assert all(after[k].equal(v) for k, v in before.items() if k.startswith("pose_net."))
    assert saved_model["pose_trained"] is False and not init_pose_trained(run / "model.pt")
    selected = saved_model["selection"]
    assert selected["photometric"] == "masked" and selected["require_holdout"] is False
    # The blend of the two ends is measured as a third candidate, logged and, if kept, saved.
    assert selected["blend_share"] == 0.5 and selected["blend"]["step"] == 1
    assert any(n.startswith("measured the blend of the starting and last weights") for n in notices)
    logged = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["blend_share"] for r in logged if r["kind"] == "blend"] == [0.5]
    last = load_checkpoint(run / "checkpoints" / "last.pt")["model"]
    kept = {"start": before, "last": last, "blend": blend_states(before, last, 0.5)}
    want = kept[selected["kept_weights"]]
    assert all(torch.allclose(after[k].float(), want[k].float()) for k in want)
    # ... so an evaluation gives no pose errors for it, and says why.
    eval_cfg = EvaluateConfig(methods=("selftof",), max_frames=2, figure_frames=0)
    evaluated = run_evaluation(tiny_dataset, eval_cfg, out_dir=tmp_path / "eval", model=run)
    assert not evaluated.pose_rows and "never trained" in (evaluated.pose_note or "")

    longer = dataclasses.replace(cfg, max_steps=2)
    resumed = train([tiny_dataset], run, longer, resume=True, notice=notices.append)
    assert resumed.steps == 2
    resumed_selection = load_checkpoint(run / "model.pt")["selection"]
    assert "blend" not in resumed_selection  # no start measured after a resume: nothing to blend
    assert sum(n.startswith("measured the blend") for n in notices) == 1
    splits = [name for name in saved.files if name != TRAIN_AMBIGUITY]
    assert sum(n.startswith("aligned ") for n in notices) == len(splits)  # not aligned again
    (run / ALIGNED_POSES_FILE).unlink()
    with pytest.raises(TrainError, match="poses its start aligned"):
        train([tiny_dataset], run, longer, resume=True)


def test_only_the_validation_triplets_a_run_reads_are_aligned(
    tiny_dataset: Path, init_run: Path, tmp_path: Path
) -> None:
    items = list(range(100))
    read = [
        len(measured_val_triplets(items, tiny_train_config(val_max_frames=m), b))  # type: ignore[arg-type]
        for m, b in [(64, 8), (64, 6), (0, 8), (200, 8)]
    ]
    assert read == [64, 66, 100, 100]
    val_triplets = len(TripletDataset(tiny_dataset, "val"))
    assert val_triplets > 1  # so a cap of one batch of one leaves some out
    cfg = tiny_train_config(
        max_steps=1, pose_source="aligned", align_steps=2, align_max_ambiguity=0.0
    )
    cfg, _ = finetune_settings(cfg, {"val_max_frames"}, pose_trained=False)
    run = tmp_path / "run"
    train(
        [tiny_dataset], run, dataclasses.replace(cfg, val_max_frames=1, batch_size=1), init=init_run
    )
    with np.load(run / ALIGNED_POSES_FILE) as saved:
        assert saved["val"].shape == (1, 3, 4, 4)


def test_a_long_alignment_says_how_far_it_is_and_a_cap_spaces_the_triplets(
    tiny_dataset: Path, init_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    train_triplets = len(TripletDataset(tiny_dataset, "train"))
    assert train_triplets > 2
    original = trainer_module.align_triplets

    def slow(*args: Any, progress: Callable[[int, int], None], **kwargs: Any) -> Any:
        progress(1, 40)  # as if 1 of 40 were done after a long while
        return original(*args, progress=progress, **kwargs)

    monkeypatch.setattr(trainer_module, "align_triplets", slow)
    monkeypatch.setattr(trainer_module, "ALIGN_NEWS_S", 0.0)
    monkeypatch.setattr(trainer_module, "ALIGN_LONG_MIN", -1.0)
    cfg = tiny_train_config(
        max_steps=1, pose_source="aligned", align_steps=2, align_max_ambiguity=0.0
    )
    cfg, _ = finetune_settings(cfg, set(), pose_trained=False)
    notices: list[str] = []
    run = tmp_path / "run"
    train([tiny_dataset], run, cfg, init=init_run, notice=notices.append)
    news = [n for n in notices if n.startswith("aligned 1/40 train triplets in ")]
    assert news and "min left" in news[0] and "align_max_triplets=N" in news[0]
    capped = dataclasses.replace(cfg, align_max_triplets=2)
    notices.clear()
    train([tiny_dataset], tmp_path / "capped", capped, init=init_run, notice=notices.append)
    said = f"aligning and training on 2 of the {train_triplets} training triplets, evenly spaced"
    assert any(n.startswith(said) for n in notices)
    assert not any("align_max_triplets=N" in n for n in notices)  # a cap is set: no hint
    with np.load(tmp_path / "capped" / ALIGNED_POSES_FILE) as saved:
        assert saved["train"].shape == (2, 3, 4, 4)
    with pytest.raises(UsageError, match="align_max_triplets"):
        dataclasses.replace(cfg, align_max_triplets=-1)


def test_a_fine_tune_says_when_few_validation_triplets_confirm_it(
    tiny_dataset: Path, init_run: Path, tmp_path: Path
) -> None:
    val_triplets = len(TripletDataset(tiny_dataset, "val"))
    cfg = tiny_train_config(
        max_steps=1, pose_source="aligned", align_steps=2, align_max_ambiguity=0.0
    )
    cfg, _ = finetune_settings(cfg, set(), pose_trained=False)
    for batch, said in [(val_triplets + 1, True), (val_triplets, False)]:
        notices: list[str] = []
        train(
            [tiny_dataset],
            tmp_path / f"b{batch}",
            dataclasses.replace(cfg, batch_size=batch),
            init=init_run,
            notice=notices.append,
        )
        warned = [n for n in notices if "confirms this fine-tune is measured on only" in n]
        assert bool(warned) == said
        if said:
            assert f"only {val_triplets} validation triplet" in warned[0]
            assert "smaller --stride" in warned[0]


def _scripted_ambiguity(
    monkeypatch: pytest.MonkeyPatch, per_triplet: list[float] | npt.NDArray[np.float64]
) -> Callable[..., AlignedTriplets]:
    """Make the trainer's alignment quick (2 steps) and its training triplets' motion
    ambiguities `per_triplet` (one per triplet for both sources, or (N, 2); the validation
    split's stay as aligned)."""
    real = trainer_module.align_triplets

    def scripted(net: Any, triplets: Any, *args: Any, **kwargs: Any) -> AlignedTriplets:
        kwargs["steps"] = 2
        result = real(net, triplets, *args, **kwargs)
        if len(result.ambiguity) != len(per_triplet):
            return result
        ambiguity = np.asarray(per_triplet, np.float64)
        if ambiguity.ndim == 1:
            ambiguity = np.repeat(ambiguity[:, None], 2, axis=1)
        return dataclasses.replace(result, ambiguity=ambiguity)

    monkeypatch.setattr(trainer_module, "align_triplets", scripted)
    return scripted


def test_fine_tune_leaves_out_triplets_whose_motion_the_images_do_not_pin(
    tiny_dataset: Path, init_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    total = len(TripletDataset(tiny_dataset, "train"))
    per_triplet = [0.1 if i % 2 else math.inf for i in range(total)]
    _scripted_ambiguity(monkeypatch, per_triplet)
    base = tiny_train_config(max_steps=2, pose_source="aligned", keep_best="off")
    notices: list[str] = []
    some = train(
        [tiny_dataset],
        tmp_path / "some",
        dataclasses.replace(base, align_max_ambiguity=0.3),
        init=init_run,
        notice=notices.append,
    )
    kept = sum(a <= 0.3 for a in per_triplet)
    assert some.steps == 2
    assert any(f"training on the {kept} of {total} triplets" in n for n in notices)
    with np.load(tmp_path / "some" / ALIGNED_POSES_FILE) as saved:
        assert np.array_equal(saved[TRAIN_AMBIGUITY][:, 0], per_triplet)  # kept for a resume
    # Fewer pinned down than a batch (2 here): no step, and model.pt holds the start weights.
    notices.clear()
    few = [0.1] + [math.inf] * (total - 1)
    _scripted_ambiguity(monkeypatch, few)
    none = train(
        [tiny_dataset],
        tmp_path / "none",
        dataclasses.replace(base, align_max_ambiguity=0.3),
        init=init_run,
        notice=notices.append,
    )
    assert none.steps == 0 and any("1 of the" in n and "trains no step" in n for n in notices)
    start = load_checkpoint(init_run)["model"]
    after = load_checkpoint(tmp_path / "none" / "model.pt")["model"]
    assert all(after[k].equal(v) for k, v in start.items())
    # The gate off: every triplet trains.
    notices.clear()
    off = train(
        [tiny_dataset],
        tmp_path / "off",
        dataclasses.replace(base, align_max_ambiguity=0.0),
        init=init_run,
        notice=notices.append,
    )
    assert off.steps == 2 and not any("pin" in n for n in notices)
    for nonsense in (-0.1, math.inf, math.nan):
        with pytest.raises(UsageError, match="align_max_ambiguity"):
            tiny_train_config(pose_source="aligned", align_max_ambiguity=nonsense)


def test_either_trains_the_triplets_with_one_pinned_source_on_that_source_alone(
    tiny_dataset: Path, init_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    total = len(TripletDataset(tiny_dataset, "train"))
    # Triplet i: both sources pinned (i % 3 == 0), only the later one (1), neither (2).
    rows = {0: (0.1, 0.1), 1: (math.inf, 0.2), 2: (math.inf, 0.5)}
    ambiguity = np.array([rows[i % 3] for i in range(total)], np.float64)
    seen: list[torch.Tensor | None] = []
    real_loss = total_loss_module.photometric_loss

    def spy(*args: Any, **kwargs: Any) -> torch.Tensor:
        seen.append(args[6] if len(args) > 6 else kwargs.get("source_used"))
        return real_loss(*args, **kwargs)

    monkeypatch.setattr(total_loss_module, "photometric_loss", spy)
    base = tiny_train_config(
        max_steps=2, batch_size=2, pose_source="aligned", keep_best="off", val_every_steps=0
    )
    both_count = sum(i % 3 == 0 for i in range(total))
    either_count = sum(i % 3 != 2 for i in range(total))
    assert both_count >= 2 and either_count > both_count
    assert base.align_pinned == "either"  # the default
    notices: list[str] = []
    _scripted_ambiguity(monkeypatch, ambiguity)
    both = dataclasses.replace(base, align_pinned="both")
    train([tiny_dataset], tmp_path / "both", both, init=init_run, notice=notices.append)
    assert any(f"training on the {both_count} of {total} triplets whose" in n for n in notices)
    assert seen and all(flags is None for flags in seen)
    notices.clear()
    seen.clear()
    either = dataclasses.replace(base, align_pinned="either")
    result = train(
        [tiny_dataset], tmp_path / "either", either, init=init_run, notice=notices.append
    )
    assert result.steps == 2
    pinned_sources = 2 * both_count + (either_count - both_count)
    assert any(
        f"training on the {either_count} of {total} triplets with a source whose" in n
        and f"{pinned_sources} of their {2 * either_count} sources warp" in n
        for n in notices
    )
    # Only the later sources pinned: every trained triplet warps that one alone.
    seen.clear()
    _scripted_ambiguity(monkeypatch, np.array([rows[1 + i % 2] for i in range(total)]))
    train([tiny_dataset], tmp_path / "later", either, init=init_run)
    flags = [f for f in seen if f is not None]
    assert len(flags) == 2  # one per step
    for batch_flags in flags:
        assert batch_flags.tolist() == [[False, True], [False, True]]
    for nonsense in ("all", "", "Both"):
        with pytest.raises(UsageError, match="align_pinned must be both or either"):
            tiny_train_config(pose_source="aligned", align_pinned=nonsense)


def test_aligned_poses_need_a_model_to_align_on(tiny_dataset: Path, tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="align_steps must be >= 1"):
        tiny_train_config(pose_source="aligned", align_steps=0)
    with pytest.raises(TrainError, match="give --init"):
        train([tiny_dataset], tmp_path / "run", tiny_train_config(pose_source="aligned"))
    assert not (tmp_path / "run").exists()
