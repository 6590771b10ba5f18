"""`selftof export`: a trained DepthNet as a slim inference file (and the bundled default)."""

from __future__ import annotations

from pathlib import Path

import click

from selftof_cli.options import flip_average_option

HELP = """\
Write the DepthNet of SOURCE (a run directory from `selftof train`, a checkpoint file, an earlier
export, or `default`) as a slim inference file: the DepthNet's weights, the training config
(model config and input size included), the step and its provenance (source file, its sha256,
kind and selftof version). `selftof enhance --model OUT`, `selftof evaluate --model OUT` and
`selftof train --init OUT` read it like any checkpoint.

A trained PoseNet goes along (about 33 MB more in fp16): SOURCE's own when it trained one
(self-supervised or objective=supervised_pose), or that of --pose-from CKPT (a supervised_pose
run beside a supervised DepthNet); a fine-tune from OUT then starts with good poses. --no-pose
leaves it out, and a fine-tune starts its PoseNet fresh, as a new run does.

--half (the default) stores the learned weights in fp16, cast back to fp32 on load: a SelfToF*
DepthNet takes 37.5 MB. --fp32 keeps them as they are. OUT is a .pt file, written atomically;
an existing OUT is replaced only with --force and only if selftof export wrote it (never SOURCE,
a training run's file or any other file).

--format onnx (the default for an OUT ending in .onnx) writes one ONNX graph (opset 18,
dynamic batch, fp32 weights inside the file) holding the DepthNet and its MMS scale recovery:
inputs image (B, H, W, 3) uint8 RGB, zones_m (B, R, C) float32 metres (0 where invalid) and
valid (B, R, C) bool, output depth_m (B, H, W) float32 metres, NaN for a frame with no usable
zone. The file is checked with onnxruntime against PyTorch (within 1e-4 m, on frames with all,
some and no valid zones) before it is put in place. `selftof enhance --backend onnxruntime
--model OUT` runs it; needs the onnx extra (pip install 'selftof[onnx]').

--flip-average / --no-flip-average set whether inference averages each frame's depth with its
mirror image's (twice the network's compute; the bundled model does, docs/model-card.md), in the
file's model config or built into the ONNX graph; by default OUT does as SOURCE does.

--manifest also writes manifest.json beside OUT (name, file, sha256, size, variant, zones,
input size, --description): how a model is bundled as selftof's default, in
selftof/models/default/. An existing manifest.json is replaced only with --force and only if it
is a default-model manifest. Details: docs/default-model.md, docs/safety.md.

Example:

\b
  selftof export runs/star -o star.pt
  selftof export runs/star/checkpoints/last.pt -o star-fp32.pt --fp32
  selftof export runs/star -o star.onnx --format onnx
  selftof export default -o fast.onnx --no-flip-average        # half the compute per frame
  selftof export runs/sup -o sup-pose.pt --pose-from runs/pose   # DepthNet + trained PoseNet
  selftof export runs/star -o selftof/models/default/selftof-star.pt --manifest \\
      --description "SelfToF*, 8x8 zones, 256x256, simulated rooms"
"""


@click.command("export", help=HELP)
@click.argument("source", metavar="SOURCE")
@click.option(
    "-o", "--output", type=click.Path(path_type=Path), required=True, help=".pt or .onnx file."
)
@click.option(
    "--format",
    "fmt",
    type=click.Choice(["pt", "onnx"]),
    help="pt (a selftof checkpoint) or onnx (the graph with scale recovery) [default: from "
    "OUT's suffix].",
)
@click.option(
    "--half/--fp32",
    default=True,
    show_default=True,
    help="Store the learned weights in fp16 (half the size) or fp32 (.pt; ONNX is fp32).",
)
@click.option(
    "--pose/--no-pose",
    default=True,
    show_default=True,
    help="Include a trained PoseNet (.pt): SOURCE's, or --pose-from's.",
)
@click.option(
    "--pose-from",
    "pose_from",
    metavar="CKPT",
    help="Take the trained PoseNet from this run or checkpoint (.pt exports).",
)
@click.option("--manifest", is_flag=True, help="Also write the default-model manifest beside OUT.")
@click.option("--description", default="", help="One line for the manifest [default: generated].")
@click.option(
    "--force",
    is_flag=True,
    help="Replace OUT (and manifest.json) if selftof export wrote them (never another file).",
)
@flip_average_option
@click.pass_context
def command(
    ctx: click.Context,
    source: str,
    output: Path,
    fmt: str | None,
    half: bool,
    pose: bool,
    pose_from: str | None,
    manifest: bool,
    description: str,
    force: bool,
    flip_average: bool | None,
) -> None:
    from selftof.errors import UsageError
    from selftof.models.export import export_depth_model

    if description and not manifest:
        raise UsageError("--description is for --manifest")
    if (fmt or ("onnx" if output.suffix.lower() == ".onnx" else "pt")) == "onnx":
        if manifest:
            raise UsageError("--manifest bundles a .pt export; the ONNX graph is not bundled")
        if pose_from is not None:
            raise UsageError("--pose-from is for .pt exports; the ONNX graph is the DepthNet")
        if ctx.get_parameter_source("half") is not click.core.ParameterSource.DEFAULT:
            raise UsageError("--half/--fp32 is for .pt exports; the ONNX graph stores fp32")
        from selftof.models.onnx import export_onnx_model

        click.echo(export_onnx_model(source, output, force, flip_average).to_text())
        return
    summary = export_depth_model(
        source,
        output,
        precision="fp16" if half else "fp32",
        force=force,
        bundle=manifest,
        description=description,
        pose=pose,
        pose_source=pose_from,
        flip_average=flip_average,
    )
    click.echo(summary.to_text())
