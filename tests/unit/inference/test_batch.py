"""`enhance_logs`: many logs into one folder, in processes or on Ray; failures reported, reruns
skip what is done, the engine does not change a byte, a killed worker costs nothing finished."""

from __future__ import annotations

import os
import shutil
import signal
import threading
import time
from pathlib import Path

import pytest
from unit.inference.enhancelogs import simulate
from unit.inference.enhancelogs import small_config as _small

from selftof.errors import UsageError
from selftof.inference.batch import LogResult, enhance_logs, plan_jobs

SIZE = 64
LOGS = 20


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Twenty small logs: two simulated sessions (4 frames each), each copied ten times."""
    folder = tmp_path_factory.mktemp("logs")
    source = tmp_path_factory.mktemp("sessions")
    sessions = [simulate(source / f"session-{seed}.mcap", frames=4, seed=seed) for seed in (1, 2)]
    made = []
    for i in range(LOGS):
        made.append(folder / f"log-{i:02d}.mcap")
        shutil.copyfile(sessions[i % 2], made[-1])
    return made


@pytest.fixture(scope="module")
def reference(logs: list[Path], tmp_path_factory: pytest.TempPathFactory) -> dict[str, bytes]:
    """Every log enhanced in this process, one after the other: name -> bytes."""
    out = tmp_path_factory.mktemp("reference")
    summary = enhance_logs(logs, out, _small(), jobs=1)
    assert summary.count("done") == LOGS, summary.to_text()
    return {p.name: p.read_bytes() for p in sorted(out.iterdir())}


def _partials(folder: Path) -> list[Path]:
    return list(folder.glob(".*.partial"))


def test_processes_report_a_failed_log_finish_the_rest_and_a_rerun_skips(
    logs: list[Path], reference: dict[str, bytes], tmp_path: Path
) -> None:
    bad = tmp_path / "broken.mcap"
    bad.write_bytes(b"not a log")
    out = tmp_path / "enhanced"
    seen: list[tuple[str, int, int]] = []

    def report(result: LogResult, done: int, total: int) -> None:
        seen.append((result.status, done, total))

    given = [*logs[:3], bad]
    summary = enhance_logs(given, out, _small(), jobs=2, report=report)
    assert [r.status for r in summary.results] == ["done", "done", "done", "failed"]
    assert "not an MCAP file" in summary.failed[0].message
    assert sorted(s for s, _, _ in seen) == ["done"] * 3 + ["failed"]
    assert [(d, t) for _, d, t in seen] == [(i, 4) for i in range(1, 5)]
    assert "2 processes" in summary.engine and "3 enhanced, 0 already done, 1 failed" in (
        summary.to_text()
    )
    for log in logs[:3]:
        assert (out / log.name).read_bytes() == reference[log.name]
    assert not (out / "broken.mcap").exists() and not _partials(out)

    stamps = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    again = enhance_logs(given, out, _small(), jobs=1)
    assert [r.status for r in again.results] == ["skipped", "skipped", "skipped", "failed"]
    assert "already enhanced from this log with these settings (4 of 4 frames)" in (
        again.results[0].message
    )
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == stamps

    other = enhance_logs(logs[:1], out, _small("nearest"), jobs=1)
    assert other.results[0].status == "failed" and "pass --force" in other.results[0].message
    forced = enhance_logs(logs[:1], out, _small("nearest"), jobs=1, force=True)
    assert forced.results[0].status == "done" and "with nearest" in forced.results[0].message


def test_plans_refuse_clashes(logs: list[Path], tmp_path: Path) -> None:
    twin = tmp_path / "other"
    twin.mkdir()
    shutil.copyfile(logs[0], twin / logs[0].name)
    with pytest.raises(UsageError, match="would both be enhanced into"):
        plan_jobs([logs[0], twin / logs[0].name], tmp_path / "out")
    with pytest.raises(UsageError, match="is given twice"):
        plan_jobs([logs[0], logs[0]], tmp_path / "out")
    jobs = plan_jobs([logs[0]], "rel-out")
    assert jobs[0].output == Path(os.path.abspath("rel-out")) / logs[0].name
    bag = tmp_path / "bag"
    bag.mkdir()
    with pytest.raises(UsageError, match="lies inside the input"):
        plan_jobs([bag], bag / "enhanced")


@pytest.fixture(scope="module")
def ray_instance() -> object:
    """A local Ray instance with two CPUs for this module's Ray tests."""
    ray = pytest.importorskip("ray")  # the ray extra, which the Makefile installs
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def test_ray_gives_the_same_bytes(
    ray_instance: object, logs: list[Path], reference: dict[str, bytes], tmp_path: Path
) -> None:
    out = tmp_path / "ray"
    summary = enhance_logs(logs, out, _small(), ray_address="")
    assert summary.count("done") == LOGS and summary.engine.startswith("Ray, 1 node")
    assert {p.name: p.read_bytes() for p in sorted(out.iterdir())} == reference


def _task_workers() -> list[int]:
    """Return the pids of Ray workers running an `enhance_one` task now."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                title = (entry / "cmdline").read_bytes()
            except OSError:
                continue
            if title.startswith(b"ray::enhance_one"):
                pids.append(int(entry.name))
    return pids


def test_a_killed_ray_worker_loses_no_finished_log_and_leaves_no_partial_file(
    ray_instance: object, tmp_path: Path
) -> None:
    # Longer logs, so that a worker is caught in the middle of one.
    (tmp_path / "src").mkdir()
    sessions = [
        simulate(tmp_path / "src" / f"{seed}.mcap", frames=20, seed=seed) for seed in (1, 2)
    ]
    logs = []
    for i in range(6):
        logs.append(tmp_path / f"long-{i}.mcap")
        shutil.copyfile(sessions[i % 2], logs[-1])
    cfg = _small("guided", output_size="native")
    want = tmp_path / "want"
    enhance_logs(logs, want, cfg, jobs=1)
    out = tmp_path / "ray"
    finished_at_kill: dict[str, int] = {}
    results: list[object] = []
    run = threading.Thread(
        target=lambda: results.append(enhance_logs(logs, out, cfg, ray_address="")),
        daemon=True,
    )
    run.start()
    killed = None
    deadline = time.monotonic() + 60
    while killed is None and run.is_alive() and time.monotonic() < deadline:
        workers = _task_workers()
        if workers and _partials(out):
            finished_at_kill = {p.name: p.stat().st_ino for p in out.glob("*.mcap")}
            os.kill(workers[0], signal.SIGKILL)
            killed = workers[0]
        time.sleep(0.02)
    run.join(120)
    assert killed is not None, "no worker was caught in a task"
    (summary,) = results
    assert summary.count("done") == len(logs), summary.to_text()  # type: ignore[attr-defined]
    assert not _partials(out)
    for name, inode in finished_at_kill.items():
        assert (out / name).stat().st_ino == inode  # finished before the kill: not redone
    for log in logs:
        assert (out / log.name).read_bytes() == (want / log.name).read_bytes()
