"""Options and parsers the log-reading commands share (inspect, ingest, enhance, evaluate, view).

One place for what the topic, layout, ToF and sync options mean, so every command reads a log the
way `selftof ingest` does: `log_options` adds them as one group (sqlite-utils' shared option
decorators) and hands the command one `LogOptions` (its `reading` argument), whose
`ingest_config` is the one builder of the `IngestConfig` they describe. `inspect` takes two of
the group's parts (`topic_options`, `valid_status_option`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click
from click.core import ParameterSource

from selftof.types import ProgressCallback
from selftof_cli.common import progress_bar

if TYPE_CHECKING:
    from selftof.data.config import IngestConfig, LayoutConfig, ToFConfig, TripletConfig
    from selftof.io.detect import TopicChoice

__all__ = [
    "LogOptions",
    "flip_average_option",
    "lazy_progress",
    "log_options",
    "option_given",
    "parse_floats",
    "parse_intrinsics",
    "parse_valid_status",
    "topic_options",
    "valid_status_option",
]

Decorator = Callable[[Any], Any]


def _help(text: str, log_only: bool) -> str:
    """Return an option's help, marked "Log only:" for a command that also reads datasets."""
    if not log_only:
        return text
    word = text.split()[0]
    keep = any(c.isupper() for c in word[1:])  # ToF, CameraInfo, ST keep their capitals
    return f"Log only: {text if keep else text[0].lower() + text[1:]}"


def option_given(name: str) -> bool:
    """Return whether the running command's option `name` (its parameter name) was given, not
    left at its default (`click.Context.get_parameter_source`)."""
    source = click.get_current_context().get_parameter_source(name)
    return source not in (None, ParameterSource.DEFAULT, ParameterSource.DEFAULT_MAP)


def _apply(func: Any, options: list[Decorator]) -> Any:
    """Apply click options so that they list in the order given."""
    for option in reversed(options):
        func = option(func)
    return func


def _topic_options(ground_truth: bool, pose: bool, log_only: bool) -> list[Decorator]:
    texts = [
        ("--camera-topic", "Camera image topic, when several fit."),
        ("--camera-info-topic", "Camera intrinsics topic (CameraInfo)."),
        ("--tof-topic", "ToF topic (zones message or 8x8 / 4x4 image)."),
        ("--tof-info-topic", "CameraInfo of a ToF image topic (its FoV)."),
    ]
    if ground_truth:
        texts.append(("--gt-topic", "Ground-truth depth topic; 'none' to leave it out."))
    if pose:
        texts.append(
            (
                "--pose-topic",
                "Ground-truth camera pose topic (PoseStamped); 'none' to leave it out.",
            )
        )
    return [click.option(name, help=_help(text, log_only)) for name, text in texts]


def topic_options(func: Any) -> Any:
    """Add the --*-topic options that name a log's camera, camera info, ToF and ground truth."""
    return _apply(func, _topic_options(ground_truth=True, pose=False, log_only=False))


def _valid_status_option(log_only: bool) -> Decorator:
    return click.option(
        "--valid-status",
        default="5,9",
        show_default=True,
        help=_help(
            "ST target statuses that count as a valid zone (comma separated, 0-255).", log_only
        ),
    )


def valid_status_option(func: Any) -> Any:
    """Add --valid-status (the ST target statuses counted as valid)."""
    return _valid_status_option(log_only=False)(func)


def flip_average_option(func: Any) -> Any:
    """Add --flip-average/--no-flip-average (None when not given: the model decides)."""
    return click.option(
        "--flip-average/--no-flip-average",
        default=None,
        help="Average each frame's depth with its mirror image's (twice the network's "
        "compute) [default: as the model's config says; the bundled model does].",
    )(func)


def _log_options(ground_truth: bool, pose: bool, sync: bool, log_only: bool) -> list[Decorator]:
    """Return the group's click options, in the order `--help` lists them."""
    options = _topic_options(ground_truth, pose, log_only)
    options += [
        click.option(
            "--intrinsics",
            help=_help("fx,fy,cx,cy of the camera, for logs without a camera info.", log_only),
        ),
        click.option(
            "--layout",
            default="fov",
            show_default=True,
            help=_help("Zone layout: fov, full, or a JSON file of per-zone pixel boxes.", log_only),
        ),
        click.option(
            "--tof-fov",
            help=_help("ToF field of view in degrees: H or H,V (fov layout).", log_only),
        ),
        click.option(
            "--transpose-zones", is_flag=True, help=_help("Transpose the zone grid.", log_only)
        ),
        click.option(
            "--flip-zones-x",
            is_flag=True,
            help=_help("Mirror the zone columns (after transpose).", log_only),
        ),
        click.option(
            "--flip-zones-y",
            is_flag=True,
            help=_help("Mirror the zone rows (after transpose).", log_only),
        ),
        _valid_status_option(log_only),
        click.option(
            "--max-range",
            type=click.FloatRange(0.0, min_open=True),
            default=4.0,
            show_default=True,
            help=_help("Farther zones are invalid (m, > 0).", log_only),
        ),
    ]
    if sync:
        options.append(
            click.option(
                "--sync-tolerance-s",
                type=click.FloatRange(0.0, min_open=True),
                help=_help(
                    "Largest camera-ToF stamp difference of a pair, > 0 s [default: half the ToF "
                    "period].",
                    log_only,
                ),
            )
        )
    return options


@dataclass(frozen=True)
class LogOptions:
    """What a command's log-reading options (`log_options`) say, as given on the command line."""

    camera_topic: str | None
    camera_info_topic: str | None
    tof_topic: str | None
    tof_info_topic: str | None
    gt_topic: str | None
    """None: detected; "none" (also for a command that reads no ground truth): left out."""
    pose_topic: str | None
    intrinsics: str | None
    layout: str
    tof_fov: str | None
    transpose_zones: bool
    flip_zones_x: bool
    flip_zones_y: bool
    valid_status: str
    max_range: float
    sync_tolerance_s: float | None
    given: tuple[str, ...]
    """The options given on the command line (not left at their defaults), as `--name`s."""

    def topics(self) -> TopicChoice:
        """Return the topics named for each role."""
        from selftof.io.detect import TopicChoice

        return TopicChoice(
            self.camera_topic,
            self.camera_info_topic,
            self.tof_topic,
            self.tof_info_topic,
            self.gt_topic,
            self.pose_topic,
        )

    def camera_intrinsics(self) -> tuple[float, float, float, float] | None:
        """Return --intrinsics parsed (None when not given)."""
        return parse_intrinsics(self.intrinsics)

    def layout_config(self, size: tuple[int, int] | None = None) -> LayoutConfig:
        """Return the zone layout the layout options describe; `size` is (width, height) if
        given, else the layout's default model input."""
        return _layout_config(
            self.layout,
            self.tof_fov,
            self.transpose_zones,
            self.flip_zones_x,
            self.flip_zones_y,
            size,
        )

    def tof_config(self) -> ToFConfig:
        """Return the ToF zone validity settings from --valid-status and --max-range."""
        from selftof.data.config import ToFConfig

        return ToFConfig(
            valid_status=parse_valid_status(self.valid_status), max_range_m=self.max_range
        )

    def ingest_config(
        self, size: tuple[int, int] | None = None, triplets: TripletConfig | None = None
    ) -> IngestConfig:
        """Return the IngestConfig of these options: reading a log as `selftof ingest` does, at
        model input `size` (width, height; None: the default), with `triplets` (None: the
        default)."""
        from selftof.data.config import IngestConfig, SyncConfig, TripletConfig

        return IngestConfig(
            topics=self.topics(),
            intrinsics=self.camera_intrinsics(),
            layout=self.layout_config(size),
            tof=self.tof_config(),
            sync=SyncConfig(tolerance_s=self.sync_tolerance_s),
            triplets=triplets or TripletConfig(),
        )


_LOG_FIELDS = tuple(f.name for f in dataclasses.fields(LogOptions) if f.name != "given")


def log_options(
    *, ground_truth: bool = True, pose: bool = False, sync: bool = True, log_only: bool = False
) -> Decorator:
    """Add the log-reading options as one group; pass the command `reading: LogOptions` instead.

    The group is the topics (--gt-topic with `ground_truth`, --pose-topic with `pose`),
    --intrinsics, the zone layout, --valid-status, --max-range and, with `sync`,
    --sync-tolerance-s. `log_only` marks each "Log only:" (a command that also reads datasets).
    A command without `ground_truth` reads none (gt "none"); options it does not offer are None.
    """

    def decorate(func: Any) -> Any:
        @functools.wraps(func)
        def command(*args: Any, **kwargs: Any) -> Any:
            values = {name: kwargs.pop(name, None) for name in _LOG_FIELDS}
            if not ground_truth:
                from selftof.io.detect import NONE

                values["gt_topic"] = NONE
            given = sorted("--" + n.replace("_", "-") for n in _LOG_FIELDS if option_given(n))
            return func(*args, reading=LogOptions(**values, given=tuple(given)), **kwargs)

        return _apply(command, _log_options(ground_truth, pose, sync, log_only))

    return decorate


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


def _layout_config(
    layout: str,
    tof_fov: str | None,
    transpose_zones: bool,
    flip_zones_x: bool,
    flip_zones_y: bool,
    size: tuple[int, int] | None,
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
