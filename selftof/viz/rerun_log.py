"""Log selftof's records to a Rerun recording under one documented entity tree.

Entity tree (docs/viewer.md):

| entity | archetype | what |
| --- | --- | --- |
| `world` | ViewCoordinates | the world frame's axes (the camera's, RDF, when the log has no pose) |
| `world/camera` | Transform3D | `world_T_cam`, the camera optical frame in the world |
| `world/camera/image` | Pinhole, EncodedImage | intrinsics and RGB image (JPEG or PNG; or Image) |
| `world/camera/image/zones` | Boxes2D | where the ToF zones fall in the image, by validity |
| `world/camera/depth` | Pinhole, EncodedDepthImage | enhanced depth (PNG, mm) on its own grid |
| `world/camera/points` | Points3D | enhanced depth back-projected, coloured by the RGB it sees |
| `world/camera/tof` | Points3D | the valid zones, each at its centre ray and its depth |
| `tof/depth` | DepthImage | the coarse (rows, cols) zone depth (metres, 0 = invalid) |
| `gt/depth` | EncodedDepthImage | ground-truth depth (16-bit PNG, mm; or DepthImage, metres) |
| `gt/abs_rel` | EncodedImage | per-pixel abs-rel error of the enhanced depth against ground truth |
| `metrics/abs_rel` | Scalars | its mean over the frame, as a time series |

The Pinholes sit on the image entities, not on `world/camera`, so that 3D things in the camera
frame (the point clouds) can live under the camera transform without falling into image space,
and so that enhanced depth keeps its own pixel grid (the zone layout's crop of the camera image,
resized) beside the camera's.
Images are stored compressed as `ViewConfig` says (`selftof.viz.encode`): JPEG camera and error
images, 16-bit PNG depth. Every function takes the `rr.RecordingStream` to log to; nothing here
touches Rerun's globals.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import numpy.typing as npt
import rerun as rr
import rerun.blueprint as rrb

from selftof.data.layout import ZoneLayout
from selftof.types import Intrinsics, ToFFrame
from selftof.viz.config import ViewConfig
from selftof.viz.depth import (
    abs_rel_map,
    backproject,
    colorize,
    point_colors,
    point_stride,
    region_boxes,
    zone_points,
)
from selftof.viz.encode import ImageFormat, encode_depth_png, encode_rgb

__all__ = [
    "ABS_REL_SERIES",
    "CAMERA",
    "ENHANCED",
    "GT_ABS_REL",
    "GT_DEPTH",
    "IMAGE",
    "POINTS",
    "TOF_DEPTH",
    "TOF_POINTS",
    "WORLD",
    "ZONES",
    "blueprint",
    "log_abs_rel",
    "log_camera_pose",
    "log_encoded_image",
    "log_enhanced_depth",
    "log_ground_truth",
    "log_image",
    "log_pinhole",
    "log_tof",
    "log_world_axes",
    "set_time",
]

WORLD = "world"
CAMERA = "world/camera"
IMAGE = "world/camera/image"
ZONES = "world/camera/image/zones"
ENHANCED = "world/camera/depth"
POINTS = "world/camera/points"
TOF_POINTS = "world/camera/tof"
TOF_DEPTH = "tof/depth"
GT_DEPTH = "gt/depth"
GT_ABS_REL = "gt/abs_rel"
ABS_REL_SERIES = "metrics/abs_rel"

LOG_TIME = "log_time"
FRAME = "frame"

# Rerun puts pixel centres at half-integers (the top-left pixel's centre is (0.5, 0.5); rerun
# issue #3896), like the zone layout's pixel-corner coordinates; selftof's intrinsics follow
# OpenCV (centres at integers). The Pinhole's principal point moves by half a pixel.
_RERUN_PIXEL_OFFSET = 0.5

# Zone outline colours: a valid return, a return the sensor flagged, no return at all.
_VALID_RGB = (40, 220, 80)
_FLAGGED_RGB = (240, 70, 40)
_NO_TARGET_RGB = (150, 150, 150)
_NO_TARGET_STATUS = 255
# Size of a ToF zone point in the 3D view, metres.
_TOF_POINT_RADIUS_M = 0.02
# Distance of the camera frustum's image plane in the 3D view, metres (a small frustum that does
# not hide the scene in front of it).
_IMAGE_PLANE_DISTANCE_M = 0.3

# ST's ULD API target statuses (its user manual, UM2884), for the zone labels.
_STATUS_NAMES: dict[int, str] = {
    0: "no update",
    1: "signal too low",
    2: "range phase check",
    3: "sigma threshold",
    4: "phase consistency",
    5: "valid",
    6: "valid, no wrap-around check",
    7: "event consistency",
    8: "min signal",
    9: "valid, merged pulse",
    10: "previous range had no target",
    11: "range ignore threshold",
    12: "target due to blur",
    14: "long-tail filter",
    255: "no target",
}


def set_time(rec: rr.RecordingStream, log_time_ns: int, frame: int) -> None:
    """Set the recording's clock: the log time (ns) and the camera frame index."""
    rec.set_time(LOG_TIME, timestamp=np.datetime64(int(log_time_ns), "ns"))
    rec.set_time(FRAME, sequence=int(frame))


def log_world_axes(rec: rr.RecordingStream, has_pose: bool) -> None:
    """Declare the world's axes: z up with a pose, the camera's optical axes without one.

    With a pose the world is the log's own frame, z up as ROS's REP 103 has world frames (and as
    the simulator's is); without one the camera stays at the origin and the world is its optical
    frame (x right, y down, z forward).
    """
    axes = rr.ViewCoordinates.RIGHT_HAND_Z_UP if has_pose else rr.ViewCoordinates.RDF
    rec.log(WORLD, axes, static=True)


def log_camera_pose(rec: rr.RecordingStream, world_T_cam: npt.NDArray[np.float64]) -> None:
    """Place the camera optical frame in the world: `world_T_cam` (4, 4)."""
    T = np.asarray(world_T_cam, np.float64)
    rec.log(CAMERA, rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))


def log_pinhole(rec: rr.RecordingStream, K: Intrinsics) -> None:
    """Log the camera intrinsics as the Pinhole of the image entity (optical frame, RDF)."""
    _log_pinhole(rec, IMAGE, K)


def _log_pinhole(rec: rr.RecordingStream, entity: str, K: Intrinsics) -> None:
    rec.log(
        entity,
        rr.Pinhole(
            focal_length=[K.fx, K.fy],
            principal_point=[K.cx + _RERUN_PIXEL_OFFSET, K.cy + _RERUN_PIXEL_OFFSET],
            width=K.width,
            height=K.height,
            camera_xyz=rr.ViewCoordinates.RDF,
            image_plane_distance=_IMAGE_PLANE_DISTANCE_M,
        ),
    )


def log_image(
    rec: rr.RecordingStream, image_rgb: npt.NDArray[np.uint8], cfg: ViewConfig | None = None
) -> None:
    """Log the RGB camera image (H, W, 3), compressed as `cfg.image_format` says."""
    cfg = cfg or ViewConfig()
    rec.log(IMAGE, _rgb_image(image_rgb, cfg.image_format, cfg.jpeg_quality))


def _rgb_image(
    image_rgb: npt.NDArray[np.uint8], image_format: ImageFormat, jpeg_quality: int
) -> rr.Image | rr.EncodedImage:
    """Return an RGB image (H, W, 3) as an EncodedImage (JPEG or PNG), or an Image for "raw"."""
    encoded = encode_rgb(image_rgb, image_format, jpeg_quality)
    if encoded is None:
        return rr.Image(image_rgb, color_model="RGB")
    return rr.EncodedImage(contents=encoded[0], media_type=encoded[1])


def log_encoded_image(rec: rr.RecordingStream, data: bytes, media_type: str) -> None:
    """Log a compressed camera image as it is (`image/jpeg` or `image/png` bytes)."""
    rec.log(IMAGE, rr.EncodedImage(contents=data, media_type=media_type))


def _depth_image(
    depth_m: npt.NDArray[np.float32], cfg: ViewConfig, exact: bool = False
) -> rr.DepthImage | rr.EncodedDepthImage:
    """Return a depth image with the config's fixed colour range (0 = no depth): a 16-bit PNG
    (`cfg.depth_format` "png", unless `exact`) or float32 metres."""
    lo, hi = cfg.depth_range_m
    if cfg.depth_format == "png" and not exact:
        blob, units_per_m = encode_depth_png(depth_m)
        # Rerun's `meter` is depth units per metre, and the colour range is in those units.
        return rr.EncodedDepthImage(
            blob,
            media_type="image/png",
            meter=units_per_m,
            colormap=cfg.depth_colormap,
            depth_range=(lo * units_per_m, hi * units_per_m),
            magnification_filter="nearest",
        )
    clean = np.where(np.isfinite(depth_m), depth_m, 0.0).astype(np.float32)
    return rr.DepthImage(
        clean,
        meter=1.0,
        colormap=cfg.depth_colormap,
        depth_range=cfg.depth_range_m,
        magnification_filter="nearest",
    )


def _zone_labels(tof: ToFFrame) -> list[str]:
    """Return one label per zone: its distance, or why it is invalid."""
    depth = tof.depth_m.reshape(-1)
    valid = tof.valid.reshape(-1)
    status = tof.status.reshape(-1) if tof.status.size == depth.size else None
    labels = []
    for i in range(depth.size):
        code = int(status[i]) if status is not None else None
        why = f"status {code}: {_STATUS_NAMES.get(code, 'unknown')}" if code is not None else ""
        if valid[i]:
            labels.append(f"{depth[i]:.2f} m" + (f" ({why})" if why else ""))
        else:
            labels.append(f"invalid ({why})" if why else "invalid")
    return labels


def _zone_colors(tof: ToFFrame) -> npt.NDArray[np.uint8]:
    """Return one outline colour per zone (rows * cols, 3): valid, flagged or no target."""
    valid = tof.valid.reshape(-1)
    colors = np.empty((valid.size, 3), np.uint8)
    colors[:] = _FLAGGED_RGB
    if tof.status.size == valid.size:
        colors[tof.status.reshape(-1) == _NO_TARGET_STATUS] = _NO_TARGET_RGB
    else:
        # Without statuses (a depth-image driver) an invalid zone is one with no return.
        colors[:] = _NO_TARGET_RGB
    colors[valid] = _VALID_RGB
    return colors


def log_tof(
    rec: rr.RecordingStream,
    tof: ToFFrame,
    layout: ZoneLayout | None,
    K: Intrinsics | None,
    cfg: ViewConfig,
) -> None:
    """Log one ToF frame: the coarse depth and, with the zone layout and camera intrinsics, the
    zones on the image (outlines) and in 3D (points).

    The zones are shown in the layout's order (transposed or mirrored as configured), the order
    in which they tile the image, so the coarse view and the outlines agree with the RGB.
    """
    arranged = tof if layout is None else _arranged(tof, layout)
    # The zone grid is a few hundred bytes: kept exact, float32.
    rec.log(TOF_DEPTH, _depth_image(arranged.depth_m, cfg, exact=True))
    if layout is None or K is None:
        return
    boxes = region_boxes(layout.region, layout.model_grid)
    rec.log(
        ZONES,
        rr.Boxes2D(
            array=boxes,
            array_format=rr.Box2DFormat.XYXY,
            colors=_zone_colors(arranged),
            labels=_zone_labels(arranged),
            show_labels=False,
        ),
    )
    valid = arranged.valid.reshape(-1)
    points = zone_points(arranged.depth_m, boxes, K)[valid]
    lo, hi = cfg.depth_range_m
    rec.log(
        TOF_POINTS,
        rr.Points3D(
            points,
            colors=colorize(points[:, 2], lo, hi, cfg.depth_colormap),
            radii=_TOF_POINT_RADIUS_M,
        ),
    )


def _arranged(tof: ToFFrame, layout: ZoneLayout) -> ToFFrame:
    """Return the ToF frame with its zones in the layout's (model) order."""
    return replace(
        tof,
        depth_m=layout.arrange(tof.depth_m),
        valid=layout.arrange(tof.valid),
        sigma_m=layout.arrange(tof.sigma_m) if tof.sigma_m.size else tof.sigma_m,
        status=layout.arrange(tof.status) if tof.status.size else tof.status,
    )


def log_enhanced_depth(
    rec: rr.RecordingStream,
    depth_m: npt.NDArray[np.float32],
    depth_K: Intrinsics | None,
    camera_K: Intrinsics | None,
    image_rgb: npt.NDArray[np.uint8] | None,
    cfg: ViewConfig,
) -> None:
    """Log enhanced depth (H, W) as it was written (its own pixel grid, no resampling): a
    DepthImage under its own Pinhole `depth_K`, and a point cloud back-projected with `depth_K`,
    coloured by `image_rgb` (the camera frame of the same stamp, with `camera_K`) or by depth.

    Enhanced depth shares the camera's optical frame: `enhance` crops and resizes the camera
    image (the zone layout), which moves and scales the intrinsics but not the frame. Without
    `depth_K` only the image is logged.
    """
    if depth_K is not None:
        _log_pinhole(rec, ENHANCED, depth_K)
    rec.log(ENHANCED, _depth_image(depth_m, cfg))
    if depth_K is None:
        return
    stride = point_stride(depth_K.height, depth_K.width, cfg.max_points)
    points, rows, cols = backproject(depth_m, depth_K, stride)
    if image_rgb is not None and camera_K is not None:
        colors = point_colors(rows, cols, depth_K, image_rgb, camera_K)
    else:
        lo, hi = cfg.depth_range_m
        colors = colorize(points[:, 2], lo, hi, cfg.depth_colormap)
    rec.log(
        POINTS, rr.Points3D(points, colors=colors, radii=_cell_radius_m(points, stride, depth_K))
    )


def _cell_radius_m(points: npt.NDArray[np.float32], stride: int, K: Intrinsics) -> float:
    """Return one radius (metres) for a cloud of every `stride`-th pixel: a disc that covers its
    grid cell (spacing / sqrt 2) at the cloud's median depth, so a subsampled surface still reads
    as a surface rather than as dots."""
    if points.size == 0:
        return 0.0
    spacing_m = stride * float(np.median(points[:, 2])) / (0.5 * (K.fx + K.fy))
    return spacing_m / math.sqrt(2.0)


def log_ground_truth(
    rec: rr.RecordingStream, gt_depth_m: npt.NDArray[np.float32], cfg: ViewConfig
) -> None:
    """Log ground-truth depth (H, W), metres, 0 or NaN where none."""
    rec.log(GT_DEPTH, _depth_image(gt_depth_m, cfg))


def log_abs_rel(
    rec: rr.RecordingStream,
    pred_m: npt.NDArray[np.float32],
    gt_depth_m: npt.NDArray[np.float32],
    cfg: ViewConfig,
) -> float | None:
    """Log the abs-rel error of `pred_m` against `gt_depth_m` (both (H, W), one pixel grid): as
    an image with a fixed colour range, and its mean as a time series.

    Returns the mean over pixels where both have depth, or None where there are none.
    """
    err = abs_rel_map(pred_m, gt_depth_m)
    colours = colorize(err, 0.0, cfg.abs_rel_max, cfg.error_colormap)
    rec.log(GT_ABS_REL, _rgb_image(colours, cfg.image_format, cfg.jpeg_quality))
    finite = np.isfinite(err)
    if not finite.any():
        return None
    mean = float(err[finite].mean())
    rec.log(ABS_REL_SERIES, rr.Scalars(mean))
    return mean


def blueprint(has_tof: bool, has_enhanced: bool, has_gt: bool) -> rrb.Blueprint:
    """Return the layout: the 2D views side by side (RGB + zones, ToF, enhanced depth, ground
    truth, error) beside one 3D view of the scene."""
    top: list[rrb.View] = [
        rrb.Spatial2DView(
            name="RGB + ToF zones", origin=IMAGE, contents=["+ $origin", f"+ {ZONES}"]
        )
    ]
    if has_tof:
        top.append(rrb.Spatial2DView(name="ToF zones (m)", origin=TOF_DEPTH))
    bottom: list[rrb.View] = []
    if has_enhanced:
        top.append(
            rrb.Spatial2DView(name="enhanced depth (m)", origin=ENHANCED, contents=["+ $origin"])
        )
    if has_gt:
        bottom.append(rrb.Spatial2DView(name="ground truth (m)", origin=GT_DEPTH))
        if has_enhanced:
            bottom.append(rrb.Spatial2DView(name="abs-rel error", origin=GT_ABS_REL))
            bottom.append(rrb.TimeSeriesView(name="mean abs-rel", origin=ABS_REL_SERIES))
    two_d: rrb.Container = (
        rrb.Vertical(rrb.Horizontal(*top), rrb.Horizontal(*bottom))
        if bottom
        else rrb.Horizontal(*top)
    )
    # The enhanced DepthImage under its Pinhole would be drawn again in 3D as a depth cloud in
    # the colour map, with a second frustum; the RGB-coloured Points3D already show it there.
    three_d = rrb.Spatial3DView(
        name="3D scene", origin=WORLD, contents=["+ $origin/**", f"- {ENHANCED}"]
    )
    return rrb.Blueprint(
        rrb.Horizontal(two_d, three_d, column_shares=[3, 2]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed"),
    )
