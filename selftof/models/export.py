"""Export a trained DepthNet as a slim inference file (`selftof export`), and bundle it.

The file is a selftof checkpoint (`selftof.io.checkpoint`: one `torch.save` of plain data, read
with `weights_only=True`, format version checked) holding only what inference needs: the
DepthNet's weights, the training config (model config and input size included), the step, and
its provenance (source file, its sha256, kind and selftof version). `load_depth_model` reads it
like any checkpoint; `selftof train --init` starts from it (`load_init_weights`).

A PoseNet goes with the DepthNet when one was trained: the source's own (a self-supervised or
supervised_pose run), or another checkpoint's (`pose_source`, e.g. a supervised_pose run beside
a supervised DepthNet; its model config must build the same PoseNet). The file then says
`pose_trained`, and a fine-tune from it starts with those poses instead of a blind PoseNet.

In half precision the learned parameters are stored as fp16 and cast back to fp32 on load;
BatchNorm running statistics stay fp32 (they are few, and a variance below fp16's normal range
would lose its digits). A SelfToF* DepthNet (18.7 M parameters) then takes about 37.5 MB; its
PoseNet adds about 33 MB.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import torch

from selftof.errors import CheckpointError, UsageError
from selftof.io.checkpoint import file_sha256, load_checkpoint, save_checkpoint
from selftof.io.outputs import OutputKind, check_output, staged_output
from selftof.models.bundled import (
    MANIFEST_FILE,
    MANIFEST_OUTPUT,
    SHA_SHOWN,
    DefaultManifest,
    is_default_name,
    write_manifest,
)
from selftof.models.depth_net import build_depth_net
from selftof.models.loading import (
    DEPTH_PREFIX,
    POSE_PREFIX,
    DepthCheckpoint,
    ModelName,
    init_pose_trained,
    load_depth_model,
    load_state,
    read_depth_checkpoint,
    resolve_model_file,
    with_flip_average,
)
from selftof.models.pose_net import build_pose_net

__all__ = [
    "EXPORT_KIND",
    "EXPORT_OUTPUT",
    "ExportSummary",
    "WeightsPrecision",
    "bundle_manifest",
    "export_depth_model",
    "source_provenance",
]

EXPORT_KIND = "depth-model"
"""The `kind` of an exported file (training runs write `model` and `train`)."""
MODEL_CARD = "docs/model-card.md"
"""Where the bundled model's card lives in the selftof repository."""
MB = 1e6

WeightsPrecision = Literal["fp16", "fp32"]
"""The dtype exported weights are stored in (not an autocast setting: `device.PRECISIONS`)."""


@dataclass(frozen=True)
class ExportSummary:
    """What `export_depth_model` wrote."""

    output: Path
    sha256: str
    bytes: int
    precision: str
    parameters: int
    """Learned parameters of the DepthNet."""
    source: Path
    source_sha256: str
    variant: str
    input_size: tuple[int, int]
    """(height, width) the model was trained at."""
    step: int
    manifest: Path | None = None
    pose_source: Path | None = None
    """The checkpoint whose trained PoseNet the file also holds (None: DepthNet only)."""
    flip_average: bool = False
    """Whether inference averages each frame with its mirror image (the model config's)."""

    def to_text(self) -> str:
        """Return a few readable lines: what was written, from what."""
        height, width = self.input_size
        lines = [
            f"wrote {self.output} ({self.bytes / MB:.1f} MB, sha256 {self.sha256[:SHA_SHOWN]}): "
            f"{self.variant} DepthNet, {self.parameters / 1e6:.1f} M parameters in "
            f"{self.precision}, {width}x{height} px input, step {self.step}",
            f"from {self.source} (sha256 {self.source_sha256[:SHA_SHOWN]})"
            + (", flip-averaged at inference" if self.flip_average else ""),
            f"PoseNet (trained) from {self.pose_source}"
            if self.pose_source is not None
            else "no trained PoseNet (a fine-tune from it starts one fresh)",
        ]
        if self.manifest is not None:
            lines.append(f"manifest: {self.manifest}")
        return "\n".join(lines)


def _is_export(path: Path) -> str | None:
    """Return None for a file `selftof export` wrote (a checkpoint of kind `depth-model`)."""
    try:
        data = load_checkpoint(path, mmap=True)
    except CheckpointError:
        return "is not a selftof checkpoint"
    if data.get("kind") != EXPORT_KIND:
        return "is a selftof checkpoint but not an export (a training run's model or state)"
    return None


EXPORT_OUTPUT = OutputKind(
    "an exported model", "selftof export", folder=False, recognise=_is_export, suffix=".pt"
)
"""What `export_depth_model` writes, for `selftof.io.outputs`: `force` replaces only an export."""


def export_depth_model(
    source: ModelName,
    out: str | os.PathLike[str],
    precision: WeightsPrecision = "fp16",
    force: bool = False,
    bundle: bool = False,
    description: str = "",
    pose: bool = True,
    pose_source: ModelName | None = None,
    flip_average: bool | None = None,
) -> ExportSummary:
    """Write the DepthNet of `source` (a run, a checkpoint or `default`) to `out` for inference.

    `precision` fp16 stores the learned parameters in half precision; a parameter that does not
    fit fp16's range is refused (export in fp32 then). Written atomically under the output rule
    of `selftof.io.outputs` (`EXPORT_OUTPUT`): never over the source; an existing `out` is
    replaced only with `force` and only if it is an export. `bundle` also writes the
    default-model manifest beside `out` (`bundle_manifest`, with `description`).
    `flip_average` sets whether inference averages each frame with its mirror image
    (`ModelConfig.flip_average`; None: as the source says).
    """
    if precision not in ("fp16", "fp32"):
        raise UsageError(f"unknown precision {precision!r}; choose fp16 or fp32")
    if "\n" in description:
        raise UsageError("the description is one line")
    ckpt = with_flip_average(read_depth_checkpoint(source), flip_average)
    out = Path(out)
    pose_input = None if pose_source is None or is_default_name(pose_source) else pose_source
    inputs = (ckpt.path, None if is_default_name(source) else source, pose_input)
    check_output(out, EXPORT_OUTPUT, inputs=inputs, force=force)
    if bundle:  # checked before anything is written
        check_output(out.parent / MANIFEST_FILE, MANIFEST_OUTPUT, inputs=inputs, force=force)
    net = build_depth_net(ckpt.config)
    load_state(net, ckpt.depth_state, ckpt.path, "DepthNet")
    state = _stored_state(net, DEPTH_PREFIX, precision, ckpt.path)
    pose_file = _pose_file(ckpt.path, pose, pose_source)
    if pose_file is not None:
        pose_net = build_pose_net(ckpt.config)
        pose_data = load_checkpoint(pose_file)
        pose_state = {
            k[len(POSE_PREFIX) :]: v
            for k, v in pose_data.get("model", {}).items()
            if k.startswith(POSE_PREFIX)
        }
        load_state(pose_net, pose_state, pose_file, "PoseNet")
        state.update(_stored_state(pose_net, POSE_PREFIX, precision, pose_file))
    data = ckpt.data
    provenance = source_provenance(ckpt, precision=precision)
    if pose_file is not None:
        provenance["pose_source"] = str(pose_file)
        provenance["pose_source_sha256"] = file_sha256(pose_file)
    with staged_output(out, EXPORT_OUTPUT, inputs=inputs, force=force) as target:
        _save_export(target, data, state, provenance, pose_file is not None)
    manifest = bundle_manifest(out, description, force=force) if bundle else None
    return ExportSummary(
        output=out,
        sha256=file_sha256(out),
        bytes=out.stat().st_size,
        precision=precision,
        parameters=sum(p.numel() for p in net.parameters()),
        source=ckpt.path,
        source_sha256=ckpt.sha256,
        variant=ckpt.config.name,
        input_size=ckpt.input_size,
        step=int(data.get("step", 0)),
        manifest=manifest,
        pose_source=pose_file,
        flip_average=ckpt.config.flip_average,
    )


def source_provenance(ckpt: DepthCheckpoint, **extra: Any) -> dict[str, Any]:
    """Return what an export records of its source checkpoint (file, sha256, kind, selftof
    version, step), then `extra`, then the source's own provenance if it was an export."""
    data = ckpt.data
    provenance: dict[str, Any] = {
        "source": str(ckpt.path),
        "source_sha256": ckpt.sha256,
        "source_kind": str(data.get("kind", "")),
        "source_selftof_version": str(data.get("selftof_version", "")),
        "step": int(data.get("step", 0)),
        **extra,
    }
    earlier = data.get("provenance")
    if isinstance(earlier, dict):
        provenance["source_provenance"] = earlier
    return provenance


def _pose_file(source: Path, pose: bool, pose_source: ModelName | None) -> Path | None:
    """Return the checkpoint whose trained PoseNet goes into the export, or None."""
    if pose_source is not None:
        if not pose:
            raise UsageError("a PoseNet source was given with the PoseNet left out")
        file = resolve_model_file(pose_source)
        if not init_pose_trained(file):
            raise CheckpointError(
                f"{file} holds no trained PoseNet (train one with objective=supervised_pose or "
                "self-supervised)"
            )
        return file
    return source if pose and init_pose_trained(source) else None


def _stored_state(
    net: torch.nn.Module, prefix: str, precision: WeightsPrecision, path: Path
) -> dict[str, torch.Tensor]:
    """Return a net's state as stored: learned parameters in `precision`, buffers as they are."""
    learned = {name for name, _ in net.named_parameters()}
    state: dict[str, torch.Tensor] = {}
    for key, value in net.state_dict().items():
        value = value.detach().contiguous()
        if precision == "fp16" and key in learned:
            value = value.to(torch.float16)
            if not bool(torch.isfinite(value).all()):
                raise CheckpointError(
                    f"{path}: {key} does not fit half precision; export with fp32"
                )
        state[prefix + key] = value.clone()
    return state


def _save_export(
    path: Path,
    data: dict[str, Any],
    state: dict[str, torch.Tensor],
    provenance: dict[str, Any],
    pose_trained: bool,
) -> None:
    """Write the export file itself."""
    save_checkpoint(
        path,
        {
            "kind": EXPORT_KIND,
            "config": data["config"],
            "model": state,
            "step": int(data.get("step", 0)),
            "epoch": int(data.get("epoch", 0)),
            "provenance": provenance,
            "pose_trained": pose_trained,
        },
    )


def bundle_manifest(
    model_file: str | os.PathLike[str],
    description: str = "",
    model_card: str = MODEL_CARD,
    force: bool = False,
) -> Path:
    """Write the default-model manifest beside `model_file`, which it describes (loaded here to
    check it and read its variant, grid and input size); return the manifest's path.

    The model file must lie in the folder it is bundled from (`selftof/models/default/`). An
    existing manifest is replaced only with `force` and only if it is a default-model manifest
    (`MANIFEST_OUTPUT`).
    """
    file = Path(model_file)
    check_output(file.parent / MANIFEST_FILE, MANIFEST_OUTPUT, inputs=(file,), force=force)
    model = load_depth_model(model_file)
    height, width = model.input_size
    rows, cols = model.config.grid
    text = description or (
        f"{model.config.name} DepthNet, {rows}x{cols} zones, {width}x{height} px input, "
        f"{model.weights_precision} weights, step {model.step}"
    )
    if "\n" in text:
        raise UsageError("the description is one line")
    manifest = DefaultManifest(
        bundled=True,
        name=file.stem,
        file=file.name,
        sha256=model.sha256,
        bytes=file.stat().st_size,
        variant=model.config.name,
        grid=(rows, cols),
        input_size=(height, width),
        precision=model.weights_precision,
        description=text,
        model_card=model_card,
    )
    return write_manifest(file.parent, manifest)
