"""The masked validation photometric loss a fine-tune confirms a change by
(`keep_photometric=masked`): pixels that one source cannot explain (occluded, out of view) are
scored by the other source, and pixels no motion explains as well are left out, so they do not
dilute the signal; the loss's own photometric term counts them."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from trainkit import tiny_train_config

from selftof.data.dataset import TripletDataset
from selftof.errors import UsageError
from selftof.train.config import TrainConfig
from selftof.train.selection import masked_photometric, photometric_triplets
from selftof.train.system import SelfToFSystem


def _still_batch(dataset: Path) -> dict[str, torch.Tensor]:
    """Two triplets whose three frames are the target's image, with no recorded motion."""
    data = TripletDataset(dataset, "train", poses=True)
    items = [data[i] for i in range(2)]
    batch = {key: torch.stack([item[key] for item in items]) for key in items[0]}
    batch["images"] = batch["images"][:, 1:2].repeat(1, 3, 1, 1, 1).clone()
    batch["world_T_cam"] = torch.eye(4, dtype=torch.float64).expand(2, 3, 4, 4).clone()
    return batch


def _signals(system: SelfToFSystem, batch: dict[str, torch.Tensor]) -> tuple[float, float]:
    means = []
    for masked in (False, True):
        values = photometric_triplets(system, [batch], lambda b: b, 0, None, masked=masked)  # type: ignore[arg-type]
        assert values is not None and len(values) == 2  # one per triplet
        means.append(sum(values) / len(values))
    return means[0], means[1]


def test_a_region_one_source_cannot_explain_moves_the_loss_but_not_the_masked_signal(
    tiny_dataset: Path,
) -> None:
    torch.manual_seed(0)
    cfg = tiny_train_config()
    system = SelfToFSystem(cfg.model, cfg.loss, pose_source="dataset")
    batch = _still_batch(tiny_dataset)
    loss_before, masked_before = _signals(system, batch)

    # The earlier source sees something else over a third of the picture (an occluder).
    h = batch["images"].shape[-2]
    batch["images"][:, 0, :, : h // 3] = torch.rand_like(batch["images"][:, 0, :, : h // 3])
    loss_after, masked_after = _signals(system, batch)

    assert loss_after > loss_before + 0.01
    assert masked_after == pytest.approx(masked_before, abs=1e-6)
    assert masked_after == pytest.approx(0.0, abs=1e-6)  # the later source is the target


def test_masked_photometric_changes_only_the_photometric_settings() -> None:
    loss = tiny_train_config().loss
    masked = masked_photometric(loss)
    assert masked.min_reprojection and masked.auto_mask
    assert masked.ssim_weight == loss.ssim_weight
    assert masked.depth_consistency_weight == loss.depth_consistency_weight
    assert not loss.min_reprojection and not loss.auto_mask  # the run's own are untouched


def test_keep_photometric_takes_only_masked_or_loss() -> None:
    assert TrainConfig().keep_photometric == "masked"
    with pytest.raises(UsageError, match="keep_photometric must be masked or loss"):
        TrainConfig(keep_photometric="median")  # type: ignore[arg-type]
