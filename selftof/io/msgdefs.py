"""Message definitions selftof defines, embedded so the installed package needs no data files.

`schemas/selftof_msgs/msg/ToFZones.msg` holds the same text for users; a test keeps them identical.
"""

from __future__ import annotations

from functools import cache
from typing import Any

__all__ = ["TOF_ZONES_MSG", "TOF_ZONES_TYPE", "typestore"]

TOF_ZONES_TYPE = "selftof_msgs/msg/ToFZones"

TOF_ZONES_MSG = """\
# One frame of a multi-zone time-of-flight sensor (ST VL53L5CX / VL53L8CX / VL53L7CX and kin),
# as ST's ULD driver reports it: per zone the distance, its 1-sigma noise and the target status.
#
# Zones are row-major, rows * cols of them. Row 0 is the top of the sensor's field of view and
# column 0 its left, as seen looking out of the sensor (the camera's view when co-located);
# drivers whose order differs (ST returns zones transposed against the datasheet's map) reorder
# before publishing, or selftof's zone layout options undo it.
#
# target_status: 5 = valid, 9 = valid (merged pulse), 6 = valid without wrap-around check,
# 255 = no target, others = ST's error codes. selftof treats {5, 9} as valid by default.

std_msgs/Header header
uint8 rows
uint8 cols
# Full field of view across the zones, horizontal and vertical, degrees (45 x 45 for the L5).
float32 fov_x_deg
float32 fov_y_deg
# rows * cols each.
int16[] distance_mm
uint16[] range_sigma_mm
uint8[] target_status
"""


@cache
def typestore() -> Any:
    """Return a rosbags ROS 2 typestore that also knows selftof's own messages."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg(TOF_ZONES_MSG, TOF_ZONES_TYPE))
    return store
