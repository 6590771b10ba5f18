"""The networks' config and its named presets: `selftof`, `selftof-star`, `monodepth2`."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

from selftof.errors import UsageError

__all__ = ["MODEL_PRESETS", "ModelConfig", "model_preset"]


@dataclass(frozen=True)
class ModelConfig:
    """What the DepthNet and the PoseNet are made of."""

    name: str = "selftof"
    """Preset the config came from (for the record; the fields below decide)."""
    tof_encoder: Literal["none", "dense", "submanifold"] = "dense"
    """ToF encoder: none (Monodepth2), dense (SelfToF) or submanifold (SelfToF*)."""
    fusion: Literal["none", "add", "gff"] = "add"
    """RGB/ToF fusion: addition (SelfToF) or guided feature fusion (SelfToF*); none without ToF."""
    pose_uses_tof: bool = True
    """Feed the ToF zones to the PoseNet too ("TP" in the paper's Table I; a large gain)."""
    tof_backend: Literal["dense", "spconv"] = "dense"
    """How the submanifold encoder runs: masked dense convs (exact, default) or spconv."""
    grid: tuple[int, int] = (8, 8)
    """Zone grid (rows, cols) the nets expect: 8x8 for the VL53L5CX's 8x8 mode, 4x4 for its 4x4."""
    decoder_channels: tuple[int, int, int, int, int] = (16, 32, 64, 128, 256)
    """Monodepth2's depth decoder channels, finest scale first."""
    gff_scale_logits: bool = False
    """Divide GFF's affinity logits by sqrt(C); the published code does not."""
    gff_mask_invalid_keys: bool = False
    """Let GFF gather only from valid zones; the published code does not mask keys."""
    gff_downsample: Literal["avgpool", "conv", "dwconv"] = "avgpool"
    """How GFF brings the RGB feature to the zone grid: average pooling (the paper's choice),
    a strided conv or a strided depthwise conv (SelfToF* Table VI; selftof.models.fusion)."""
    scale_recovery: Literal["mms", "ms", "none"] = "mms"
    """Metric scale from the zones: median of per-zone medians (SelfToF), plain median scaling
    (the paper's MS ablation) or none (scale-ambiguous depth, as Monodepth2)."""
    pose_scale: float = 0.01
    """Monodepth2's pose decoder output scale (axis-angle and translation x 0.01)."""
    min_depth: float = 0.1
    """Depth at disparity 1 (Monodepth2's disp-to-depth bounds; MMS rescales, so relative)."""
    max_depth: float = 100.0
    """Depth at disparity 0."""
    head: Literal["absolute", "residual"] = "absolute"
    """What the DepthNet's decoder predicts: disparity through a sigmoid (the paper), or a
    per-pixel log-depth correction of an upsampling of the valid zones, whose last conv starts
    at zero so the untrained net outputs exactly that upsampling (issue #12; needs the zones)."""
    residual_base: Literal["bilinear", "guided", "blend"] = "bilinear"
    """The residual head's upsampling (selftof.geometry.upsample): bilinear over the valid
    zones, the colour guided filter of inverse depth of the published comparison, or `blend`:
    per pixel a learned geometric mean of the two, guided^a * bilinear^(1 - a) with a =
    sigmoid(gate) from a second head (`DepthDecoder.gate`), so the net can keep the filter's edges
    where the image's edges are depth edges and fall back to bilinear where they are texture."""
    residual_blend_start: float = 0.5
    """The blend's share a of the guided filter where the gate starts (its last conv's weights
    zero, its bias logit(a)): 0.5 for a new net; close to 1 to start from a `guided` checkpoint
    with its output almost unchanged (`selftof.models.loading.load_init_weights`)."""
    residual_max_log: float = 2.0
    """Bound b of the log-depth correction c = b tanh(raw / b) (c ~ raw near 0): depth stays
    within x e^-b..e^b of the base; 2 leaves room for a 1 m object in a 4 m zone (ln 4 = 1.4)."""
    residual_guided_radius_px: int = 10
    """Guided-filter radius at a 256 px input height, scaled with the height (the published
    comparison's 10 px at the paper's 256x256; 5 px at the cpu preset's 128)."""
    residual_guided_eps: float = 1.0
    """Guided-filter eps, in squared units of the guide scaled by `residual_guide_range`."""
    residual_guide_range: float = 255.0
    """What the [0, 1] image is multiplied by to guide the filter: 255 (the 0-255 guide, so
    eps 1.0 regularises very little: the first bundled models' base) or 1 (the published
    comparison's [0, 1] guide, where eps 1.0 is close to a box filter of the zones)."""

    flip_average: bool = False
    """At inference, average the disparity of the image and of its mirror image (with the zone
    grid mirrored too), as Monodepth2's post-processing does: twice the compute, a smoother and
    less biased depth. Training never flips; `selftof.models.predict.FrameDepth` (enhance,
    evaluate, the ONNX graph) follows this unless told otherwise."""

    def __post_init__(self) -> None:
        """Reject combinations that do not make a network."""
        if (self.tof_encoder == "none") != (self.fusion == "none"):
            raise UsageError(
                f"model: tof_encoder={self.tof_encoder!r} needs a fusion (and fusion needs a ToF "
                f"encoder); got fusion={self.fusion!r}"
            )
        if self.tof_encoder == "none" and self.pose_uses_tof:
            raise UsageError("model: pose_uses_tof needs a ToF encoder")
        if self.tof_backend == "spconv" and self.tof_encoder != "submanifold":
            raise UsageError("model: tof_backend='spconv' runs the submanifold encoder only")
        if min(self.grid) < 1:
            raise UsageError(f"model: grid must be positive, got {self.grid}")
        if not 0 < self.min_depth < self.max_depth:
            raise UsageError("model: need 0 < min_depth < max_depth")
        if self.head == "residual" and self.tof_encoder == "none":
            raise UsageError("model: head='residual' upsamples the zones: it needs a ToF encoder")
        if self.residual_max_log <= 0 or self.residual_guided_radius_px < 1:
            raise UsageError("model: need residual_max_log > 0 and residual_guided_radius_px >= 1")
        if not self.residual_guided_eps > 0 or not self.residual_guide_range > 0:
            raise UsageError("model: residual_guided_eps and residual_guide_range must be positive")
        if not 0.0 < self.residual_blend_start < 1.0:
            raise UsageError("model: residual_blend_start must be in (0, 1)")

    @property
    def uses_tof(self) -> bool:
        """Return whether the DepthNet takes ToF zones."""
        return self.tof_encoder != "none"


MODEL_PRESETS: dict[str, ModelConfig] = {
    # SelfToF: dense ToF encoder, additive fusion, ToF into the PoseNet.
    "selftof": ModelConfig(name="selftof", tof_encoder="dense", fusion="add"),
    # SelfToF*: submanifold ToF encoder + guided feature fusion.
    "selftof-star": ModelConfig(name="selftof-star", tof_encoder="submanifold", fusion="gff"),
    # The paper's baseline: single-scale Monodepth2, no ToF anywhere.
    "monodepth2": ModelConfig(
        name="monodepth2",
        tof_encoder="none",
        fusion="none",
        pose_uses_tof=False,
        scale_recovery="none",
    ),
}


def model_preset(name: str, **changes: object) -> ModelConfig:
    """Return the named preset, with optional field changes."""
    if name not in MODEL_PRESETS:
        raise UsageError(f"unknown model preset {name!r}; choose from {', '.join(MODEL_PRESETS)}")
    return dataclasses.replace(MODEL_PRESETS[name], **changes)  # type: ignore[arg-type]
