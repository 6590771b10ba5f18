"""The streaming pairer gives the pairs `pair_nearest` gives on the whole log."""

from __future__ import annotations

import numpy as np
import pytest

from selftof.data.stream import Pair, StreamPairer, StreamSyncConfig
from selftof.data.sync import pair_nearest, sync_tolerance_ns
from selftof.errors import UsageError

MS = 1_000_000


def _stream(
    cam_ns: np.ndarray,
    cam_log: np.ndarray,
    tof_ns: np.ndarray,
    tof_log: np.ndarray,
    tolerance_ns: int,
    cfg: StreamSyncConfig | None = None,
) -> tuple[list[Pair[int, int]], int]:
    """Feed both streams in log-time order; return the pairs and the most frames ever held."""
    events = [(int(t), 0, i) for i, t in enumerate(cam_log)]
    events += [(int(t), 1, i) for i, t in enumerate(tof_log)]
    events.sort()
    pairer: StreamPairer[int, int] = StreamPairer(tolerance_ns, cfg)
    out: list[Pair[int, int]] = []
    held = 0
    for log_time, kind, i in events:
        if kind == 0:
            out.extend(pairer.add_camera(int(cam_ns[i]), log_time, i))
        else:
            out.extend(pairer.add_tof(int(tof_ns[i]), log_time, i))
        held = max(held, pairer.pending)
    out.extend(pairer.flush())
    return out, held


def _ingest_pairs(
    cam_ns: np.ndarray, cam_order: np.ndarray, tof_ns: np.ndarray, tof_order: np.ndarray, tol: int
) -> dict[int, int]:
    """Return camera index -> ToF index as ingest pairs them (arrival order, stable sort)."""
    cam = cam_ns[cam_order]
    tof = tof_ns[tof_order]
    order = np.argsort(tof, kind="stable")
    pair = pair_nearest(cam, tof[order], tol)
    return {
        int(cam_order[i]): int(tof_order[order[p]]) if p >= 0 else -1 for i, p in enumerate(pair)
    }


@pytest.mark.parametrize("seed", range(12))
def test_random_jittered_logs_pair_as_ingest_does(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 300
    cam_ns = (np.arange(n) * (1e9 / 30) + rng.normal(0, 1 * MS, n)).astype(np.int64)
    m = n // 2
    # A 15 Hz sensor on its own clock, jittered by a few ms, with dropouts and duplicate stamps.
    tof_ns = rng.uniform(0, 66 * MS) + np.arange(m) * (1e9 / 15) + rng.normal(0, 6 * MS, m)
    tof_ns = np.sort(tof_ns.astype(np.int64))
    tof_ns = np.delete(tof_ns, rng.choice(m, 10, replace=False))
    tof_ns[5] = tof_ns[4]
    # Logged after the stamp with varying latency (and so not always in stamp order).
    cam_log = cam_ns + rng.integers(5 * MS, 40 * MS, cam_ns.size)
    tof_log = tof_ns + rng.integers(1 * MS, 90 * MS, tof_ns.size)
    tol = int(rng.choice([sync_tolerance_ns(tof_ns, None), 20 * MS, 5 * MS]))

    pairs, held = _stream(cam_ns, cam_log, tof_ns, tof_log, tol)
    cam_order = np.argsort(cam_log, kind="stable")
    tof_order = np.argsort(tof_log, kind="stable")
    expected = _ingest_pairs(cam_ns, cam_order, tof_ns, tof_order, tol)

    assert [p.camera for p in pairs] == list(cam_order), "pairs come out in arrival order"
    got = {p.camera: (p.tof if p.tof is not None else -1) for p in pairs}
    assert got == expected
    paired = sum(v >= 0 for v in got.values())
    assert 0 < paired < n or tol > 30 * MS, "the case has both kinds of frame"
    for p in pairs:
        if p.tof is not None:
            assert p.offset_ns == tof_ns[p.tof] - cam_ns[p.camera]
            assert abs(p.offset_ns) <= tol
    assert held < 40, "only the last fraction of a second is held"


def test_ties_go_to_the_earlier_stamp_and_the_window_is_inclusive() -> None:
    cam = np.array([50, 100, 149], np.int64) * MS
    tof = np.array([0, 100, 200], np.int64) * MS
    pairs, _ = _stream(cam, cam, tof, tof, 50 * MS)
    assert [p.tof for p in pairs] == [0, 1, 1]
    assert [p.offset_ns for p in pairs] == [-50 * MS, 0, -49 * MS]
    # Just outside the window, nothing.
    pairs, _ = _stream(cam, cam, tof, tof, 49 * MS)
    assert [p.tof for p in pairs] == [None, 1, 1]
    assert pairs[0].offset_ns == 0


def test_a_frame_waits_for_a_later_nearer_tof_frame() -> None:
    pairer: StreamPairer[str, str] = StreamPairer(40 * MS)
    assert pairer.add_tof(0, 1 * MS, "early") == []
    assert pairer.add_camera(30 * MS, 31 * MS, "cam") == []
    assert pairer.pending == 1
    # The nearer frame arrives later; a frame past the window plus reorder_s releases the camera.
    assert pairer.add_tof(35 * MS, 36 * MS, "near") == []
    (pair,) = pairer.add_tof(200 * MS, 201 * MS, "far")
    assert (pair.camera, pair.tof, pair.offset_ns) == ("cam", "near", 5 * MS)


def test_log_time_alone_releases_a_frame_when_the_sensor_stops() -> None:
    pairer: StreamPairer[str, str] = StreamPairer(30 * MS, StreamSyncConfig(max_delay_s=0.5))
    pairer.add_tof(0, 0, "last")
    assert pairer.add_camera(10 * MS, 11 * MS, "cam") == []
    assert pairer.advance(400 * MS) == []
    (pair,) = pairer.advance(600 * MS)
    assert pair.tof == "last"
    assert pairer.add_camera(5_000 * MS, 5_001 * MS, "alone") == []
    (pair,) = pairer.flush()
    assert pair.tof is None


def test_release_oldest_pairs_at_once() -> None:
    pairer: StreamPairer[str, str] = StreamPairer(30 * MS)
    pairer.add_tof(0, 0, "z")
    pairer.add_camera(10 * MS, 11 * MS, "a")
    (pair,) = pairer.release_oldest()
    assert (pair.camera, pair.tof) == ("a", "z")
    assert pairer.release_oldest() == []


def test_tolerance_is_ingests() -> None:
    stamps = np.array([0, 66, 133, 200, 266], np.int64) * MS
    assert sync_tolerance_ns(stamps[::-1], None) == int(66.5 * MS) // 2
    assert sync_tolerance_ns(stamps, 0.02) == 20 * MS
    with pytest.raises(UsageError):
        StreamPairer(-1)
    with pytest.raises(UsageError):
        StreamSyncConfig(max_delay_s=-1.0)
