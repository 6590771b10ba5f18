"""Model loading: exports, the bundled default model and its hash check, fine-tuning starts."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from unit.inference.enhancelogs import tiny_checkpoint
from unit.models.defaultkit import MODEL_NAME, bundle_tiny_default, unbundled_dir, use_default_dir

from selftof.config import to_dict
from selftof.errors import CheckpointError, UsageError
from selftof.io.checkpoint import file_sha256, load_checkpoint, save_checkpoint
from selftof.losses.config import LossConfig
from selftof.models.bundled import (
    DEFAULT_MODEL,
    MANIFEST_FILE,
    PACKAGE_DEFAULT_DIR,
    read_manifest,
)
from selftof.models.config import model_preset
from selftof.models.export import export_depth_model
from selftof.models.loading import (
    init_model_config,
    load_depth_model,
    load_init_weights,
    resolve_model_file,
)
from selftof.train.system import SelfToFSystem

BUNDLE_LIMIT_BYTES = 40_000_000
"""Issue #13: the bundled model stays under 40 MB."""


@pytest.fixture(scope="module")
def source(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A SelfToF* checkpoint as a training run saves it (untrained weights, BN statistics set)."""
    path = tiny_checkpoint(tmp_path_factory.mktemp("src") / "run" / "model.pt", "selftof-star")
    data = load_checkpoint(path)
    # A few channels of tiny variance, as a trained net has: below fp16's normal range (6e-5).
    data["model"]["depth_net.encoder.bn1.running_var"][:8] = 3e-6
    torch.save(data, path)
    return path


@pytest.fixture(scope="module")
def bundle(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder holding a tiny default model and its manifest."""
    return bundle_tiny_default(tmp_path_factory.mktemp("bundle") / "default").parent


def _inputs() -> tuple[torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(0)
    image = torch.rand(2, 3, 64, 64, generator=gen)
    zones = torch.rand(2, 1, 8, 8, generator=gen) * 3 + 0.5
    zones[:, :, 2:4, 5] = 0.0  # a few invalid zones
    return image, zones


def test_fp16_export_round_trips(source: Path, tmp_path: Path) -> None:
    summary = export_depth_model(source, tmp_path / "half.pt", "fp16")
    full = export_depth_model(source, tmp_path / "full.pt", "fp32")
    assert summary.sha256 == file_sha256(summary.output)
    assert summary.bytes < 0.55 * full.bytes and summary.parameters > 18_000_000
    stored = load_checkpoint(summary.output)
    assert stored["kind"] == "depth-model" and not any(k.startswith("pose_net.") for k in stored)
    assert all(k.startswith("depth_net.") for k in stored["model"])
    weights = stored["model"]
    assert weights["depth_net.encoder.conv1.weight"].dtype == torch.float16
    variance = weights["depth_net.encoder.bn1.running_var"]
    assert variance.dtype == torch.float32 and float(variance[0]) == pytest.approx(3e-6)
    provenance = stored["provenance"]
    assert provenance["source_sha256"] == file_sha256(source) and provenance["precision"] == "fp16"

    original, half, exact = (load_depth_model(p) for p in (source, summary.output, full.output))
    assert half.weights_precision == "fp16" and exact.weights_precision == "fp32"
    assert all(p.dtype == torch.float32 for p in half.net.parameters())
    assert half.config == original.config and half.input_size == (64, 64)
    assert half.provenance["source"] == str(source)
    image, zones = _inputs()
    with torch.no_grad():
        ref, got, same = (m.net(image, zones) for m in (original, half, exact))
    torch.testing.assert_close(same, ref, rtol=0, atol=0)
    # fp16 weights (11 bits of mantissa) move the disparity by far less than a percent.
    assert float(((got - ref).abs() / ref).max()) < 1e-2


def test_export_refuses_to_overwrite(source: Path, tmp_path: Path) -> None:
    out = export_depth_model(source, tmp_path / "m.pt").output
    before = out.read_bytes()
    with pytest.raises(UsageError, match="--force"):
        export_depth_model(source, out)
    with pytest.raises(UsageError, match="is the input"):
        export_depth_model(out, out, force=True)
    assert out.read_bytes() == before
    with pytest.raises(UsageError, match="not an export"):  # a training run's file, not an export
        export_depth_model(out, source, force=True)
    with pytest.raises(UsageError, match=r"\.pt file"):
        export_depth_model(source, tmp_path / "m.mcap")
    with pytest.raises(UsageError, match="does not exist"):
        export_depth_model(source, tmp_path / "no" / "m.pt")
    assert export_depth_model(out, tmp_path / "again.pt").source_sha256 == file_sha256(out)


def test_the_name_default_loads_the_bundled_model(
    bundle: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    use_default_dir(monkeypatch, bundle)
    manifest = read_manifest()
    assert manifest.bundled and manifest.name == MODEL_NAME
    assert manifest.variant == "selftof-star" and manifest.grid == (8, 8)
    assert manifest.input_size == (64, 64) and manifest.precision == "fp16"
    file = bundle / manifest.file
    assert manifest.sha256 == file_sha256(file) and manifest.bytes == file.stat().st_size
    assert resolve_model_file(DEFAULT_MODEL) == file
    model = load_depth_model(DEFAULT_MODEL)
    assert model.bundled == MODEL_NAME and model.path == file
    line = model.describe()
    assert line.startswith(f"bundled default model {MODEL_NAME} (selftof-star, 64x64 px input")
    assert f"sha256 {manifest.sha256[:12]}" in line
    assert init_model_config(DEFAULT_MODEL) == model.config


def test_a_damaged_or_missing_default_is_a_clear_error(
    bundle: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    copy = tmp_path / "copy"
    copy.mkdir()
    manifest = read_manifest(bundle)
    (copy / MANIFEST_FILE).write_text((bundle / MANIFEST_FILE).read_text())
    data = bytearray((bundle / manifest.file).read_bytes())
    data[len(data) // 2] ^= 0xFF  # one flipped byte inside the weights
    (copy / manifest.file).write_bytes(bytes(data))
    use_default_dir(monkeypatch, copy)
    fix = r"reinstall selftof or pass a trained model \(--model or --init RUN_DIR_OR_CKPT\)"
    damaged = r"missing or damaged \(sha256 [0-9a-f]{12}, the manifest expects "
    for load in (load_depth_model, resolve_model_file, init_model_config):
        with pytest.raises(CheckpointError, match=damaged + manifest.sha256[:12] + r".*" + fix):
            load(DEFAULT_MODEL)
    (copy / manifest.file).unlink()
    with pytest.raises(CheckpointError, match=rf"missing or damaged .*is not there.*{fix}"):
        load_depth_model(DEFAULT_MODEL)
    (copy / MANIFEST_FILE).write_text("{not json")
    with pytest.raises(CheckpointError, match=rf"unreadable.*{fix}"):
        load_depth_model(DEFAULT_MODEL)
    use_default_dir(monkeypatch, unbundled_dir(tmp_path / "none"))
    with pytest.raises(CheckpointError, match=r"no default model is bundled.*--model or --init"):
        load_depth_model(DEFAULT_MODEL)


def test_a_manifest_with_unknown_or_bad_entries_is_refused(bundle: Path, tmp_path: Path) -> None:
    good = json.loads((bundle / MANIFEST_FILE).read_text())
    for change in ({"extra": 1}, {"grid": [8]}, {"bundled": "yes"}, {"sha256": "abc"}):
        folder = tmp_path / str(len(list(tmp_path.iterdir())))
        folder.mkdir()
        (folder / MANIFEST_FILE).write_text(json.dumps({**good, **change}))
        with pytest.raises(CheckpointError, match="missing or damaged"):
            read_manifest(folder)


def test_the_checked_in_manifest_is_readable_and_explicit() -> None:
    manifest = read_manifest(PACKAGE_DEFAULT_DIR)
    files = {p.name for p in PACKAGE_DEFAULT_DIR.iterdir()} - {MANIFEST_FILE}
    if manifest.bundled:
        assert files == {manifest.file}
    else:
        assert not files, f"model files the manifest does not name: {sorted(files)}"


def test_the_real_bundled_model(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("SELFTOF_DEFAULT_MODEL_DIR", raising=False)
    manifest = read_manifest(PACKAGE_DEFAULT_DIR)
    # The package ships a default model (README, model card): its absence is a broken release.
    assert manifest.bundled, "selftof/models/default/manifest.json says no model is bundled"
    file = PACKAGE_DEFAULT_DIR / manifest.file
    assert file_sha256(file) == manifest.sha256
    assert file.stat().st_size == manifest.bytes < BUNDLE_LIMIT_BYTES
    model = load_depth_model(DEFAULT_MODEL)
    assert model.bundled == manifest.name and model.config.name == manifest.variant
    assert model.config.grid == manifest.grid and model.input_size == manifest.input_size
    assert model.weights_precision == manifest.precision
    assert model.config.scale_recovery != "none" and model.config.uses_tof


def _system() -> SelfToFSystem:
    torch.manual_seed(5)
    return SelfToFSystem(model_preset("selftof-star"), LossConfig()).eval()


def test_init_from_an_export_loads_the_depth_net_and_starts_the_pose_net_fresh(
    bundle: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    use_default_dir(monkeypatch, bundle)
    system = _system()
    fresh = {k: v.clone() for k, v in system.pose_net.state_dict().items()}
    report = load_init_weights(system, DEFAULT_MODEL)
    assert report.pose == "fresh" and "PoseNet freshly initialised" in report.describe()
    model = load_depth_model(DEFAULT_MODEL)
    for key, value in model.net.state_dict().items():
        torch.testing.assert_close(system.depth_net.state_dict()[key], value, msg=key)
    for key, value in system.pose_net.state_dict().items():
        torch.testing.assert_close(value, fresh[key], rtol=0, atol=0, msg=key)


def test_pose_from_depth_spreads_the_depth_encoders_over_the_pose_pair(
    bundle: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    use_default_dir(monkeypatch, bundle)
    system = _system()
    fresh_decoder = {k: v.clone() for k, v in system.pose_net.decoder.state_dict().items()}
    report = load_init_weights(system, DEFAULT_MODEL, pose_from_depth=True)
    assert report.pose == "from-depth" and "pose decoder fresh" in report.describe()
    for key, value in system.pose_net.decoder.state_dict().items():
        torch.testing.assert_close(value, fresh_decoder[key], msg=key)
    depth, pose = system.depth_net, system.pose_net
    assert pose.tof_encoder is not None and depth.tof_encoder is not None
    assert pose.fusion is not None
    image, zones = _inputs()
    valid = zones > 0
    with torch.no_grad():
        # Two identical frames give the pose encoders exactly the DepthNet's features.
        rgb_d, rgb_p = depth.encoder(image)[-1], pose.encoder(torch.cat([image, image], 1))[-1]
        tof_d = depth.tof_encoder(zones, valid)[-1]
        tof_p = pose.tof_encoder(torch.cat([zones, zones], 1), valid)[-1]
        fused_d = depth.fusions[-1](rgb_d, tof_d, valid)
        fused_p = pose.fusion(rgb_p, tof_p, valid)
    torch.testing.assert_close(rgb_p, rgb_d, rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(tof_p, tof_d, rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(fused_p, fused_d, rtol=1e-4, atol=1e-4)


def test_init_from_a_training_checkpoint_loads_both_nets(tmp_path: Path) -> None:
    trained = _system()
    config = {"model": to_dict(trained.model_cfg)}
    ckpt = save_checkpoint(tmp_path / "t.pt", {"config": config, "model": trained.state_dict()})
    system = SelfToFSystem(model_preset("selftof-star"), LossConfig())
    report = load_init_weights(system, ckpt)
    assert report.pose == "checkpoint"
    for key, value in trained.state_dict().items():
        torch.testing.assert_close(system.state_dict()[key], value, rtol=0, atol=0, msg=key)
    other = SelfToFSystem(model_preset("selftof"), LossConfig())
    with pytest.raises(CheckpointError, match="does not fit this model config"):
        load_init_weights(other, ckpt)
