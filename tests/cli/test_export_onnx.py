"""`selftof export --format onnx` and `selftof enhance --backend onnxruntime`: the graph with MMS
inside gives PyTorch's metric depth within 1e-4 m, missing zones and zoneless frames included."""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from unit.inference.enhancelogs import DEPTH, read_depth, simulate

from selftof_cli.main import cli

ort = pytest.importorskip("onnxruntime")  # the onnx extra, which the Makefile installs

SIZE = 64
TOLERANCE_M = 1e-4


@pytest.fixture(autouse=True)
def _restore_omp_policy(monkeypatch: pytest.MonkeyPatch) -> None:
    """The CLI group sets OMP_WAIT_POLICY for its process; keep it from outliving each test."""
    monkeypatch.setenv("OMP_WAIT_POLICY", os.environ.get("OMP_WAIT_POLICY", "PASSIVE"))


def _checkpoint(path: Path) -> Path:
    """Write a SelfToF* DepthNet with the residual head on the blend of the guided filter and
    bilinear upsampling (the default model's design: masked ToF encoder, GFF, blend base, MMS,
    flip averaging), its head and gate not at their start."""
    import torch

    from selftof.config import to_dict
    from selftof.io.checkpoint import save_checkpoint
    from selftof.models.config import model_preset
    from selftof.models.depth_net import build_depth_net

    torch.manual_seed(0)
    cfg = dataclasses.replace(
        model_preset("selftof-star"),
        head="residual",
        residual_base="blend",
        residual_guided_eps=1e-4,
        residual_guide_range=1.0,
        flip_average=True,
    )
    net = build_depth_net(cfg)
    with torch.no_grad():  # a fresh residual head outputs its base exactly: make it work
        net.decoder.head.conv.weight.normal_(0.0, 0.05)
        assert net.decoder.gate is not None
        net.decoder.gate.conv.weight.normal_(0.0, 0.5)
    state = {f"depth_net.{k}": v for k, v in net.state_dict().items()}
    config = {"model": to_dict(cfg), "height": SIZE, "width": SIZE}
    return save_checkpoint(path, {"config": config, "model": state, "step": 3})


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, str]:
    """Export the checkpoint once (tracing takes most of this module's time)."""
    folder = tmp_path_factory.mktemp("onnx")
    ckpt = _checkpoint(folder / "star.pt")
    out = folder / "star.onnx"
    result = CliRunner().invoke(cli, ["export", str(ckpt), "-o", str(out), "--format", "onnx"])
    assert result.exit_code == 0, result.output
    return ckpt, out, result.output


def test_export_states_the_graph_and_its_check(exported: tuple[Path, Path, str]) -> None:
    ckpt, out, output = exported
    assert f"wrote {out} (" in output
    assert "ONNX opset 18, selftof-star DepthNet with MMS scale recovery" in output
    assert "dynamic batch, step 3" in output
    assert f"image (B, {SIZE}, {SIZE}, 3) uint8 RGB, zones_m (B, 8, 8) float32 m" in output
    assert "checked with onnxruntime on 3 frames (all, some, no valid zones)" in output
    assert "each frame averaged with its mirror image" in output
    import onnx

    model = onnx.load(str(out))
    assert [i.name for i in model.graph.input] == ["image", "zones_m", "valid"]
    assert [o.name for o in model.graph.output] == ["depth_m"]
    batch = model.graph.input[0].type.tensor_type.shape.dim[0]
    assert batch.dim_param and not batch.dim_value  # dynamic
    assert {o.domain or "ai.onnx": o.version for o in model.opset_import}["ai.onnx"] == 18
    meta = {p.key: p.value for p in model.metadata_props}
    assert json.loads(meta["selftof.provenance"])["source"] == str(ckpt)
    assert not list(out.parent.glob("*.data"))  # the weights are inside the one file


def test_graph_matches_pytorch_with_missing_zones(exported: tuple[Path, Path, str]) -> None:
    import torch

    from selftof.models.loading import load_depth_model
    from selftof.models.onnx import ONNX_INPUTS, check_frames, onnx_session
    from selftof.models.predict import FrameDepth

    ckpt, out, _ = exported
    images, zones, valid = check_frames((SIZE, SIZE), (8, 8), seed=5)
    # Five frames (the graph was traced with two): more missing zones, a lone valid zone.
    images = np.concatenate([images, images[:2, ::-1].copy()])
    zones = np.concatenate([zones, zones[:2] * 1.5])
    valid = np.concatenate([valid, valid[:2]])
    valid[3] = np.random.default_rng(1).random((8, 8)) > 0.8
    valid[4] = False
    valid[4, 3, 5] = True
    zones[~valid] = 0.0
    (got,) = onnx_session(out).run(
        None, dict(zip(ONNX_INPUTS, (images, zones, valid), strict=True))
    )
    net = load_depth_model(ckpt).net
    with torch.inference_mode():
        want = FrameDepth(net)(*map(torch.from_numpy, (images, zones, valid))).numpy()
    assert got.shape == (5, SIZE, SIZE)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    assert np.isnan(want[2]).all() and np.isfinite(want[[0, 1, 3, 4]]).all()
    assert np.abs(got - want)[np.isfinite(want)].max() <= TOLERANCE_M


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulate(tmp_path_factory.mktemp("onnx-log") / "sim.mcap", frames=8)


def test_enhance_with_onnxruntime_writes_pytorchs_depth(
    exported: tuple[Path, Path, str], log: Path, tmp_path: Path
) -> None:
    ckpt, out, _ = exported
    runner = CliRunner()
    # A short range drops the far zones: frames with missing zones.
    common = ["--max-range", "2.5", "--batch-size", "3"]
    # fp32 like the graph (auto precision would take bf16 on a CPU with AMX).
    torch_args = ["--model", str(ckpt), "--precision", "fp32"]
    torch_run = runner.invoke(
        cli, ["enhance", str(log), "-o", str(tmp_path / "pt.mcap"), *torch_args, *common]
    )
    assert torch_run.exit_code == 0, torch_run.output
    onnx_args = ["--model", str(out), "--backend", "onnxruntime"]
    onnx_run = runner.invoke(
        cli, ["enhance", str(log), "-o", str(tmp_path / "ort.mcap"), *onnx_args, *common]
    )
    assert onnx_run.exit_code == 0, onnx_run.output
    assert f"model: {out} (ONNX opset 18, selftof-star" in onnx_run.output
    assert "flip-averaged, sha256" in onnx_run.output and "flip-averaged" in torch_run.output
    a = np.stack([f.depth_m for f, _ in read_depth(tmp_path / "pt.mcap").depth])
    b = np.stack([f.depth_m for f, _ in read_depth(tmp_path / "ort.mcap").depth])
    np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
    assert np.isfinite(a).any()
    assert np.abs(a - b)[np.isfinite(a)].max() <= TOLERANCE_M
    from selftof.io.reader import open_log

    with open_log(tmp_path / "ort.mcap") as reader:
        assert DEPTH in {t.name for t in reader.topics()}


def test_refusals_are_one_line(exported: tuple[Path, Path, str], log: Path, tmp_path: Path) -> None:
    ckpt, out, _ = exported
    foreign = tmp_path / "foreign.onnx"
    foreign.write_bytes(b"not a graph")
    runner = CliRunner()
    o = str(tmp_path / "o.onnx")
    e = ["enhance", str(log), "-o", str(tmp_path / "e.mcap")]
    cases = [
        (["export", str(ckpt), "-o", str(foreign), "--force"], "is not an ONNX model"),
        (["export", str(ckpt), "-o", o, "--format", "onnx", "--fp32"], "--half/--fp32 is for"),
        (["export", str(ckpt), "-o", o, "--manifest"], "--manifest bundles a .pt export"),
        (["export", str(ckpt), "-o", str(tmp_path / "o.pt"), "--format", "onnx"], "name it"),
        (["export", str(ckpt), "-o", str(out)], "already exists; pass --force"),
        ([*e, "--model", str(out)], "run it with --backend onnxruntime"),
        ([*e, "--model", str(ckpt), "--backend", "onnxruntime"], "pass --model MODEL.onnx"),
        ([*e, "--model", str(out), "--backend", "onnxruntime", "--precision", "bf16"],
         "runs in fp32"),
        ([*e, "--model", str(foreign), "--backend", "onnxruntime"], "not a readable ONNX"),
        ([*e, "--model", str(out), "--backend", "onnxruntime", "--no-flip-average"],
         "averages each frame with its mirror image, built into the graph"),
        ([*e, "--method", "guided", "--flip-average"], "--flip-average is for --method selftof"),
    ]  # fmt: skip
    for args, message in cases:
        result = runner.invoke(cli, args)
        (line,) = result.output.strip().splitlines()
        assert result.exit_code in (1, 2) and line.startswith("error: ") and message in line, (
            args,
            result.output,
        )
    assert foreign.read_bytes() == b"not a graph" and not Path(o).exists()
