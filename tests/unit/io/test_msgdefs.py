"""selftof's own message definitions."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from selftof.io.msgdefs import TOF_ZONES_MSG, TOF_ZONES_TYPE, typestore

REPO = Path(__file__).resolve().parents[3]


def test_embedded_definition_matches_schemas_folder() -> None:
    on_disk = (REPO / "schemas" / "selftof_msgs" / "msg" / "ToFZones.msg").read_text()
    assert on_disk == TOF_ZONES_MSG


def test_tof_zones_round_trips_through_cdr() -> None:
    store = typestore()
    msg_type = store.types[TOF_ZONES_TYPE]
    header = store.types["std_msgs/msg/Header"](
        stamp=store.types["builtin_interfaces/msg/Time"](sec=3, nanosec=4), frame_id="tof"
    )
    distance = np.arange(64, dtype=np.int16) * 10
    msg = msg_type(
        header=header,
        rows=8,
        cols=8,
        fov_x_deg=45.0,
        fov_y_deg=45.0,
        distance_mm=distance,
        range_sigma_mm=np.full(64, 12, np.uint16),
        target_status=np.full(64, 5, np.uint8),
    )
    back = store.deserialize_cdr(store.serialize_cdr(msg, TOF_ZONES_TYPE), TOF_ZONES_TYPE)
    np.testing.assert_array_equal(back.distance_mm, distance)
    assert back.distance_mm.dtype == np.int16
    assert back.header.stamp.sec == 3
