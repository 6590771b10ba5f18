"""`enhance_log`: the copy is exact, the depth is metric and well placed, and the run is safe."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from unit.inference.enhancelogs import (
    CAMERA,
    DEPTH,
    DEPTH_INFO,
    backprojection_error,
    read_depth,
    read_mcap,
    simulate,
    tiny_checkpoint,
)
from unit.inference.enhancelogs import small_config as _small
from unit.io import logmaker as lm
from unit.models.defaultkit import MODEL_NAME, bundle_tiny_default, unbundled_dir, use_default_dir

from selftof.data.config import IngestConfig, LayoutConfig
from selftof.errors import InputError, UsageError
from selftof.inference.enhance import EnhanceConfig, enhance_log
from selftof.inference.points import backproject
from selftof.io.decode import decode_depth, decode_intrinsics, message_stamp_ns
from selftof.io.reader import open_log

SIZE = 64


def _header(msg: object) -> tuple[int, str]:
    return message_stamp_ns(msg), msg.header.frame_id  # type: ignore[attr-defined]


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def planar(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A simulated session in a room without furniture (walls, floor, ceiling)."""
    return simulate(tmp_path_factory.mktemp("planar") / "planar.mcap", planar=True)


@pytest.fixture(scope="module")
def rich(tmp_path_factory: pytest.TempPathFactory, planar: Path) -> Path:
    """The planar session rewritten in small chunks, with what recorders add: metadata, an
    attachment, a schema no channel uses, a channel with no messages, channel metadata."""
    source = read_mcap(planar)
    path = tmp_path_factory.mktemp("rich") / "rich.mcap"
    with path.open("wb") as f:
        writer = Writer(f, chunk_size=32 * 1024, compression=CompressionType.LZ4)
        writer.start(profile="ros2", library="a recorder")
        schema_ids = {
            i: writer.register_schema(name=n, encoding=e, data=d)
            for i, (n, e, d) in source.schemas.items()
        }
        writer.register_schema(name="unused/msg/Thing", encoding="ros2msg", data=b"int32 x\n")
        channel_ids = {}
        for i, (topic, encoding, schema_id, _) in source.channels.items():
            channel_ids[topic] = writer.register_channel(
                topic=topic,
                message_encoding=encoding,
                schema_id=schema_ids[schema_id],
                metadata={"offered_qos_profiles": f"- depth: {i}"},
            )
        writer.register_channel(topic="/silent", message_encoding="cdr", schema_id=1)
        writer.add_metadata("recorder", {"robot": "test-bot"})
        writer.add_attachment(0, 123, "calib.yaml", "text/yaml", b"fx: 131\n")
        events = [
            (m[0], topic, seq, m)
            for topic, ms in source.messages.items()
            for seq, m in enumerate(ms)
        ]
        for log_time, topic, seq, (_, publish, _, data) in sorted(events, key=lambda e: e[0]):
            writer.add_message(
                channel_ids[topic], log_time=log_time, data=data, publish_time=publish + 7,
                sequence=seq + 100,
            )  # fmt: skip
        writer.finish()
    return path


def test_every_input_record_is_copied_unchanged(rich: Path, tmp_path: Path) -> None:
    out = tmp_path / "out.mcap"
    summary = enhance_log(rich, out, _small(points=True))
    before, after = read_mcap(rich), read_mcap(out)
    assert after.profile == "ros2"
    for topic, messages in before.messages.items():
        assert after.messages[topic] == messages, topic  # count, times, sequence, bytes
    assert set(after.messages) - set(before.messages) == {DEPTH, DEPTH_INFO, "/selftof/points"}
    assert set(before.schemas.values()) <= set(after.schemas.values())
    channels = {(t, e, md.get("offered_qos_profiles")) for t, e, _, md in after.channels.values()}
    assert {(t, e, md.get("offered_qos_profiles")) for t, e, _, md in before.channels.values()} <= (
        channels
    )
    assert ("/silent", "cdr", None) in channels
    assert before.attachments == after.attachments
    names = [name for name, _ in after.metadata]
    assert names == ["recorder", "selftof.enhance"] and after.metadata[0] == before.metadata[0]
    n_camera = len(before.messages[CAMERA])
    assert summary.camera_frames == n_camera == len(after.messages[DEPTH])
    assert summary.messages_copied == sum(len(m) for m in before.messages.values())
    assert summary.byte_exact and summary.output_bytes == out.stat().st_size


def test_the_output_is_in_log_time_order_with_depth_after_its_frame(
    rich: Path, tmp_path: Path
) -> None:
    out = tmp_path / "out.mcap"
    enhance_log(rich, out, _small())
    with out.open("rb") as f:
        in_file_order = [
            (c.topic, m.log_time) for _, c, m in make_reader(f).iter_messages(log_time_order=False)
        ]
    times = [t for _, t in in_file_order]
    assert times == sorted(times)
    for i, (topic, t) in enumerate(in_file_order):
        if topic == CAMERA:
            assert in_file_order[i + 1] == (DEPTH, t) and in_file_order[i + 2] == (DEPTH_INFO, t)


def test_tiny_queues_and_backlog_still_copy_everything(rich: Path, tmp_path: Path) -> None:
    out = tmp_path / "out.mcap"
    # Every queue holds one item at a time and every frame is paired as soon as it arrives.
    summary = enhance_log(rich, out, _small(queue_mb=1e-6, max_backlog_mb=1e-6, batch_size=3))
    before, after = read_mcap(rich), read_mcap(out)
    for topic, messages in before.messages.items():
        assert after.messages[topic] == messages
    assert len(after.messages[DEPTH]) == summary.camera_frames == len(before.messages[CAMERA])


def test_split_files_are_merged_into_one_log(planar: Path, tmp_path: Path) -> None:
    source = read_mcap(planar)
    folder = tmp_path / "split"
    folder.mkdir()
    events = sorted((m[0], topic, m) for topic, ms in source.messages.items() for m in ms)
    half = len(events) // 2
    for part, chunk in enumerate((events[:half], events[half:])):
        with (folder / f"part_{part}.mcap").open("wb") as f:
            writer = Writer(f)
            writer.start(profile="ros2", library="a recorder")
            ids = {}
            for topic, encoding, schema_id, _ in source.channels.values():
                name, schema_encoding, data = source.schemas[schema_id]
                sid = writer.register_schema(name=name, encoding=schema_encoding, data=data)
                ids[topic] = writer.register_channel(
                    topic=topic, message_encoding=encoding, schema_id=sid
                )
            for _, topic, (log_time, publish, seq, data) in chunk:
                writer.add_message(
                    ids[topic], log_time=log_time, data=data, publish_time=publish, sequence=seq
                )
            writer.finish()
    out = tmp_path / "out.mcap"
    summary = enhance_log(folder, out, _small())
    after = read_mcap(out)
    for topic, messages in source.messages.items():
        assert after.messages[topic] == messages
    assert summary.channels_copied == len(source.channels)
    assert len(after.messages[DEPTH]) == len(source.messages[CAMERA])


def test_depth_is_32fc1_metres_with_the_camera_header(rich: Path, tmp_path: Path) -> None:
    out = tmp_path / "out.mcap"
    summary = enhance_log(rich, out, _small())
    with open_log(out) as reader:
        cameras = [(m.log_time_ns, _header(m.decode())) for m in reader.messages([CAMERA])]
        depths = list(reader.messages([DEPTH]))
        infos = list(reader.messages([DEPTH_INFO]))
    assert len(depths) == len(infos) == len(cameras)
    for (log_time, header), depth, info in zip(cameras, depths, infos, strict=True):
        msg = depth.decode()
        assert msg.encoding == "32FC1" and (msg.width, msg.height) == (SIZE, SIZE)
        assert _header(msg) == header == _header(info.decode())
        assert depth.log_time_ns == info.log_time_ns == log_time
        assert decode_intrinsics(info) == summary.depth_intrinsics
    values = np.stack([np.frombuffer(d.decode().data, "<f4") for d in depths])
    finite = values[np.isfinite(values)]
    assert finite.size and finite.min() > 0.3 and finite.max() < 4.5  # metres, a room
    assert summary.enhanced + summary.no_tof + summary.no_zones == summary.camera_frames
    assert np.isnan(values[[i for i, v in enumerate(values) if not np.isfinite(v).any()]]).all()


def test_provenance_record_names_method_settings_and_version(rich: Path, tmp_path: Path) -> None:
    out = tmp_path / "out.mcap"
    enhance_log(rich, out, _small("guided", output_size="native"))
    record = dict(read_mcap(out).metadata)["selftof.enhance"]
    assert record["method"] == "guided" and record["selftof_version"]
    assert record["depth_topic"] == DEPTH and record["camera_topic"] == CAMERA
    assert record["depth_size"] == "109x109"  # 2 * 131 * tan(22.5 deg) = 108.5 px, rounded
    assert '"output_size": "native"' in record["settings"]


@pytest.mark.parametrize("size", ["model", "native"])
def test_bilinear_depth_backprojects_onto_the_ground_truth(
    planar: Path, tmp_path: Path, size: str
) -> None:
    out = tmp_path / "out.mcap"
    enhance_log(planar, out, _small(output_size=size))
    frames = read_depth(out)
    error = backprojection_error(frames)
    assert error < 0.02, "bilinear zones on walls and floor are within 2 % of the truth"
    # The saved CameraInfo places the points best: moving it a few pixels makes things worse.
    step = 4.0 if size == "model" else 2.0
    for dx, dy in ((0, step), (0, -step), (step, 0), (-step, 0)):
        assert backprojection_error(frames, dx, dy) > error
    # A depth image read with the camera's own intrinsics (the crop forgotten) is far off.
    k = frames.camera_k
    wrong = dataclasses.replace(
        frames, depth=[(d, dataclasses.replace(k, width=i.width)) for d, i in frames.depth]
    )
    assert backprojection_error(wrong) > 3 * error


def test_points_are_the_depth_backprojected(planar: Path, tmp_path: Path) -> None:
    out = tmp_path / "out.mcap"
    cfg = _small(points=True, points_stride=3, output_size="80x60")
    summary = enhance_log(planar, out, cfg)
    with open_log(out) as reader:
        depths = [decode_depth(m) for m in reader.messages([DEPTH])]
        clouds = [m.decode() for m in reader.messages(["/selftof/points"])]
    # The first frames may have no ToF frame in time; take one with depth.
    index = next(i for i, d in enumerate(depths) if (d.depth_m > 0).any())
    depth, cloud = depths[index], clouds[index]
    assert clouds[0].width == 0 or index == 0
    assert [f.name for f in cloud.fields] == ["x", "y", "z", "rgb"] and cloud.point_step == 16
    data = np.frombuffer(bytes(cloud.data), "<f4").reshape(-1, 4)
    depth_m = np.where(depth.depth_m > 0, depth.depth_m, np.nan).astype(np.float32)
    expected, _, _ = backproject(depth_m, summary.depth_intrinsics, 3)
    assert cloud.width == len(expected) > 0 and depth.depth_m.shape == (60, 80)
    np.testing.assert_allclose(data[:, :3], expected, rtol=1e-6)
    rgb = data[:, 3].view(np.uint32)
    assert (rgb >> 24 == 0).all() and len(np.unique(rgb)) > 10


def test_pairs_are_those_of_ingest(tmp_path: Path) -> None:
    from selftof.data.ingest import ingest_logs

    log = simulate(tmp_path / "jitter.mcap", frames=40, seed=5, jitter_s=0.012)
    ingest = IngestConfig(layout=LayoutConfig(width=SIZE, height=SIZE))
    ingest_logs([log], tmp_path / "ds", ingest)
    zones = np.load(tmp_path / "ds" / "tof_depth_m.npy")
    valid = np.load(tmp_path / "ds" / "tof_valid.npy")
    out = tmp_path / "out.mcap"
    summary = enhance_log(log, out, _small("nearest"))
    with open_log(out) as reader:
        depth = [decode_depth(m).depth_m for m in reader.messages([DEPTH])]
    assert len(depth) == len(zones) == 40
    assert 0 < summary.no_tof < 40, "the jitter leaves some frames without a ToF frame in time"
    centres = np.arange(4, SIZE, 8)  # zone centres of 8x8 zones of 8 px
    for row, image in enumerate(depth):
        seen = image[np.ix_(centres, centres)]
        if not valid[row].any():
            assert not (image > 0).any(), f"frame {row}: ingest pairs it with nothing"
            continue
        np.testing.assert_array_equal(seen[valid[row]], zones[row][valid[row]], f"frame {row}")


@pytest.fixture
def one_torch_thread() -> Iterator[None]:
    """Run torch on one thread: on a shared, loaded machine a second OpenMP thread that waits
    for a core makes every layer wait for it."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.mark.usefixtures("one_torch_thread")
def test_selftof_model_runs_in_batches_and_bf16_agrees(planar: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    tiny_checkpoint(run / "model.pt")
    outs = {}
    for name, changes in {
        "b1": {"batch_size": 1, "precision": "fp32"},
        "b4": {"batch_size": 4, "precision": "fp32"},
        "bf16": {"batch_size": 4, "precision": "bf16"},
    }.items():
        cfg = EnhanceConfig(model=str(run), device="cpu", **changes)  # type: ignore[arg-type]
        summary = enhance_log(planar, tmp_path / f"{name}.mcap", cfg)
        assert summary.model_sha256 == _sha256(run / "model.pt")
        assert summary.depth_size == (SIZE, SIZE) and summary.enhanced > 20
        outs[name] = np.stack([d.depth_m for d, _ in read_depth(tmp_path / f"{name}.mcap").depth])
    # Batching changes nothing: each frame's depth is its own.
    np.testing.assert_allclose(outs["b1"], outs["b4"], rtol=1e-5, atol=1e-6)
    fp32, bf16 = outs["b4"], outs["bf16"]
    has = (fp32 > 0) & (bf16 > 0)
    assert has.mean() > 0.5
    assert np.median(np.abs(bf16[has] - fp32[has]) / fp32[has]) < 0.01
    record = dict(read_mcap(tmp_path / "bf16.mcap").metadata)["selftof.enhance"]
    assert record["model_sha256"] == _sha256(run / "model.pt") and record["precision"] == "bfloat16"


def test_selftof_without_a_model_says_what_to_do(
    planar: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    use_default_dir(monkeypatch, unbundled_dir(tmp_path / "none"))
    with pytest.raises(UsageError, match=r"none is bundled.*--model RUN_DIR_OR_CKPT.*--method"):
        enhance_log(planar, tmp_path / "out.mcap", EnhanceConfig())
    assert not (tmp_path / "out.mcap").exists()


@pytest.mark.usefixtures("one_torch_thread")
def test_without_a_model_the_bundled_default_runs_and_is_named(
    planar: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    file = bundle_tiny_default(tmp_path / "default")
    use_default_dir(monkeypatch, file.parent)
    events: list[str] = []

    def progress(done: int, total: int | None) -> None:
        events.append("progress")

    out = tmp_path / "out.mcap"
    cfg = EnhanceConfig(device="cpu", precision="fp32")
    summary = enhance_log(planar, out, cfg, progress, announce=events.append)
    line = events[0]
    assert line.startswith(f"bundled default model {MODEL_NAME} (selftof-star, 64x64 px input")
    assert events[1:] and set(events[1:]) == {"progress"}  # named once, before any frame
    assert summary.model == line and summary.enhanced > 20 and line in summary.to_text()
    record = dict(read_mcap(out).metadata)["selftof.enhance"]
    assert record["model"] == line and record["model_bundled"] == MODEL_NAME
    assert record["model_sha256"] == _sha256(file) and record["model_weights"] == "fp16"
    assert json.loads(record["model_provenance"])["precision"] == "fp16"


@pytest.mark.usefixtures("one_torch_thread")
def test_a_model_for_other_zones_is_refused(tmp_path: Path) -> None:
    log = simulate(tmp_path / "log.mcap", frames=6, grid=4)
    ckpt = tiny_checkpoint(tmp_path / "m.pt")
    with pytest.raises(InputError, match=r"expects 8x8 zones.*4x4"):
        enhance_log(log, tmp_path / "out.mcap", EnhanceConfig(model=str(ckpt)))


def test_frames_without_zones_or_readable_images_are_counted(tmp_path: Path) -> None:
    spec = lm.LogSpec(frames=12, camera="jpeg", corrupt=(3,))
    log = lm.write_log(tmp_path / "log.mcap", spec)
    summary = enhance_log(log, tmp_path / "out.mcap", _small("nearest", points=True))
    assert summary.camera_frames == 12 and summary.corrupt == 1
    assert summary.enhanced + summary.no_tof + summary.no_zones == 11
    with open_log(tmp_path / "out.mcap") as reader:
        assert sum(1 for _ in reader.messages([DEPTH])) == 11
    assert "1 unreadable or of another size" in summary.to_text()


def test_all_invalid_zones_give_nan_depth(tmp_path: Path) -> None:
    log = lm.write_log(tmp_path / "log.mcap", lm.LogSpec(frames=10))
    cfg = _small("bilinear")
    # With only a status no zone reports counted valid (0), every zone is invalid.
    no_valid = dataclasses.replace(
        cfg.ingest, tof=dataclasses.replace(cfg.ingest.tof, valid_status=(0,))
    )
    summary = enhance_log(log, tmp_path / "out.mcap", dataclasses.replace(cfg, ingest=no_valid))
    assert summary.enhanced == 0 and summary.no_zones + summary.no_tof == summary.camera_frames
    with open_log(tmp_path / "out.mcap") as reader:
        images = [decode_depth(m).depth_m for m in reader.messages([DEPTH])]
    assert len(images) == 10 and not any((d > 0).any() for d in images)


def test_truncated_input_is_salvaged_with_a_warning(
    rich: Path, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    cut = lm.cut(rich, 0.6)
    with caplog.at_level(logging.WARNING, logger="selftof"):
        summary = enhance_log(cut, tmp_path / "out.mcap", _small())
    assert summary.salvage is not None and "truncated" in summary.salvage
    assert any("recovered" in r.getMessage() for r in caplog.records)
    before, after = read_mcap(rich), read_mcap(tmp_path / "out.mcap")
    total = len(before.messages[CAMERA])
    assert 0 < summary.camera_frames < total
    for topic, messages in after.messages.items():
        if not topic.startswith("/selftof"):
            assert messages == before.messages[topic][: len(messages)], topic


def test_input_is_untouched_and_outputs_are_not_overwritten(planar: Path, tmp_path: Path) -> None:
    digest = _sha256(planar)
    out = tmp_path / "out.mcap"
    enhance_log(planar, out, _small())
    assert _sha256(planar) == digest
    first = _sha256(out)
    with pytest.raises(UsageError, match="already exists"):
        enhance_log(planar, out, _small("nearest"))
    assert _sha256(out) == first
    with pytest.raises(UsageError, match="is the input"):
        enhance_log(planar, planar, _small(), force=True)
    enhance_log(planar, out, _small("nearest"), force=True)
    assert _sha256(out) != first and _sha256(planar) == digest


def test_an_interrupted_run_leaves_no_output(planar: Path, tmp_path: Path) -> None:
    out = tmp_path / "out.mcap"

    def interrupt(done: int, total: int | None) -> None:
        if done >= 5:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        enhance_log(planar, out, _small(batch_size=2), progress=interrupt)
    assert list(tmp_path.iterdir()) == []
    # Over an existing output, an interrupted --force run keeps the old file.
    enhance_log(planar, out, _small("nearest"))
    old = _sha256(out)
    with pytest.raises(KeyboardInterrupt):
        enhance_log(planar, out, _small(batch_size=2), progress=interrupt, force=True)
    assert _sha256(out) == old and sorted(tmp_path.iterdir()) == [out]
    # A file enhance did not write is not replaced, --force or not.
    out.write_bytes(b"old")
    with pytest.raises(UsageError, match="is not an MCAP log"):
        enhance_log(planar, out, _small(batch_size=2), force=True)
    assert out.read_bytes() == b"old" and sorted(tmp_path.iterdir()) == [out]


@pytest.mark.parametrize("log_format", ["ros1", "sqlite3"])
def test_bags_become_ros2_mcap(tmp_path: Path, log_format: str) -> None:
    from rosbags.highlevel import AnyReader

    from selftof.io.msgdefs import typestore

    suffix = ".bag" if log_format == "ros1" else ""
    log = simulate(tmp_path / f"log{suffix}", frames=12, log_format=log_format)
    out = tmp_path / "out.mcap"
    summary = enhance_log(log, out, _small())
    assert summary.byte_exact == (log_format == "sqlite3")
    content = read_mcap(out)
    assert content.profile == "ros2"
    files = [log] if log_format == "ros1" else sorted(log.glob("*.db3"))
    with AnyReader(files, default_typestore=typestore()) as bag:
        originals: dict[str, list[tuple[int, bytes]]] = {}
        for con, t, raw in bag.messages():
            originals.setdefault(con.topic, []).append((t, bytes(raw)))
    for topic, messages in originals.items():
        copied = content.messages[topic]
        assert [m[0] for m in copied] == [t for t, _ in messages]
        if log_format == "sqlite3":
            assert [m[3] for m in copied] == [raw for _, raw in messages]
    # The copy decodes as ROS 2 messages (lower-case CameraInfo fields, no header seq).
    with open_log(out) as reader:
        info = next(reader.messages(["/camera/color/camera_info"])).decode()
        assert len(info.k) == 9 and info.k[0] > 0 and not hasattr(info.header, "seq")
    assert summary.enhanced > 0


def test_foxglove_json_logs_are_copied_and_enhanced(tmp_path: Path) -> None:
    spec = lm.LogSpec(frames=10, camera="jpeg")
    log = lm.write_foxglove_json(tmp_path / "fox.mcap", spec)
    out = tmp_path / "out.mcap"
    summary = enhance_log(log, out, _small("nearest"))
    before, after = read_mcap(log), read_mcap(out)
    for topic, messages in before.messages.items():
        assert after.messages[topic] == messages
    assert summary.camera_frames == 10 and summary.enhanced > 0


def test_topics_already_in_the_log_are_refused(rich: Path, tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="already has /camera/color/camera_info;"):
        enhance_log(rich, tmp_path / "out.mcap", _small(depth_topic="/camera/color/image"))
    with pytest.raises(UsageError, match="must differ"):
        enhance_log(rich, tmp_path / "out.mcap", _small(camera_info_topic=DEPTH))


def test_a_log_without_tof_is_an_input_error(tmp_path: Path) -> None:
    log = tmp_path / "no_tof.mcap"
    with log.open("wb") as f:
        writer = Writer(f)
        writer.start(profile="ros2", library="test")
        writer.finish()
    with pytest.raises(InputError):
        enhance_log(log, tmp_path / "out.mcap", _small())
    assert not (tmp_path / "out.mcap").exists()


def test_config_is_checked() -> None:
    with pytest.raises(UsageError, match="unknown method"):
        EnhanceConfig(method="magic")
    with pytest.raises(UsageError, match="--output-size"):
        EnhanceConfig(output_size="big")
    assert EnhanceConfig(depth_topic="/a/depth").info_topic == "/a/camera_info"
    assert EnhanceConfig(depth_topic="depth").cloud_topic == "points"
    assert math.isclose(EnhanceConfig().max_backlog_mb, 256.0)


def test_real_bags_are_read_whole_for_copying(shared_dir: Path) -> None:
    from selftof.io.passthrough import PassthroughReader, RawMessage

    for bag in sorted((shared_dir / "fixtures" / "rosbag2").iterdir()):
        with PassthroughReader(bag) as source:
            copied = [r for r in source.records() if isinstance(r, RawMessage)]
        with open_log(bag) as reader:
            read = [(m.topic, m.log_time_ns, m.raw) for m in reader.messages()]
        assert sorted((r.channel.topic, r.log_time_ns, r.data) for r in copied) == sorted(read)
        times = [r.log_time_ns for r in copied]
        assert times == sorted(times), bag.name
