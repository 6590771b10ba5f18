"""Options and parsers the log-reading commands share (inspect, ingest, enhance, evaluate, view).

One place for what the topic, layout and ToF options mean, so every command reads a log the way
`selftof ingest` does.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from selftof.types import ProgressCallback
from selftof_cli.common import progress_bar

if TYPE_CHECKING:
    from selftof.data.config import LayoutConfig, ToFConfig

__all__ = [
    "layout_config",
    "layout_options",
    "lazy_progress",
    "max_range_option",
    "parse_floats",
    "parse_intrinsics",
    "parse_valid_status",
    "sync_tolerance_option",
    "tof_config",
    "topic_options",
    "valid_status_option",
]


def topic_options(func: Any) -> Any:
    """Add the --*-topic options that name a log's camera, camera info, ToF and ground truth."""
    for option in reversed(
        [
            click.option("--camera-topic", help="Camera image topic, when several fit."),
            click.option("--camera-info-topic", help="Camera intrinsics topic (CameraInfo)."),
            click.option("--tof-topic", help="ToF topic (zones message or 8x8 / 4x4 image)."),
            click.option("--tof-info-topic", help="CameraInfo of a ToF image topic (its FoV)."),
            click.option("--gt-topic", help="Ground-truth depth topic; 'none' to leave it out."),
        ]
    ):
        func = option(func)
    return func


def layout_options(func: Any) -> Any:
    """Add --intrinsics and the zone layout options (--layout, --tof-fov, transpose and flips)."""
    for option in reversed(
        [
            click.option(
                "--intrinsics", help="fx,fy,cx,cy of the camera, for logs without a camera info."
            ),
            click.option(
                "--layout",
                default="fov",
                show_default=True,
                help="Zone layout: fov, full, or a JSON file of per-zone pixel boxes.",
            ),
            click.option("--tof-fov", help="ToF field of view in degrees: H or H,V (fov layout)."),
            click.option("--transpose-zones", is_flag=True, help="Transpose the zone grid."),
            click.option(
                "--flip-zones-x", is_flag=True, help="Mirror the zone columns (after transpose)."
            ),
            click.option(
                "--flip-zones-y", is_flag=True, help="Mirror the zone rows (after transpose)."
            ),
        ]
    ):
        func = option(func)
    return func


def valid_status_option(func: Any) -> Any:
    """Add --valid-status (the ST target statuses counted as valid)."""
    return click.option(
        "--valid-status",
        default="5,9",
        show_default=True,
        help="ST target statuses that count as a valid zone (comma separated, 0-255).",
    )(func)


def max_range_option(func: Any = None, *, log_only: bool = False) -> Any:
    """Add --max-range (zones farther than this are invalid); `log_only` says so in its help."""
    text = "Farther zones are invalid (m, > 0)."
    option = click.option(
        "--max-range",
        type=click.FloatRange(0.0, min_open=True),
        default=4.0,
        show_default=True,
        help=f"Log only: {text[0].lower()}{text[1:]}" if log_only else text,
    )
    return option if func is None else option(func)


def sync_tolerance_option(func: Any = None, *, log_only: bool = False) -> Any:
    """Add --sync-tolerance-s (the largest camera-ToF stamp difference of a pair)."""
    text = "Largest camera-ToF stamp difference of a pair, > 0 s [default: half the ToF period]."
    option = click.option(
        "--sync-tolerance-s",
        type=click.FloatRange(0.0, min_open=True),
        help=f"Log only: {text[0].lower()}{text[1:]}" if log_only else text,
    )
    return option if func is None else option(func)


@contextlib.contextmanager
def lazy_progress(label: str, unit: str) -> Iterator[ProgressCallback]:
    """Yield a progress callback whose bar starts at the first report, so that a log refused
    before any work (a missing topic) gets its one-line error and no empty bar."""
    with contextlib.ExitStack() as stack:
        bar: ProgressCallback | None = None

        def progress(done: int, total: int | None) -> None:
            nonlocal bar
            if bar is None:
                bar = stack.enter_context(progress_bar(label, unit))
            bar(done, total)

        yield progress


def parse_valid_status(text: str) -> tuple[int, ...]:
    """Parse --valid-status "5,9" into (5, 9): at least one status, each 0-255."""
    from selftof.data.config import MAX_STATUS
    from selftof.errors import UsageError

    try:
        values = tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        values = ()
    if not values or not all(0 <= v <= MAX_STATUS for v in values):
        raise UsageError(
            f"--valid-status takes comma-separated statuses 0-{MAX_STATUS} (ST's: 5,9), "
            f"got {text!r}"
        )
    return values


def parse_floats(text: str, option: str, counts: tuple[int, ...]) -> tuple[float, ...]:
    """Parse comma-separated numbers, one of `counts` of them, or raise a UsageError."""
    from selftof.errors import UsageError

    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise UsageError(f"{option} takes comma-separated numbers, got {text!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise UsageError(f"{option} takes finite numbers, got {text!r}")
    if len(values) not in counts:
        need = " or ".join(map(str, counts))
        raise UsageError(f"{option} takes {need} numbers, got {text!r}")
    return values


def parse_intrinsics(text: str | None) -> tuple[float, float, float, float] | None:
    """Parse --intrinsics fx,fy,cx,cy (None when not given): they must describe a camera (the
    principal point is checked against the image once its size is known)."""
    from selftof.errors import UsageError
    from selftof.types import pinhole_problem

    if text is None:
        return None
    fx, fy, cx, cy = parse_floats(text, "--intrinsics", (4,))
    problem = pinhole_problem(fx, fy, cx, cy)
    if problem is not None:
        raise UsageError(f"--intrinsics {text}: {problem}")
    return (fx, fy, cx, cy)


def layout_config(
    layout: str,
    tof_fov: str | None,
    transpose_zones: bool,
    flip_zones_x: bool,
    flip_zones_y: bool,
    size: tuple[int, int] | None = None,
) -> LayoutConfig:
    """Build the zone layout the layout options describe; `size` is (width, height) if given."""
    from selftof.data.config import LayoutConfig
    from selftof.errors import UsageError

    fov = None
    if tof_fov is not None:
        values = parse_floats(tof_fov, "--tof-fov", (1, 2))
        fov = (values[0], values[-1])
    if layout in ("fov", "full"):
        kind, boxes = layout, None
    else:
        from selftof.data.layout import load_zone_boxes

        kind, boxes = "boxes", layout
        if not Path(layout).is_file():
            raise UsageError(f"--layout {layout}: not fov, full or a zone-box file")
        load_zone_boxes(layout)  # a malformed file is refused before any log is read
    extra: dict[str, int] = {}
    if size is not None:
        extra = {"width": size[0], "height": size[1]}
    return LayoutConfig(
        kind=kind,  # type: ignore[arg-type]
        boxes_path=boxes,
        tof_fov_deg=fov,
        transpose=transpose_zones,
        flip_x=flip_zones_x,
        flip_y=flip_zones_y,
        **extra,  # type: ignore[arg-type]
    )


def tof_config(valid_status: str, max_range: float) -> ToFConfig:
    """Build the ToF zone validity settings from --valid-status and --max-range."""
    from selftof.data.config import ToFConfig

    return ToFConfig(valid_status=parse_valid_status(valid_status), max_range_m=max_range)
