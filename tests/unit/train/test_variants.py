"""The variant registry: each variant is the documented change, applies to every training preset,
and takes an optimiser step on the CPU; the registry is data that imports nothing of the trainer."""

from __future__ import annotations

import ast
import dataclasses
from pathlib import Path

import pytest
import torch
from trainkit import tiny_train_config

from selftof.data.dataset import TripletDataset
from selftof.errors import UsageError
from selftof.losses.config import LossConfig
from selftof.models.config import MODEL_PRESETS
from selftof.train import variants as variants_module
from selftof.train.config import TRAIN_PRESETS, TrainConfig, apply_variant, train_preset
from selftof.train.schedule import param_groups
from selftof.train.system import SelfToFSystem
from selftof.train.variants import VARIANTS, variant

ROWS = [name for name, v in VARIANTS.items() if v.row]
"""The ablation rows and switches (the model presets have no row)."""


def _model_fields(cfg: object) -> dict[str, object]:
    fields = dataclasses.asdict(cfg)  # type: ignore[call-overload]
    fields.pop("name")
    return dict(fields)


@pytest.mark.parametrize("preset", sorted(TRAIN_PRESETS))
@pytest.mark.parametrize("name", list(VARIANTS))
def test_every_variant_applies_to_every_training_preset(preset: str, name: str) -> None:
    cfg = train_preset(preset, name)
    assert cfg.model.name == name
    assert cfg.preset == preset
    # The training preset's own settings stay (size, batch, schedule).
    base = TRAIN_PRESETS[preset]()
    assert (cfg.height, cfg.batch_size, cfg.epochs) == (base.height, base.batch_size, base.epochs)


def test_table_one_adds_one_component_per_row() -> None:
    rows = {n: train_preset("cpu", n) for n in ("td", "td-dc", "td-dc-ms", "td-dc-mms")}
    selftof = train_preset("cpu", "td-dc-mms-tp")
    for cfg in rows.values():
        assert cfg.model.tof_encoder == "dense" and cfg.model.fusion == "add"
        assert not cfg.model.pose_uses_tof
    assert rows["td"].loss.depth_consistency_weight == 0.0
    paper_w_dc = LossConfig().depth_consistency_weight
    assert all(rows[n].loss.depth_consistency_weight == paper_w_dc for n in list(rows)[1:])
    recovery = [rows[n].model.scale_recovery for n in rows]
    assert recovery == ["none", "none", "ms", "mms"]
    assert _model_fields(selftof.model) == _model_fields(MODEL_PRESETS["selftof"])
    assert selftof.loss == LossConfig()
    baseline = train_preset("cpu", "baseline").model
    assert _model_fields(baseline) == _model_fields(MODEL_PRESETS["monodepth2"])


def test_supervised_row_is_the_td_network_on_ground_truth() -> None:
    cfg = train_preset("cpu", "td-s")
    assert cfg.objective == "supervised"
    td = train_preset("cpu", "td").model
    assert dataclasses.replace(cfg.model, scale_recovery="none", name="td") == td
    assert cfg.model.scale_recovery == "mms"  # metric: the paper's SA = Yes


def test_selftof_star_rows_change_one_part_each() -> None:
    selftof = MODEL_PRESETS["selftof"]
    star = MODEL_PRESETS["selftof-star"]
    sde = train_preset("cpu", "sde").model
    gff = train_preset("cpu", "gff").model
    assert (sde.tof_encoder, sde.fusion) == ("submanifold", "add")
    assert (gff.tof_encoder, gff.fusion) == ("dense", "gff")
    assert _model_fields(train_preset("cpu", "sde-gff").model) == _model_fields(star)
    assert selftof.pose_uses_tof and sde.pose_uses_tof and gff.pose_uses_tof
    downsampling = [train_preset("cpu", n).model.gff_downsample for n in VARIANTS if "ds" in n]
    assert downsampling == ["conv", "dwconv"]
    assert star.gff_downsample == "avgpool"


def test_switch_presets_flip_the_published_codes_choices() -> None:
    auto = train_preset("cpu", "selftof-automask").loss
    assert auto.auto_mask and auto.min_reprojection
    assert train_preset("cpu", "selftof-plain-dc").loss.dc_masking == "plain"
    assert LossConfig().dc_masking == "peak"
    assert train_preset("cpu", "selftof-star-sqrtc").model.gff_scale_logits
    assert train_preset("cpu", "selftof-star-keymask").model.gff_mask_invalid_keys


def test_every_variant_is_documented() -> None:
    doc = variants_module.__doc__
    assert doc is not None
    for name, preset in VARIANTS.items():
        assert f"`{name}`" in doc, name
        assert preset.summary
    assert list(VARIANTS)[:3] == list(MODEL_PRESETS) and len(ROWS) == len(VARIANTS) - 3


def test_the_model_presets_are_variants_without_changes() -> None:
    for name in MODEL_PRESETS:
        cfg = train_preset("cpu", name)
        assert cfg.model == MODEL_PRESETS[name] and cfg.loss == LossConfig()
        assert (VARIANTS[name].base, VARIANTS[name].row) == (name, "")


def test_the_registry_imports_nothing_of_the_trainer() -> None:
    # Data only: no import cycle with train.config (the old ablations <-> config pair), no torch.
    tree = ast.parse(Path(variants_module.__file__).read_text(encoding="utf-8"))
    imported = [
        node.module or "" for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)
    ] + [
        alias.name
        for node in ast.walk(tree)
        if isinstance(node, ast.Import)
        for alias in node.names
    ]
    assert not [m for m in imported if m.startswith(("selftof.train", "torch"))], imported


def test_loss_changes_go_on_top_of_the_config() -> None:
    cfg = dataclasses.replace(TrainConfig(), loss=LossConfig(smoothness_weight=0.5))
    out = apply_variant(cfg, "selftof-automask")
    assert out.loss.smoothness_weight == 0.5 and out.loss.auto_mask


def test_unknown_preset_is_a_usage_error() -> None:
    with pytest.raises(UsageError, match="unknown variant 'td-x'"):
        variant("td-x")
    with pytest.raises(UsageError, match="td-x"):
        train_preset("cpu", "td-x")


@pytest.fixture(scope="module")
def tiny_batch(tiny_dataset: Path) -> dict[str, torch.Tensor]:
    """Two training triplets of the tiny dataset, as one batch."""
    data = TripletDataset(tiny_dataset, "train")
    items = [data[i] for i in range(2)]
    return {key: torch.stack([item[key] for item in items]) for key in items[0]}


@pytest.mark.parametrize("name", ROWS)
def test_every_row_takes_an_optimiser_step(tiny_batch: dict[str, torch.Tensor], name: str) -> None:
    # Each row's nets and losses, one step of what the trainer does (the trainer itself runs
    # end to end in test_trainer.py and, with an ablation row, in tests/cli/test_train_variants.py).
    torch.manual_seed(0)
    cfg = tiny_train_config(name)
    system = SelfToFSystem(cfg.model, cfg.loss, cfg.objective).train()
    batch = dict(tiny_batch)
    if VARIANTS[name].base == "selftof-star":  # the missing-zone path: drop a third of the zones
        batch["tof_valid"] = batch["tof_valid"].clone()
        batch["tof_valid"][..., ::3] = False
    optimizer = torch.optim.Adam(param_groups(system), lr=1e-3)
    before = [p.detach().clone() for p in system.depth_net.parameters()]
    terms = system(batch)
    assert all(torch.isfinite(v).all() for v in terms.values())
    terms["total"].backward()
    optimizer.step()
    moved = [
        not torch.equal(a, p) for a, p in zip(before, system.depth_net.parameters(), strict=True)
    ]
    assert sum(moved) > len(moved) // 2
