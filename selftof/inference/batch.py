"""Enhance many logs into one folder: in parallel processes on this machine, or on a Ray cluster.

`enhance_logs(logs, out_dir, cfg)` plans one output per log (`OUT_DIR/NAME.mcap`), skips the
logs whose output is there already from the same log and settings (a rerun does only what is
left), and runs `enhance_log` for the others: in `jobs` processes of this machine
(`concurrent.futures`), or with `ray_address` as Ray tasks on a cluster (Ray schedules them,
retries a task whose worker died, and reports a task's failure; the optional `ray` extra).

Each log is written atomically by `enhance_log` (built beside its destination, renamed when
complete), so a log that failed, was interrupted or whose worker was killed leaves no output,
and a finished one is never touched again; what a killed worker left in its hidden staging
folder is removed once that log's task has ended. A failing log is reported with its error and
the others go on. Paths are made absolute first: on a cluster every node must see the logs, the
model and the output folder at the same paths (a shared file system).

The outputs do not depend on the engine: the same logs and settings give the same bytes with
processes or with Ray (for a model, with the same `threads` per log: float sums in another
order can differ in the last bit).
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

from selftof.config import to_dict
from selftof.errors import SelftofError, UsageError
from selftof.inference.enhance import ENHANCE_PRODUCER, EnhanceConfig, enhance_log
from selftof.io.outputs import check_not_input, remove_partials
from selftof.io.source import check_distinct
from selftof.io.writer import mcap_metadata

__all__ = [
    "RAY_EXTRA",
    "BatchSummary",
    "LogJob",
    "LogResult",
    "enhance_logs",
    "plan_jobs",
]

RAY_EXTRA = "--ray needs selftof's ray extra: pip install 'selftof[ray]'"
Status = Literal["done", "skipped", "failed"]
MIB = 1 << 20
ResultCallback = Callable[["LogResult", int, int], None]
"""Told of every log as it ends: (its result, logs ended so far, logs in all)."""


@dataclass(frozen=True)
class LogJob:
    """One log and the file it is enhanced into."""

    log: Path
    output: Path


@dataclass(frozen=True)
class LogResult:
    """How one log ended."""

    log: Path
    output: Path
    status: Status
    message: str
    """done: the summary's first line; skipped: why; failed: the error, one line."""
    seconds: float = 0.0

    def to_text(self) -> str:
        """Return one line: the status, the log and what happened."""
        return f"{self.status}: {self.log} -> {self.output}: {self.message}"


@dataclass(frozen=True)
class BatchSummary:
    """What `enhance_logs` did."""

    results: tuple[LogResult, ...]
    engine: str
    """How the logs ran: "N processes" or "Ray at ADDRESS"."""
    seconds: float

    def count(self, status: Status) -> int:
        """Return how many logs ended with `status`."""
        return sum(r.status == status for r in self.results)

    @property
    def failed(self) -> tuple[LogResult, ...]:
        """Return the logs that failed."""
        return tuple(r for r in self.results if r.status == "failed")

    def to_text(self) -> str:
        """Return one line: how many logs were enhanced, skipped and failed, where and how long."""
        return (
            f"{len(self.results)} logs: {self.count('done')} enhanced, "
            f"{self.count('skipped')} already done, {self.count('failed')} failed "
            f"({self.engine}, {self.seconds:.1f} s)"
        )


def _output_name(log: Path) -> str:
    """Return the output file name of a log: its name with .mcap for its suffix (a ROS 2 bag
    folder's name plus .mcap)."""
    name = log.name if log.is_dir() else log.stem
    return f"{name}.mcap"


def plan_jobs(
    logs: Sequence[str | os.PathLike[str]], out_dir: str | os.PathLike[str]
) -> list[LogJob]:
    """Return one job per log, its output `out_dir/NAME.mcap` (absolute paths); refuse a log
    named twice, two logs that would share an output, and an output folder inside a log."""
    if not logs:
        raise UsageError("no log to enhance")
    check_distinct(logs)
    folder = Path(os.path.abspath(out_dir))
    jobs: list[LogJob] = []
    names: dict[str, Path] = {}
    for given in logs:
        log = Path(os.path.abspath(given))
        check_not_input(out_dir, (given,))
        name = _output_name(log)
        if name in names:
            raise UsageError(
                f"{names[name]} and {log} would both be enhanced into {folder / name}; give logs "
                "with different names, or enhance them into different folders"
            )
        names[name] = log
        jobs.append(LogJob(log, folder / name))
    return jobs


def _absolute(cfg: EnhanceConfig) -> EnhanceConfig:
    """Return the settings with the model and zone-box file as absolute paths (as workers on
    other nodes or in other folders must read them)."""
    from selftof.models.bundled import is_default_name

    model = cfg.model
    if model is not None and not is_default_name(model):
        model = os.path.abspath(model)
    layout = cfg.ingest.layout
    boxes = os.path.abspath(layout.boxes_path) if layout.boxes_path else layout.boxes_path
    ingest = replace(cfg.ingest, layout=replace(layout, boxes_path=boxes))
    return replace(cfg, model=model, ingest=ingest)


def _done_before(job: LogJob, cfg: EnhanceConfig) -> str | None:
    """Return why `job` needs no run (its output is there, enhanced from this log with these
    settings), or None."""
    if not job.output.is_file():
        return None
    record = mcap_metadata(job.output, ENHANCE_PRODUCER)
    if record is None or record.get("source") != str(job.log):
        return None
    if record.get("settings") != json.dumps(to_dict(cfg)):
        return None
    return (
        f"already enhanced from this log with these settings ({record.get('frames_enhanced')}"
        f" of {record.get('frames')} frames); --force redoes it"
    )


def enhance_one(job: LogJob, cfg: EnhanceConfig, force: bool, threads: int | None) -> LogResult:
    """Enhance one log (in whatever process runs it); return how it ended, never raise for a
    log's own failure. `threads`: torch CPU threads for this log (None: leave them)."""
    start = time.monotonic()
    if threads is not None:
        import torch

        torch.set_num_threads(threads)
    try:
        summary = enhance_log(job.log, job.output, cfg, force=force)
    except SelftofError as err:
        return LogResult(job.log, job.output, "failed", str(err), time.monotonic() - start)
    except Exception as err:  # one log's unexpected failure must not stop the others
        message = f"{type(err).__name__}: {err}".splitlines()[0]
        return LogResult(job.log, job.output, "failed", message, time.monotonic() - start)
    line = (
        f"{summary.enhanced} of {summary.camera_frames} camera frames enhanced with "
        f"{summary.method} ({summary.output_bytes / MIB:.1f} MiB, {summary.seconds:.1f} s)"
    )
    return LogResult(job.log, job.output, "done", line, time.monotonic() - start)


def enhance_logs(
    logs: Sequence[str | os.PathLike[str]],
    out_dir: str | os.PathLike[str],
    cfg: EnhanceConfig | None = None,
    *,
    jobs: int | None = None,
    ray_address: str | None = None,
    force: bool = False,
    report: ResultCallback | None = None,
) -> BatchSummary:
    """Enhance every log into `out_dir` (created if missing); see the module.

    `jobs`: processes on this machine (None: one per CPU core, at most one per log); each runs
    `cfg.threads` torch threads (None: the cores shared out). `ray_address`: run on Ray instead
    ("" for `ray.init()`'s default: RAY_ADDRESS, else a new local instance; "auto", "HOST:PORT"
    or "ray://HOST:PORT" for a cluster; a Ray already initialised in this process is used as
    it is); each task asks Ray for `cfg.threads` (default 1) CPUs. `force` redoes logs already
    done and replaces their outputs (only enhanced logs, as `enhance_log` does). `report` is
    told of each log as it ends.
    """
    start = time.monotonic()
    if ray_address is not None:
        _ray()  # a missing extra is said before anything is made
    cfg = _absolute(cfg or EnhanceConfig())
    planned = plan_jobs(logs, out_dir)
    folder = planned[0].output.parent
    if folder.exists() and not folder.is_dir():
        raise UsageError(f"--output-dir {out_dir} is a file, not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UsageError(f"cannot make --output-dir {out_dir}: {err.strerror or err}") from err
    results: list[LogResult] = []

    def ended(result: LogResult) -> None:
        remove_partials(result.output)
        results.append(result)
        if report is not None:
            report(result, len(results), len(planned))

    todo = []
    for job in planned:
        reason = None if force else _done_before(job, cfg)
        if reason is None:
            todo.append(job)
        else:
            ended(LogResult(job.log, job.output, "skipped", reason))
    if ray_address is not None:
        engine = _run_ray(todo, cfg, force, ray_address, ended)
    else:
        engine = _run_processes(todo, cfg, force, jobs, ended)
    order = {job.log: i for i, job in enumerate(planned)}
    results.sort(key=lambda r: order[r.log])
    return BatchSummary(tuple(results), engine, time.monotonic() - start)


def _run_processes(
    todo: list[LogJob],
    cfg: EnhanceConfig,
    force: bool,
    jobs: int | None,
    ended: Callable[[LogResult], None],
) -> str:
    """Run the jobs in a pool of fresh processes; return how they ran."""
    import concurrent.futures as cf
    import multiprocessing

    cores = os.cpu_count() or 1
    if jobs is not None and jobs < 1:
        raise UsageError(f"--jobs must be at least 1, got {jobs}")
    workers = max(1, min(jobs or cores, len(todo) or 1))
    threads = cfg.threads or max(1, cores // workers)
    engine = f"{workers} process{'es' if workers > 1 else ''} x {threads} threads"
    if not todo:
        return engine
    if workers == 1:  # nothing to run beside it: no process to start
        for job in todo:
            ended(enhance_one(job, cfg, force, cfg.threads))
        return engine
    # Fresh interpreters (not forks): torch's thread pools do not survive a fork.
    context = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(workers, mp_context=context) as pool:
        futures = {pool.submit(enhance_one, job, cfg, force, threads): job for job in todo}
        try:
            for future in cf.as_completed(futures):
                job = futures[future]
                try:
                    result = future.result()
                except Exception as err:  # the worker process died (killed, out of memory)
                    result = LogResult(job.log, job.output, "failed", f"worker process died: {err}")
                ended(result)
        except BaseException:
            pool.shutdown(wait=True, cancel_futures=True)
            for job in todo:
                remove_partials(job.output)
            raise
    return engine


def _ray() -> Any:
    """Import Ray, or say which extra brings it."""
    try:
        import ray
    except ImportError as err:
        raise UsageError(RAY_EXTRA) from err
    return ray


def _run_ray(
    todo: list[LogJob],
    cfg: EnhanceConfig,
    force: bool,
    address: str,
    ended: Callable[[LogResult], None],
) -> str:
    """Run the jobs as Ray tasks (connecting first unless Ray is up); return how they ran."""
    ray = _ray()
    started = not ray.is_initialized()
    if started:
        try:
            ray.init(address=address or None, include_dashboard=False, log_to_driver=False)
        except Exception as err:  # Ray's ConnectionError and friends: one line for the user
            raise UsageError(f"cannot start or reach Ray at {address or 'default'}: {err}") from err
    nodes = sum(1 for node in ray.nodes() if node.get("Alive"))
    engine = f"Ray, {nodes} node{'s' if nodes != 1 else ''} ({address or 'ray.init default'})"
    threads = cfg.threads or 1
    # Ray retries a task whose worker process died; a log's own error is a result, not a raise.
    task = ray.remote(num_cpus=threads, max_retries=3)(enhance_one)
    refs = {task.remote(job, cfg, force, threads): job for job in todo}
    pending = list(refs)
    try:
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                job = refs[ref]
                try:
                    result = ray.get(ref)
                except ray.exceptions.RayError as err:
                    first = str(err).strip().splitlines()[0] if str(err).strip() else ""
                    result = LogResult(
                        job.log, job.output, "failed", f"{type(err).__name__}: {first}"
                    )
                ended(result)
    except BaseException:
        for ref in pending:
            ray.cancel(ref)
        for ref in pending:
            with contextlib.suppress(Exception):  # cancelled or failed: either way it ends now
                ray.get(ref)
        for job in todo:
            remove_partials(job.output)
        raise
    finally:
        if started:
            ray.shutdown()
    return engine
