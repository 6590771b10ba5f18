"""Named ablation presets: the rows of the paper's tables, and the published code's switches.

Each preset is a documented set of changes to a model preset, the losses and the training
config, so `selftof train DS --variant td-dc` trains exactly one row of a table and the run's
`config.json` records it (`model.name` is the ablation's name). The rows (SelfToF / SelfToF*
paper, Sec. IV):

Table I, building SelfToF from the single-scale Monodepth2 baseline:

| name | row | changes |
| --- | --- | --- |
| `baseline` | baseline | Monodepth2: no ToF anywhere, no scale recovery (median-scaled, SA = No) |
| `td` | +TD | ToF zones into the DepthNet (dense encoder, addition); no L_dc, no scale |
| `td-dc` | +TD+DC | + the zone depth-consistency loss (w_dc 0.01) on the unscaled depth |
| `td-dc-ms` | +TD+DC+MS | + plain median scale recovery (scale-aware from here on) |
| `td-dc-mms` | +TD+DC+MMS | + the median of per-zone scales instead |
| `td-dc-mms-tp` | +TD+DC+MMS+TP | + the zones into the PoseNet: SelfToF (the `selftof` preset) |
| `td-s` | baseline+TD+S | the +TD network trained on ground-truth depth (L1 after MMS) |

Tables IV-VI, from SelfToF to SelfToF* (the paper trains and tests these with zones missing,
e.g. `--drop-rate 0.2`; the presets leave the drop rate to the run):

| name | row | changes |
| --- | --- | --- |
| `sde` | +SDE | SelfToF with the submanifold ToF encoder (addition kept) |
| `gff` | +GFF | SelfToF with guided feature fusion (dense encoder kept) |
| `sde-gff` | +SDE+GFF | both: SelfToF* (the `selftof-star` preset; GFF by average pooling) |
| `gff-ds-conv` | Conv | SelfToF* whose GFF downsamples the RGB feature by a strided conv |
| `gff-ds-dwconv` | Depthwise Conv | ... by a strided depthwise conv |

The published code's choices made switchable (reference/method.md), each against its default:

| name | changes |
| --- | --- |
| `selftof-automask` | SelfToF + Monodepth2's auto-masking and per-pixel minimum reprojection |
| `selftof-plain-dc` | SelfToF whose L_dc statistics use all of a zone's pixels, not its peak |
| `selftof-star-sqrtc` | SelfToF* with GFF's affinity logits divided by sqrt(C) |
| `selftof-star-keymask` | SelfToF* whose GFF gathers from valid zones only (invalid keys masked) |

Rows without scale recovery (`baseline`, `td`, `td-dc`) have no metric output: `selftof
evaluate` median-scales them per image and marks them (SA = No), as the paper's SA column says.

This module imports no torch (the CLI lists the presets in its help); the model preset is
resolved when a preset is applied.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from selftof.errors import UsageError

if TYPE_CHECKING:
    from selftof.train.config import TrainConfig

__all__ = ["ABLATIONS", "Ablation", "ablation", "apply_ablation"]


@dataclass(frozen=True)
class Ablation:
    """One named set of changes to a model preset, the losses and the training config."""

    name: str
    """What `--variant` calls it (also the trained model's `model.name`)."""
    row: str
    """The paper's row label (Tables I, IV-VI), or a short label for the switches."""
    summary: str
    """One line: what it changes, against what."""
    base: str
    """Model preset it starts from (`selftof.models.config.MODEL_PRESETS`)."""
    model: Mapping[str, Any] = field(default_factory=dict)
    """ModelConfig field changes."""
    loss: Mapping[str, Any] = field(default_factory=dict)
    """LossConfig field changes."""
    train: Mapping[str, Any] = field(default_factory=dict)
    """TrainConfig field changes (e.g. the supervised objective)."""


# The paper's Table I rows before MS: no scale recovery, and the PoseNet without the zones (TP
# comes last). w_dc = 0 turns the depth-consistency loss off (losses.total skips it).
_TD_ONLY: dict[str, Any] = {
    "tof_encoder": "dense",
    "fusion": "add",
    "pose_uses_tof": False,
    "scale_recovery": "none",
}
_NO_DC: dict[str, Any] = {"depth_consistency_weight": 0.0}

_PRESETS: tuple[Ablation, ...] = (
    Ablation(
        "baseline",
        "baseline",
        "single-scale Monodepth2: no ToF anywhere, no scale recovery (median-scaled)",
        "monodepth2",
    ),
    Ablation(
        "td",
        "+TD",
        "ToF zones into the DepthNet (dense encoder, addition); no L_dc, no scale recovery",
        "selftof",
        model=_TD_ONLY,
        loss=_NO_DC,
    ),
    Ablation(
        "td-dc",
        "+TD+DC",
        "+TD with the zone depth-consistency loss (w_dc 0.01) on the unscaled depth",
        "selftof",
        model=_TD_ONLY,
    ),
    Ablation(
        "td-dc-ms",
        "+TD+DC+MS",
        "+TD+DC with plain median scale recovery (MS)",
        "selftof",
        model={**_TD_ONLY, "scale_recovery": "ms"},
    ),
    Ablation(
        "td-dc-mms",
        "+TD+DC+MMS",
        "+TD+DC with the median of per-zone scales (MMS)",
        "selftof",
        model={**_TD_ONLY, "scale_recovery": "mms"},
    ),
    Ablation(
        "td-dc-mms-tp",
        "+TD+DC+MMS+TP",
        "+TD+DC+MMS with the zones into the PoseNet too: SelfToF",
        "selftof",
    ),
    Ablation(
        "td-s",
        "baseline+TD+S",
        "the +TD network trained on ground-truth depth (L1 after MMS): the supervised bound",
        "selftof",
        model={**_TD_ONLY, "scale_recovery": "mms"},
        train={"objective": "supervised"},
    ),
    Ablation(
        "sde",
        "+SDE",
        "SelfToF with the submanifold ToF encoder (addition kept)",
        "selftof",
        model={"tof_encoder": "submanifold"},
    ),
    Ablation(
        "gff",
        "+GFF",
        "SelfToF with guided feature fusion (dense encoder kept)",
        "selftof",
        model={"fusion": "gff"},
    ),
    Ablation(
        "sde-gff",
        "+SDE+GFF",
        "SelfToF with the submanifold encoder and GFF: SelfToF* (GFF downsampling: avg pooling)",
        "selftof-star",
    ),
    Ablation(
        "gff-ds-conv",
        "Conv",
        "SelfToF* whose GFF downsamples the RGB feature by a strided convolution",
        "selftof-star",
        model={"gff_downsample": "conv"},
    ),
    Ablation(
        "gff-ds-dwconv",
        "Depthwise Conv",
        "SelfToF* whose GFF downsamples the RGB feature by a strided depthwise convolution",
        "selftof-star",
        model={"gff_downsample": "dwconv"},
    ),
    Ablation(
        "selftof-automask",
        "+auto-mask+min-reproj",
        "SelfToF with Monodepth2's auto-masking and per-pixel minimum reprojection",
        "selftof",
        loss={"auto_mask": True, "min_reprojection": True},
    ),
    Ablation(
        "selftof-plain-dc",
        "plain zone statistics",
        "SelfToF whose L_dc statistics use all of a zone's pixels, not its dominant peak",
        "selftof",
        loss={"dc_masking": "plain"},
    ),
    Ablation(
        "selftof-star-sqrtc",
        "1/sqrt(C)",
        "SelfToF* with GFF's affinity logits divided by sqrt(C)",
        "selftof-star",
        model={"gff_scale_logits": True},
    ),
    Ablation(
        "selftof-star-keymask",
        "key masking",
        "SelfToF* whose GFF gathers from valid zones only (invalid keys masked)",
        "selftof-star",
        model={"gff_mask_invalid_keys": True},
    ),
)

ABLATIONS: dict[str, Ablation] = {a.name: a for a in _PRESETS}
"""Every ablation preset by name, in the order of the paper's tables."""


def ablation(name: str) -> Ablation:
    """Return the named ablation preset."""
    if name not in ABLATIONS:
        raise UsageError(f"unknown ablation preset {name!r}; choose from {', '.join(ABLATIONS)}")
    return ABLATIONS[name]


def apply_ablation(cfg: TrainConfig, name: str) -> TrainConfig:
    """Return `cfg` with the named preset's network, loss and training changes.

    The model is the preset's base model preset with its changes (other model settings of
    `cfg` are not kept: a row is its whole network); loss and training changes go on top of
    `cfg`'s own.
    """
    from selftof.models.config import model_preset

    preset = ablation(name)
    # model_preset's own first argument is called `name`: rename the model after the preset.
    model = dataclasses.replace(model_preset(preset.base, **preset.model), name=preset.name)
    loss = dataclasses.replace(cfg.loss, **preset.loss)
    return dataclasses.replace(cfg, model=model, loss=loss, **preset.train)
