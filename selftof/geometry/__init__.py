"""Camera model, rigid transforms, warping, the zone tiling, scale recovery, zone upsampling.

Everything here is torch, batch-size agnostic and takes its device and dtype from its inputs.
`selftof.geometry.tof_histogram` (the DELTAR zone histogram) is imported on its own.
"""

from selftof.geometry.camera import backproject, pixel_grid, project, scale_intrinsics
from selftof.geometry.errors import ShapeError
from selftof.geometry.pose import (
    axis_angle_to_rotation,
    compose,
    invert_se3,
    rotation_to_axis_angle,
    se3_from_axis_angle,
)
from selftof.geometry.scale import (
    ScaleResult,
    apply_scale,
    depth_to_disp,
    disp_to_depth,
    mms_scale,
    ms_scale,
)
from selftof.geometry.upsample import (
    EMPTY_FRAME_DEPTH,
    GUIDED_REFERENCE_HEIGHT,
    PUBLISHED_GUIDED_EPS,
    PUBLISHED_GUIDED_RADIUS_PX,
    bilinear_zones,
    box_filter,
    fill_invalid_zones,
    guided_filter,
    guided_zones,
    scaled_guided_radius,
)
from selftof.geometry.warp import WarpResult, inverse_warp
from selftof.geometry.zones import (
    upsample_zones,
    zone_blocks,
    zone_mean,
    zone_median,
    zone_size,
)

__all__ = [
    "EMPTY_FRAME_DEPTH",
    "GUIDED_REFERENCE_HEIGHT",
    "PUBLISHED_GUIDED_EPS",
    "PUBLISHED_GUIDED_RADIUS_PX",
    "ScaleResult",
    "ShapeError",
    "WarpResult",
    "apply_scale",
    "axis_angle_to_rotation",
    "backproject",
    "bilinear_zones",
    "box_filter",
    "compose",
    "depth_to_disp",
    "disp_to_depth",
    "fill_invalid_zones",
    "guided_filter",
    "guided_zones",
    "inverse_warp",
    "invert_se3",
    "mms_scale",
    "ms_scale",
    "pixel_grid",
    "project",
    "rotation_to_axis_angle",
    "scale_intrinsics",
    "scaled_guided_radius",
    "se3_from_axis_angle",
    "upsample_zones",
    "zone_blocks",
    "zone_mean",
    "zone_median",
    "zone_size",
]
