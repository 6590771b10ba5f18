"""A simulated session as a log: it opens, decodes, has the agreed topics and rates, is
reproducible, and its ground truth is geometrically right (the warping test)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from selftof.errors import UsageError
from selftof.io.msgdefs import typestore
from selftof.sim import SimConfig, ToFConfig, sim_preset, simulate_session

# 320 x 240 at the NYU field of view (fx = 525 / 2), the clean preset (no camera or ToF
# effects) so the warping test measures geometry alone; one second of motion.
_CLEAN = sim_preset("simple", seed=3, frames=30)
SMALL = dataclasses.replace(
    _CLEAN,
    camera=dataclasses.replace(_CLEAN.camera, width=320, height=240, fx=262.5, fy=262.5),
)
TINY = dataclasses.replace(
    SMALL,
    frames=8,
    camera=dataclasses.replace(_CLEAN.camera, width=64, height=48, fx=52.5, fy=52.5),
    tof=dataclasses.replace(_CLEAN.tof, rays_across=128),
)


def _read(path: Path) -> dict[str, list[tuple[int, Any]]]:
    """Return every message of a log by topic: (log time, decoded message)."""
    out: dict[str, list[tuple[int, Any]]] = {}
    with AnyReader([path], default_typestore=typestore()) as reader:
        for conn, log_time, raw in reader.messages():
            out.setdefault(conn.topic, []).append((log_time, reader.deserialize(raw, conn.msgtype)))
    return out


def _stamp(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


@pytest.fixture(scope="module")
def small_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    path = tmp_path_factory.mktemp("sim") / "small.mcap"
    simulate_session(SMALL, path)
    return path, _read(path)


def test_log_opens_with_the_plain_mcap_reader_and_decodes(
    small_log: tuple[Path, dict[str, Any]],
) -> None:
    path, _ = small_log
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        topics = {}
        for _, channel, _, msg in reader.iter_decoded_messages():
            topics[channel.topic] = topics.get(channel.topic, 0) + 1
            assert msg is not None
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert topics == {
        "/tf_static": 1,
        "/camera/color/image_raw": 30,
        "/camera/color/camera_info": 30,
        "/ground_truth/depth": 30,
        "/ground_truth/pose": 30,
        "/tof/zones": topics["/tof/zones"],
    }
    assert 14 <= topics["/tof/zones"] <= 15  # 15 Hz over 29 camera periods, offset at random
    assert metadata["selftof.sim"]["seed"] == "3"


def test_messages_follow_the_agreed_conventions(small_log: tuple[Path, dict[str, Any]]) -> None:
    _, topics = small_log
    _, image = topics["/camera/color/image_raw"][0]
    assert (image.encoding, image.width, image.height, image.step) == ("rgb8", 320, 240, 960)
    assert image.header.frame_id == "camera_color_optical_frame"
    _, info = topics["/camera/color/camera_info"][0]
    np.testing.assert_allclose(np.asarray(info.k).reshape(3, 3), SMALL.camera.intrinsics().K)
    assert info.distortion_model == "plumb_bob" and not np.any(info.d)
    _, depth = topics["/ground_truth/depth"][0]
    assert (depth.encoding, depth.width, depth.height) == ("32FC1", 320, 240)
    assert _stamp(depth) == _stamp(image)
    _, pose = topics["/ground_truth/pose"][0]
    assert pose.header.frame_id == "world" and _stamp(pose) == _stamp(image)
    q = pose.pose.orientation
    assert abs(np.linalg.norm([q.x, q.y, q.z, q.w]) - 1.0) < 1e-9
    _, zones = topics["/tof/zones"][0]
    assert (zones.rows, zones.cols, zones.fov_x_deg) == (8, 8, 45.0)
    assert zones.header.frame_id == "tof_optical_frame"
    assert set(np.unique(zones.target_status)) <= {5, 9, 255}
    valid = np.isin(zones.target_status, (5, 9))
    assert np.all(zones.distance_mm[valid] > 0) and np.all(zones.distance_mm[~valid] == 0)
    assert np.all(zones.distance_mm[valid] < 4000)
    _, tf = topics["/tf_static"][0]
    assert tf.transforms[0].child_frame_id == "tof_optical_frame"


def test_rates_are_30_and_15_hz_on_separate_clocks(small_log: tuple[Path, dict[str, Any]]) -> None:
    _, topics = small_log
    cam = np.array([_stamp(m) for _, m in topics["/camera/color/image_raw"]])
    tof = np.array([_stamp(m) for _, m in topics["/tof/zones"]])
    assert np.median(np.diff(cam)) == pytest.approx(1e9 / 30, abs=1)
    assert np.median(np.diff(tof)) == pytest.approx(1e9 / 15, abs=5e6)  # 1 ms jitter
    assert np.all(np.diff(tof) > 0)
    # Not synchronised: ToF stamps do not sit on camera stamps.
    assert not set(tof.tolist()) & set(cam.tolist())
    # Log times trail the header stamps by the drivers' latency.
    for topic, latency_s in (("/camera/color/image_raw", 0.010), ("/tof/zones", 0.004)):
        lags = {t - _stamp(m) for t, m in topics[topic]}
        assert lags == {round(latency_s * 1e9)}


def _pixels(img: Any, dtype: str, channels: int) -> np.ndarray:
    data = np.frombuffer(np.asarray(img.data).tobytes(), dtype)
    shape = (img.height, img.width, channels) if channels > 1 else (img.height, img.width)
    return data.reshape(shape)


def _pose(msg: Any) -> np.ndarray:
    p, q = msg.pose.position, msg.pose.orientation
    x, y, z, w = q.x, q.y, q.z, q.w
    rot = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = rot, [p.x, p.y, p.z]
    return out


def _warp(
    source: np.ndarray,
    depth_t: np.ndarray,
    k: np.ndarray,
    world_T_t: np.ndarray,
    world_T_s: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Return frame s resampled into frame t through depth_t (H*W, 3) and the valid mask."""
    h, w = depth_t.shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    rays = np.linalg.inv(k) @ np.stack([u.ravel(), v.ravel(), np.ones(h * w)])
    points_t = rays * depth_t.ravel()
    s_T_t = np.linalg.inv(world_T_s) @ world_T_t
    points_s = s_T_t[:3, :3] @ points_t + s_T_t[:3, 3:4]
    z = points_s[2]
    with np.errstate(invalid="ignore", divide="ignore"):
        us, vs = (k @ points_s)[:2] / z
    ok = np.isfinite(depth_t.ravel()) & (z > 0) & (us >= 0) & (us <= w - 1) & (vs >= 0)
    ok &= vs <= h - 1
    us, vs = np.where(ok, us, 0.0), np.where(ok, vs, 0.0)
    u0 = np.clip(np.floor(us).astype(int), 0, w - 2)
    v0 = np.clip(np.floor(vs).astype(int), 0, h - 2)
    a, b = (us - u0)[:, None], (vs - v0)[:, None]
    img = source.astype(np.float64)
    out = (
        img[v0, u0] * (1 - a) * (1 - b)
        + img[v0, u0 + 1] * a * (1 - b)
        + img[v0 + 1, u0] * (1 - a) * b
        + img[v0 + 1, u0 + 1] * a * b
    )
    return out, ok


def test_warping_with_ground_truth_explains_the_next_view(
    small_log: tuple[Path, dict[str, Any]],
) -> None:
    """Frame t+k warped into t with GT depth, K and relative pose matches t far better than with
    a wrong depth or no warp at all (all read back from the log)."""
    _, topics = small_log
    images = [_pixels(m, "u1", 3) for _, m in topics["/camera/color/image_raw"]]
    depths = [_pixels(m, "<f4", 1) for _, m in topics["/ground_truth/depth"]]
    poses = [_pose(m) for _, m in topics["/ground_truth/pose"]]
    k = np.asarray(topics["/camera/color/camera_info"][0][1].k).reshape(3, 3)
    errors: dict[str, list[float]] = {"gt": [], "x1.2": [], "x0.8": [], "none": []}
    for t, s in ((0, 10), (19, 9), (12, 24)):
        target = images[t].reshape(-1, 3).astype(np.float64)
        for name, scale in (("gt", 1.0), ("x1.2", 1.2), ("x0.8", 0.8)):
            warped, ok = _warp(images[s], depths[t] * scale, k, poses[t], poses[s])
            assert ok.mean() > 0.5
            errors[name].append(float(np.abs(warped[ok] - target[ok]).mean()))
        errors["none"].append(float(np.abs(images[s].astype(np.float64) - images[t]).mean()))
    mean = {name: float(np.mean(v)) for name, v in errors.items()}
    # What remains with true geometry is edge aliasing and disocclusions: about a grey level.
    assert mean["gt"] < 2.0, mean
    assert mean["gt"] < 0.6 * mean["x1.2"], mean
    assert mean["gt"] < 0.6 * mean["x0.8"], mean
    assert mean["gt"] < 0.2 * mean["none"], mean


def test_equal_seeds_give_identical_files_and_others_differ(tmp_path: Path) -> None:
    simulate_session(TINY, tmp_path / "a.mcap")
    simulate_session(TINY, tmp_path / "b.mcap", workers=2)
    simulate_session(dataclasses.replace(TINY, seed=4), tmp_path / "c.mcap")
    a = (tmp_path / "a.mcap").read_bytes()
    assert a == (tmp_path / "b.mcap").read_bytes()
    assert a != (tmp_path / "c.mcap").read_bytes()


@pytest.mark.parametrize(("log_format", "name"), [("sqlite3", "bag"), ("ros1", "s.bag")])
def test_other_containers_hold_the_same_content(tmp_path: Path, log_format: str, name: str) -> None:
    reference = _read(_write(tmp_path / "ref.mcap", TINY))
    other = _read(_write(tmp_path / name, dataclasses.replace(TINY, log_format=log_format)))
    assert {k: len(v) for k, v in other.items()} == {k: len(v) for k, v in reference.items()}
    for topic in ("/camera/color/image_raw", "/ground_truth/depth"):
        for (t1, m1), (t2, m2) in zip(reference[topic], other[topic], strict=True):
            assert t1 == t2 and _stamp(m1) == _stamp(m2)
            assert np.asarray(m1.data).tobytes() == np.asarray(m2.data).tobytes()
    for (_, z1), (_, z2) in zip(reference["/tof/zones"], other["/tof/zones"], strict=True):
        np.testing.assert_array_equal(z1.distance_mm, z2.distance_mm)


def _write(path: Path, cfg: SimConfig) -> Path:
    simulate_session(cfg, path)
    return path


def test_jpeg_and_tof_image_formats(tmp_path: Path) -> None:
    import cv2

    cfg = dataclasses.replace(TINY, image_format="jpeg", tof_format="image")
    topics = _read(_write(tmp_path / "j.mcap", cfg))
    raw = _read(_write(tmp_path / "r.mcap", TINY))
    assert "/camera/color/image_raw" not in topics and "/tof/zones" not in topics
    _, jpeg = topics["/camera/color/image_raw/compressed"][0]
    assert jpeg.format == "jpeg"
    decoded = cv2.imdecode(np.asarray(jpeg.data), cv2.IMREAD_COLOR)[:, :, ::-1]
    reference = _pixels(raw["/camera/color/image_raw"][0][1], "u1", 3)
    assert np.abs(decoded.astype(int) - reference).mean() < 10.0  # chroma-subsampled 64x48
    _, tof_img = topics["/tof/depth/image_raw"][0]
    _, tof_info = topics["/tof/depth/camera_info"][0]
    assert (tof_img.encoding, tof_img.width, tof_img.height) == ("32FC1", 8, 8)
    k = np.asarray(tof_info.k).reshape(3, 3)
    assert k[0, 2] == 3.5 and k[0, 0] == pytest.approx(3.5 / np.tan(np.radians(22.5)))
    depth = _pixels(tof_img, "<f4", 1)
    _, zones = raw["/tof/zones"][0]
    valid = np.isin(zones.target_status, (5, 9)).reshape(8, 8)
    np.testing.assert_array_equal(np.isnan(depth), ~valid)
    np.testing.assert_allclose(
        depth[valid], zones.distance_mm.reshape(8, 8)[valid] / 1000.0, atol=1e-6
    )


def test_existing_output_is_kept_unless_overwrite(tmp_path: Path) -> None:
    path = tmp_path / "a.mcap"
    simulate_session(TINY, path)
    before = path.read_bytes()
    with pytest.raises(UsageError, match="already exists"):
        simulate_session(dataclasses.replace(TINY, seed=TINY.seed + 1), path)
    assert path.read_bytes() == before
    simulate_session(dataclasses.replace(TINY, seed=TINY.seed + 1), path, overwrite=True)
    assert path.read_bytes() != before and path.read_bytes()[:5] == b"\x89MCAP"


def test_a_file_it_did_not_write_is_never_replaced(tmp_path: Path) -> None:
    path = tmp_path / "a.mcap"
    path.write_bytes(b"user data")
    for overwrite in (False, True):
        with pytest.raises(UsageError, match="is not an MCAP log"):
            simulate_session(TINY, path, overwrite=overwrite)
    assert path.read_bytes() == b"user data"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.mcap"]


def test_bad_config_is_a_usage_error(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="grid"):
        simulate_session(dataclasses.replace(TINY, tof=ToFConfig(grid=6)), tmp_path / "x.mcap")
    assert list(tmp_path.iterdir()) == []


def test_a_rendered_session_is_freed_once_it_is_no_longer_used() -> None:
    # A functools.cache on a SimSession method kept every session (scene, textures) alive for
    # the life of the process: a corpus render grew to 12 GB in one worker and was OOM-killed.
    import gc
    import weakref

    from selftof.sim.session import SimSession

    cfg = sim_preset("default", seed=2, frames=3)  # motion blur on: it uses the pixel grid
    cfg = dataclasses.replace(cfg, camera=dataclasses.replace(cfg.camera, width=64, height=48))
    session = SimSession(cfg)
    frames = list(session.camera_frames(1))
    assert len(frames) == 3
    ref = weakref.ref(session)
    del session, frames
    gc.collect()
    assert ref() is None
