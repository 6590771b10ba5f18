"""The one registry of training variants, as data: the model presets and the ablation rows.

`selftof train --variant NAME` trains one, `--list-variants` lists them, and
`selftof.train.config.train_preset` applies one to a training preset. Each variant is a
documented set of changes to a model preset (`selftof.models.config.MODEL_PRESETS`), the losses
and the training config; the run's `config.json` records it (`model.name` is the variant's
name).

The model presets, unchanged:

| name | changes |
| --- | --- |
| `selftof` | SelfToF: dense ToF encoder, addition, ToF into the PoseNet, MMS |
| `selftof-star` | SelfToF*: submanifold ToF encoder and guided feature fusion |
| `monodepth2` | the Monodepth2 baseline: no ToF, no scale (median-scaled at evaluation) |

The ablation rows (SelfToF / SelfToF* paper, Sec. IV):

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

The published code's choices made switchable, each against its default:

| name | changes |
| --- | --- |
| `selftof-automask` | SelfToF + Monodepth2's auto-masking and per-pixel minimum reprojection |
| `selftof-plain-dc` | SelfToF whose L_dc statistics use all of a zone's pixels, not its peak |
| `selftof-star-sqrtc` | SelfToF* with GFF's affinity logits divided by sqrt(C) |
| `selftof-star-keymask` | SelfToF* whose GFF gathers from valid zones only (invalid keys masked) |

Rows without scale recovery (`baseline`, `td`, `td-dc`) have no metric output: `selftof
evaluate` median-scales them per image and marks them (SA = No), as the paper's SA column says.

This module is data only: it imports no torch (the CLI lists the variants in its help) and
nothing of `selftof.train`; `train_preset` resolves the model preset when it applies a variant.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from selftof.errors import UsageError

__all__ = ["VARIANTS", "Variant", "variant"]


@dataclass(frozen=True)
class Variant:
    """One named set of changes to a model preset, the losses and the training config."""

    name: str
    """What `--variant` calls it (also the trained model's `model.name`)."""
    row: str
    """The paper's row label (Tables I, IV-VI), a short label for the switches, "" for a model
    preset."""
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


_MODEL_PRESETS: tuple[Variant, ...] = (
    Variant(
        "selftof", "", "SelfToF: dense ToF encoder, addition, ToF into the PoseNet, MMS", "selftof"
    ),
    Variant(
        "selftof-star",
        "",
        "SelfToF*: submanifold ToF encoder and guided feature fusion",
        "selftof-star",
    ),
    Variant(
        "monodepth2",
        "",
        "the Monodepth2 baseline: no ToF, no scale (median-scaled at evaluation)",
        "monodepth2",
    ),
)

# The paper's Table I rows before MS: no scale recovery, and the PoseNet without the zones (TP
# comes last). w_dc = 0 turns the depth-consistency loss off (losses.total skips it).
_TD_ONLY: dict[str, Any] = {
    "tof_encoder": "dense",
    "fusion": "add",
    "pose_uses_tof": False,
    "scale_recovery": "none",
}
_NO_DC: dict[str, Any] = {"depth_consistency_weight": 0.0}

_ROWS: tuple[Variant, ...] = (
    Variant(
        "baseline",
        "baseline",
        "single-scale Monodepth2: no ToF anywhere, no scale recovery (median-scaled)",
        "monodepth2",
    ),
    Variant(
        "td",
        "+TD",
        "ToF zones into the DepthNet (dense encoder, addition); no L_dc, no scale recovery",
        "selftof",
        model=_TD_ONLY,
        loss=_NO_DC,
    ),
    Variant(
        "td-dc",
        "+TD+DC",
        "+TD with the zone depth-consistency loss (w_dc 0.01) on the unscaled depth",
        "selftof",
        model=_TD_ONLY,
    ),
    Variant(
        "td-dc-ms",
        "+TD+DC+MS",
        "+TD+DC with plain median scale recovery (MS)",
        "selftof",
        model={**_TD_ONLY, "scale_recovery": "ms"},
    ),
    Variant(
        "td-dc-mms",
        "+TD+DC+MMS",
        "+TD+DC with the median of per-zone scales (MMS)",
        "selftof",
        model={**_TD_ONLY, "scale_recovery": "mms"},
    ),
    Variant(
        "td-dc-mms-tp",
        "+TD+DC+MMS+TP",
        "+TD+DC+MMS with the zones into the PoseNet too: SelfToF",
        "selftof",
    ),
    Variant(
        "td-s",
        "baseline+TD+S",
        "the +TD network trained on ground-truth depth (L1 after MMS): the supervised bound",
        "selftof",
        model={**_TD_ONLY, "scale_recovery": "mms"},
        train={"objective": "supervised"},
    ),
    Variant(
        "sde",
        "+SDE",
        "SelfToF with the submanifold ToF encoder (addition kept)",
        "selftof",
        model={"tof_encoder": "submanifold"},
    ),
    Variant(
        "gff",
        "+GFF",
        "SelfToF with guided feature fusion (dense encoder kept)",
        "selftof",
        model={"fusion": "gff"},
    ),
    Variant(
        "sde-gff",
        "+SDE+GFF",
        "SelfToF with the submanifold encoder and GFF: SelfToF* (GFF downsampling: avg pooling)",
        "selftof-star",
    ),
    Variant(
        "gff-ds-conv",
        "Conv",
        "SelfToF* whose GFF downsamples the RGB feature by a strided convolution",
        "selftof-star",
        model={"gff_downsample": "conv"},
    ),
    Variant(
        "gff-ds-dwconv",
        "Depthwise Conv",
        "SelfToF* whose GFF downsamples the RGB feature by a strided depthwise convolution",
        "selftof-star",
        model={"gff_downsample": "dwconv"},
    ),
    Variant(
        "selftof-automask",
        "+auto-mask+min-reproj",
        "SelfToF with Monodepth2's auto-masking and per-pixel minimum reprojection",
        "selftof",
        loss={"auto_mask": True, "min_reprojection": True},
    ),
    Variant(
        "selftof-plain-dc",
        "plain zone statistics",
        "SelfToF whose L_dc statistics use all of a zone's pixels, not its dominant peak",
        "selftof",
        loss={"dc_masking": "plain"},
    ),
    Variant(
        "selftof-star-sqrtc",
        "1/sqrt(C)",
        "SelfToF* with GFF's affinity logits divided by sqrt(C)",
        "selftof-star",
        model={"gff_scale_logits": True},
    ),
    Variant(
        "selftof-star-keymask",
        "key masking",
        "SelfToF* whose GFF gathers from valid zones only (invalid keys masked)",
        "selftof-star",
        model={"gff_mask_invalid_keys": True},
    ),
)

VARIANTS: dict[str, Variant] = {v.name: v for v in (*_MODEL_PRESETS, *_ROWS)}
"""Every variant by name: the model presets, then the rows in the order of the paper's tables."""


def variant(name: str) -> Variant:
    """Return the named variant."""
    if name not in VARIANTS:
        raise UsageError(f"unknown variant {name!r}; choose from {', '.join(VARIANTS)}")
    return VARIANTS[name]
