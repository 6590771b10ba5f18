"""A robot session's stops reach the dataset as still frames, and ingest drops their triplets."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from selftof.config import apply_overrides
from selftof.data.config import IngestConfig, LayoutConfig, TripletConfig
from selftof.data.ingest import ingest_logs
from selftof.data.triplets import select_triplets
from selftof.sim import SimSession, sim_preset, simulate_session

# Four seconds of a robot that drives 1.2 s and stops 1.2 s, every camera effect on (noise,
# auto exposure, JPEG): still frames differ only by the sensor's noise.
_BASE = sim_preset("default", seed=11, frames=120)
CFG = apply_overrides(
    dataclasses.replace(
        _BASE,
        camera=dataclasses.replace(_BASE.camera, width=160, height=120, fx=131.25, fy=131.25),
        tof=dataclasses.replace(_BASE.tof, rays_across=128),
    ),
    ["motion.profile=robot", "motion.drive_s=1.2,1.2", "motion.stop_s=1.2,1.2"],
)


def test_ingest_drops_the_triplets_of_a_stop(tmp_path: Path) -> None:
    log = tmp_path / "robot.mcap"
    simulate_session(CFG, log)
    triplets = TripletConfig(val_fraction=0.0)
    cfg = IngestConfig(layout=LayoutConfig(width=96, height=96), triplets=triplets)
    summary = ingest_logs([log], tmp_path / "ds", cfg)

    session = SimSession(CFG)
    stops = session.trajectory.stops_s
    stamps = np.load(tmp_path / "ds" / "stamp_ns.npy")
    times = (stamps - CFG.start_time_ns) / 1e9
    candidates, _ = select_triplets(
        stamps, triplets.stride, triplets.offset_s, triplets.offset_tolerance
    )

    def still(pair: tuple[int, int]) -> bool:
        """Target and source both inside the same stop: the camera did not move between."""
        a, b = times[pair[0]], times[pair[1]]
        return any(start <= min(a, b) and max(a, b) <= end for start, end in stops)

    still_pairs = {tuple(t) for t in candidates if still((t[0], t[1])) or still((t[1], t[2]))}
    kept = {tuple(t) for t in np.load(tmp_path / "ds" / "triplets.npy")}
    assert still_pairs, "the session should stop for longer than a triplet spans"
    assert not kept & still_pairs
    assert summary.logs[0].still >= len(still_pairs)
    assert len(kept) >= len(candidates) // 3  # the drives keep theirs
