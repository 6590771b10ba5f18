"""Every command misused as a careless user would (issue #24): outputs onto inputs, --force onto
folders the command did not make, unwritable places, nonsense numbers, files of the wrong kind.

Each case must end in exactly one `error: ...` line, the documented exit code (2 usage, 1
failure) with and without -v, no traceback without -v, no input changed and nothing left behind.
A property-based round (hypothesis) then throws random option values at ingest, simulate and view.
"""

from __future__ import annotations

import hashlib
import os
import shlex
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner, Result
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from unit.inference.enhancelogs import simulate, tiny_checkpoint
from unit.io import logmaker as lm

from selftof.io.msgdefs import typestore
from selftof.io.writer import LogWriter, compressed_image_msg, header_msg
from selftof_cli.main import cli

SIM = "--frames 6 --width 160 --height 120 --workers 1"
TRAIN = "--preset cpu --size 64 --batch-size 2 --workers 0 --max-steps 1"
CPU_ONLY = not __import__("torch").cuda.is_available()


@dataclass(frozen=True)
class Inputs:
    """The files the cases read: none of them may change."""

    root: Path
    log: Path
    """A simulated 160x120 session with ground truth and poses."""
    ds: Path
    """A dataset (`tiny_dataset`)."""
    ckpt: Path
    """A training run's model file."""
    nv12: Path
    """A log whose camera sends an encoding selftof does not read."""
    empty_jpeg: Path
    """A log whose CompressedImage messages are empty."""


def _odd_log(path: Path, camera: str) -> Path:
    """Write a small log whose camera messages are `camera`: "nv12" or "empty-jpeg"."""
    spec = lm.LogSpec(frames=8, camera="jpeg" if camera == "empty-jpeg" else "rgb8")
    types = typestore().types
    with LogWriter(path, "mcap") as writer:
        for log_time, topic, msg in lm.messages(spec):
            if topic == lm.TOPICS["compressed"]:
                msg = compressed_image_msg(msg.header.stamp.sec * 10**9, "cam", b"", "jpeg")
            elif topic == lm.TOPICS["camera"]:
                msg = types["sensor_msgs/msg/Image"](
                    header=header_msg(log_time, "cam"),
                    height=spec.height,
                    width=spec.width,
                    encoding="nv12",
                    is_bigendian=0,
                    step=spec.width,
                    data=np.zeros(spec.width * spec.height * 3 // 2, np.uint8),
                )
            writer.write(topic, msg, log_time)
    return path


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory, tiny_dataset: Path) -> Inputs:
    root = tmp_path_factory.mktemp("misuse-inputs")
    (root / "afile").write_text("a text file, not a log or a checkpoint\n")
    (root / "bad_layout.json").write_text('{"rows": 8}')
    (root / "fake.mat").write_text("MATLAB 5.0 MAT-file, not HDF5\n")
    return Inputs(
        root=root,
        log=simulate(root / "run.mcap", frames=20),
        ds=tiny_dataset,
        ckpt=tiny_checkpoint(root / "runs" / "a" / "model.pt"),
        nv12=_odd_log(root / "nv12.mcap", "nv12"),
        empty_jpeg=_odd_log(root / "empty.mcap", "empty-jpeg"),
    )


@pytest.fixture
def ws(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    """A working folder holding a user's files, the current directory of every case."""
    (tmp_path / "folder").mkdir()
    (tmp_path / "folder" / "a.bin").write_bytes(b"\x00\x01")
    (tmp_path / "folder" / "b.txt").write_text("b")
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "notes.txt").write_text("keep me")
    (tmp_path / "emptydir").mkdir()
    (tmp_path / "afile").write_text("mine")
    for name in ("foreign.mcap", "foreign.rrd", "foreign.pt", "foreign.bag"):
        (tmp_path / name).write_bytes(b"a user's file")
    (tmp_path / "manifest.json").write_text('{"mine": true}\n')
    monkeypatch.chdir(tmp_path)
    # The CLI group sets OMP_WAIT_POLICY for its process; keep it from outliving each test.
    monkeypatch.setenv("OMP_WAIT_POLICY", os.environ.get("OMP_WAIT_POLICY", "PASSIVE"))
    yield tmp_path


_DIGESTS: dict[tuple[str, int, int, int], str] = {}
"""sha256 by (path, inode, size, mtime): a file is hashed again whenever any of them changes."""


def _digest(path: Path) -> str:
    st_ = path.stat()
    key = (str(path), st_.st_ino, st_.st_size, st_.st_mtime_ns)
    if key not in _DIGESTS:
        _DIGESTS[key] = hashlib.sha256(path.read_bytes()).hexdigest()
    return _DIGESTS[key]


def _snapshot(*roots: Path) -> dict[str, str]:
    """Return every path under `roots` (hidden ones too) with the sha256 of files."""
    out = {}
    for root in roots:
        for path in sorted(root.rglob("*")):
            out[str(path)] = "dir" if path.is_dir() else _digest(path)
    return out


# (command line, exit code, words the one error line holds). {log}, {ds}, {ckpt}, {nv12},
# {empty}, {in} (the inputs folder) are filled in; the current directory is the working folder.
CASES: list[tuple[str, int, str]] = [
    # simulate
    (f"simulate -o folder --force {SIM}", 2, "is a folder; name the .mcap file"),
    (f"simulate -o folder --force --format sqlite3 {SIM}", 2, "other content (a.bin, b.txt)"),
    (f"simulate -o foreign.mcap --force {SIM}", 2, "is not an MCAP log"),
    (f"simulate -o foreign.bag --force --format ros1 {SIM}", 2, "is not a ROS 1 bag"),
    (f"simulate -o x.mcap --format ros1 {SIM}", 2, "name it x.bag"),
    (f"simulate -o x.mcap --format sqlite3 {SIM}", 2, "is written as a folder"),
    (f"simulate -o . --force {SIM}", 2, "folder's own name"),
    (f"simulate -o /proc/x.mcap {SIM}", 1, "cannot write in /proc"),
    (f"simulate -o nodir/x.mcap {SIM}", 2, "folder nodir does not exist"),
    (f"simulate -o afile/x.mcap {SIM}", 2, "afile is a file, not a folder"),
    ("simulate -o s.mcap --frames 0", 2, "--frames"),
    ("simulate -o s.mcap --seed -1", 2, "--seed"),
    ("simulate -o s.mcap --width 4", 2, "--width"),
    ("simulate -o s.mcap --fx -5", 2, "--fx"),
    ("simulate -o s.mcap --width 100000 --height 100000 --frames 1", 2, "GB of memory"),
    ("simulate -o s.mcap --set frames=0", 2, "frames must be at least 1"),
    # inspect
    ("inspect /proc/self/mem", 1, "cannot read /proc/self/mem"),
    ("inspect /dev/null", 1, "not a regular file"),
    ("inspect {in}/afile", 1, "is not an MCAP file"),
    ("inspect {log} --tof-topic /camera/color/image_raw", 2, "rgb8 160x120 images are not ToF"),
    ("inspect {log} --tof-topic /ground_truth/depth", 2, "32fc1 160x120 images are not ToF"),
    ("inspect {log} --camera-topic /ground_truth/depth", 2, "are not camera images"),
    ("inspect {log} --valid-status ''", 2, "--valid-status takes"),
    ("inspect {log} --valid-status -1,300", 2, "--valid-status takes"),
    # ingest
    ("ingest {log} -o {log} --force", 2, "is the input"),
    ("ingest {log} {in}/./run.mcap -o d", 2, "is given twice"),
    ("ingest folder/a.bin -o folder --force", 2, "holds the input"),
    ("ingest {log} -o notes --force", 2, "other content (notes.txt)"),
    ("ingest {log} -o afile --force", 2, "afile is a file"),
    ("ingest {log} -o d.mcap", 2, "is written as a folder"),
    ("ingest {log} -o /proc/x", 1, "cannot write in /proc"),
    ("ingest {log} -o d --intrinsics 0,0,0,0", 2, "focal lengths must be positive"),
    ("ingest {log} -o d --intrinsics nan,1,1,1", 2, "finite numbers"),
    ("ingest {log} -o d --intrinsics inf,1,1,1", 2, "finite numbers"),
    ("ingest {log} -o d --intrinsics -100,100,80,60", 2, "focal lengths must be positive"),
    ("ingest {log} -o d --intrinsics 100,100,5000,60", 2, "principal point (5000, 60) lies"),
    ("ingest {log} -o d --max-range -1", 2, "--max-range"),
    ("ingest {log} -o d --sync-tolerance-s -1", 2, "--sync-tolerance-s"),
    ("ingest {log} -o d --min-motion 5", 2, "--min-motion"),
    ("ingest {log} -o d --valid-status ''", 2, "--valid-status takes"),
    ("ingest {log} -o d --valid-status -1,300", 2, "--valid-status takes"),
    ("ingest {log} -o d --size 100000", 2, "GB of memory"),
    ("ingest {log} -o d --size 64x", 2, "--size takes N or WxH"),
    ("ingest {log} -o d --size 0", 2, "--size"),
    ("ingest {log} -o d --stride 0", 2, "--stride"),
    ("ingest {log} -o d --val-fraction 1", 2, "--val-fraction"),
    ("ingest {log} -o d --offset-s 1e308", 2, "--offset-s in (0, 3600] s"),
    ("ingest {log} -o d --sync-tolerance-s 1e308", 2, "--sync-tolerance-s must be in"),
    ("ingest {log} -o d --layout {in}/bad_layout.json", 1, "this one has no cols, boxes"),
    ("ingest {log} -o d --layout nonsense", 2, "not fov, full or a zone-box file"),
    ("ingest {log} -o d --tof-topic /camera/color/image_raw", 2, "are not ToF zones"),
    ("ingest {nv12} -o d", 1, "nv12 160x120 (unsupported encoding)"),
    ("ingest {empty} -o d", 1, "no readable camera frame"),
    ("ingest {in}/fake.mat -o d", 2, "pass --layout full"),
    ("ingest {in}/fake.mat -o d --layout full", 1, "not a readable MATLAB v7.3 (HDF5) file"),
    ("ingest {log} -o d --test-split", 2, "for published data sets"),
    ("ingest {log} -o d --zone-range 0", 2, "--zone-range must be in"),
    # enhance
    ("enhance {log} -o {log} --force", 2, "is the input"),
    ("enhance {log} -o emptydir --force", 2, "is a folder; name the .mcap file"),
    ("enhance {log} -o foreign.mcap --force --method nearest", 2, "is not an MCAP log"),
    ("enhance {log} -o o.bag --method nearest", 2, "name it o.mcap"),
    ("enhance {log} -o /proc/x.mcap --method nearest", 1, "cannot write in /proc"),
    ("enhance {log} -o o.mcap --model {in}/afile", 1, "not a readable selftof checkpoint"),
    ("enhance {log} -o o.mcap --model nowhere", 2, "does not exist"),
    ("enhance {log} -o {in}/runs/a/o.mcap --model {in}/runs/a", 2, "lies inside the input"),
    ("enhance {log} -o o.mcap --method nearest --output-size 100000x100000", 2, "GB of memory"),
    ("enhance {log} -o o.mcap --method nearest --output-size 0x5", 2, "--output-size takes"),
    ("enhance {log} -o o.mcap --method nearest --intrinsics 0,0,0,0", 2, "focal lengths"),
    ("enhance {log} -o o.mcap --method nearest --intrinsics nan,1,1,1", 2, "finite numbers"),
    ("enhance {log} -o o.mcap --method nearest --intrinsics 9,9,-900,1", 2, "principal point"),
    ("enhance {log} -o o.mcap --method nearest --device banana", 2, "unknown device"),
    ("enhance {log} -o o.mcap --method nearest --batch-size 0", 2, "--batch-size"),
    ("enhance {log} -o o.mcap --method nearest --threads 0", 2, "--threads"),
    ("enhance {log} -o o.mcap --method nearest --max-range 0", 2, "--max-range"),
    ("enhance {empty} -o o.mcap --method nearest", 1, "no readable camera frame"),
    ("enhance {nv12} -o o.mcap --method nearest", 1, "unsupported encoding"),
    # evaluate
    ("evaluate {ds} -o {ds} --force", 2, "is the input"),
    ("evaluate {ds} -o {ds}/ev", 2, "lies inside the input"),
    ("evaluate {ds} -o notes --force", 2, "other content (notes.txt)"),
    ("evaluate {ds} -o /proc/x", 1, "cannot write in /proc"),
    ("evaluate {ds} -o ev --model {in}/afile", 1, "not a readable selftof checkpoint"),
    ("evaluate {ds} -o ev --max-frames 3 --min-depth 9 --max-depth 10", 1, "nothing to score"),
    ("evaluate {ds} -o ev --drop-rate 1.5", 2, "drop rates must be in [0, 1)"),
    ("evaluate {ds} -o ev --max-frames 0", 2, "--max-frames"),
    ("evaluate {ds} -o ev --seed -1", 2, "--seed"),
    ("evaluate {ds} -o ev --protocol paper", 1, "--protocol paper needs a dataset ingested"),
    ("evaluate {ds} -o ev --protocol paper --min-depth 1", 2, "--protocol paper fixes"),
    ("evaluate {log} -o ev --protocol paper", 2, "run.mcap is a log"),
    ("evaluate {log} -o ev --intrinsics 0,0,0,0", 2, "focal lengths"),
    ("evaluate {log} -o ev --size 100000", 2, "GB of memory"),
    # view
    ("view {log} --save {log} --force", 2, "is the input"),
    ("view {log} --save foreign.rrd --force", 2, "is not a Rerun recording"),
    ("view {log} --save /proc/v.rrd", 1, "cannot write in /proc"),
    ("view {log} --save v.mcap", 2, "name it v.rrd"),
    ("view {log} --serve --grpc-port 99999", 2, "--grpc-port"),
    ("view {log} --save v.rrd --grpc-port 9000", 2, "only apply to --serve"),
    ("view {log} --save v.rrd --start 100", 1, "no camera frame from 100 s"),
    ("view {log} --save v.rrd --start -1", 2, "--start"),
    ("view {log} --save v.rrd --start 1e308", 2, "--start must be from 0 to"),
    ("view {empty} --save v.rrd", 1, "none of its 8 camera frames could be decoded"),
    ("view {log} --save v.rrd --stride 0", 2, "--stride"),
    ("view {log} --save v.rrd --depth-range 4,0", 2, "depth_range_m"),
    ("view {log} --save v.rrd --intrinsics nan,1,1,1", 2, "finite numbers"),
    ("view {log} --save v.rrd --jpeg-quality 0", 2, "--jpeg-quality"),
    ("view {log} --save v.rrd --image-format gif", 2, "--image-format"),
    ("view {log} --save v.rrd --depth-format exr", 2, "--depth-format"),
    # train
    (f"train {{ds}} -o {{ds}} {TRAIN}", 2, "is the input"),
    (f"train {{ds}} -o {{ds}}/run {TRAIN}", 2, "lies inside the input"),
    (f"train {{ds}} -o notes --force {TRAIN}", 2, "other content (notes.txt)"),
    (f"train {{ds}} -o afile {TRAIN}", 2, "afile is a file"),
    (f"train {{ds}} -o afile/run {TRAIN}", 2, "afile is a file, not a folder"),
    (f"train {{ds}} -o /proc/run {TRAIN}", 1, "cannot write in /proc"),
    (f"train {{ds}} -o r {TRAIN} --device banana", 2, "unknown device 'banana'"),
    (f"train {{ds}} -o r {TRAIN} --workers -1", 2, "--workers"),
    (f"train {{ds}} -o r {TRAIN} --set num_workers=-1", 2, "num_workers must not be negative"),
    (f"train {{ds}} -o r {TRAIN} --set keep_photometric_gain=1.5", 2, "keep_photometric_gain"),
    (f"train {{ds}} -o r {TRAIN} --set keep_photometric_gain=nan", 2, "keep_photometric_gain"),
    (f"train {{ds}} -o r {TRAIN} --set keep_photometric_sigmas=-1", 2, "keep_photometric_sigmas"),
    (f"train {{ds}} -o r {TRAIN} --set keep_photometric_sigmas=inf", 2, "keep_photometric_sigmas"),
    (f"train {{ds}} -o r {TRAIN} --set keep_photometric_sigmas=nan", 2, "keep_photometric_sigmas"),
    (f"train {{ds}} -o r {TRAIN} --set keep_photometric=median", 2, "not one of 'masked', 'loss'"),
    (f"train {{ds}} -o r {TRAIN} --set keep_requires_holdout=maybe", 2, "keep_requires_holdout"),
    (f"train {{ds}} -o r {TRAIN} --set pose_init=imagenet", 2, "not one of 'depth', 'fresh'"),
    (f"train {{ds}} -o r {TRAIN} --set align_from_posenet=perhaps", 2, "align_from_posenet"),
    (f"train {{ds}} -o r {TRAIN} --set align_max_triplets=-5", 2, "align_max_triplets"),
    (f"train {{ds}} -o r {TRAIN} --set keep_blend=1", 2, "keep_blend"),
    (f"train {{ds}} -o r {TRAIN} --set keep_blend=half", 2, "keep_blend"),
    (f"train {{ds}} -o r {TRAIN} --set align_pinned=all", 2, "align_pinned"),
    (f"train {{ds}} -o r {TRAIN} --max-steps 0", 2, "--max-steps"),
    (f"train {{ds}} -o r {TRAIN} --size 64x", 2, "--size takes N or WxH"),
    (f"train {{ds}} -o r {TRAIN} --size 65", 2, "multiples of 32"),
    (f"train {{ds}} -o r {TRAIN} --epochs 0", 2, "--epochs"),
    (f"train {{ds}} -o r {TRAIN} --init {{in}}/afile", 1, "not a readable selftof checkpoint"),
    # export
    ("export {in}/afile -o x.pt", 1, "not a readable selftof checkpoint"),
    ("export {ckpt} -o {ckpt} --force", 2, "is the input"),
    ("export {ckpt} -o foreign.pt --force", 2, "is not a selftof checkpoint"),
    ("export {ckpt} -o slim.pt --manifest", 2, "manifest.json is not a default-model manifest"),
    ("export {ckpt} -o /proc/x.pt", 1, "cannot write in /proc"),
    ("export {ckpt} -o x.mcap", 2, "name it x.pt"),
    ("export {ckpt} -o emptydir", 2, "is a folder; name the .pt file"),
    ("export none.pt -o x.pt", 2, "does not exist"),
    ("export {ckpt} -o x.pt --description x", 2, "--description is for --manifest"),
]
if CPU_ONLY:
    CASES += [
        (f"train {{ds}} -o r {TRAIN} --device cuda", 2, "no CUDA GPU"),
        ("enhance {log} -o o.mcap --model {ckpt} --device cuda", 2, "no CUDA GPU"),
    ]


def _args(line: str, inputs: Inputs) -> list[str]:
    return [
        a.format(
            log=inputs.log,
            ds=inputs.ds,
            ckpt=inputs.ckpt,
            nv12=inputs.nv12,
            empty=inputs.empty_jpeg,
            **{"in": inputs.root},
        )
        for a in shlex.split(line)
    ]


def _error_lines(result: Result) -> list[str]:
    return [line for line in result.output.splitlines() if line.startswith("error:")]


@pytest.mark.parametrize(("line", "code", "words"), CASES, ids=[c[0] for c in CASES])
def test_misuse_is_one_line_and_changes_nothing(
    inputs: Inputs, ws: Path, line: str, code: int, words: str
) -> None:
    args = _args(line, inputs)
    before = _snapshot(inputs.root, inputs.ds, ws)
    result = CliRunner().invoke(cli, args)
    assert "Traceback" not in result.output, result.output
    assert isinstance(result.exception, SystemExit | None), repr(result.exception)
    errors = _error_lines(result)
    assert len(errors) == 1, result.output
    assert words in errors[0], errors[0]
    assert result.exit_code == code, result.output
    assert _snapshot(inputs.root, inputs.ds, ws) == before  # no input changed, nothing left
    # --verbose shows the traceback too, never another exit code.
    verbose = CliRunner().invoke(cli, ["-v", *args])
    assert verbose.exit_code == code, verbose.output
    assert len(_error_lines(verbose)) == 1, verbose.output
    assert _snapshot(inputs.root, inputs.ds, ws) == before


def test_force_replaces_what_the_command_made(inputs: Inputs, ws: Path) -> None:
    """The other side of the rule: --force does replace the command's own output."""
    runner = CliRunner()
    sim = ["simulate", "-o", "s.mcap", *SIM.split()]
    assert runner.invoke(cli, sim).exit_code == 0
    again = runner.invoke(cli, sim)
    assert again.exit_code == 2 and "already exists; pass --force" in again.output
    assert runner.invoke(cli, [*sim, "--seed", "1", "--force"]).exit_code == 0
    # enhance must not replace a simulated log (simulate's own), nor simulate an enhanced one.
    enhanced = runner.invoke(cli, ["enhance", "s.mcap", "-o", "e.mcap", "--method", "nearest"])
    assert enhanced.exit_code == 0, enhanced.output
    nearest = ["--method", "nearest", "--force"]
    over = runner.invoke(cli, ["enhance", str(inputs.log), "-o", "s.mcap", *nearest])
    assert over.exit_code == 2 and "written by selftof.sim" in over.output
    over = runner.invoke(cli, [*sim, "-o", "e.mcap", "--force"])
    assert over.exit_code == 2 and "written by selftof.enhance" in over.output
    # An interrupted-looking partial never appears: only what was asked for is there.
    assert sorted(p.name for p in ws.iterdir() if p.name.startswith(".")) == []


def test_a_failed_training_start_leaves_no_run_and_keeps_the_old_one(
    inputs: Inputs, ws: Path
) -> None:
    runner = CliRunner()
    # Fewer triplets than one batch: training fails at its start, after the checks.
    big_batch = ["--preset", "cpu", "--size", "64", "--batch-size", "4096", "--workers", "0"]
    failed = runner.invoke(cli, ["train", str(inputs.ds), "-o", "runs/new", *big_batch])
    assert failed.exit_code == 1 and len(_error_lines(failed)) == 1, failed.output
    assert not (ws / "runs").exists()
    old = ws / "old"
    old.mkdir()
    (old / "config.json").write_text('{"model": {}}')
    (old / "model.pt").write_bytes(b"weights")
    before = _snapshot(ws)
    again = runner.invoke(cli, ["train", str(inputs.ds), "-o", "old", "--force", *big_batch])
    assert again.exit_code == 1, again.output
    assert _snapshot(ws) == before  # the old run is back as it was


@pytest.mark.parametrize("umask", [0o022, 0o077])
def test_outputs_get_the_users_umask(inputs: Inputs, ws: Path, umask: int) -> None:
    old = os.umask(umask)
    try:
        runner = CliRunner()
        made = [
            runner.invoke(cli, ["simulate", "-o", "s.mcap", *SIM.split()]),
            runner.invoke(cli, ["simulate", "-o", "bagdir", "--format", "sqlite3", *SIM.split()]),
            runner.invoke(cli, ["export", str(inputs.ckpt), "-o", "slim.pt"]),
            runner.invoke(cli, ["ingest", "s.mcap", "-o", "d", "--size", "64"]),
        ]
        assert all(r.exit_code == 0 for r in made), [r.output for r in made]
        for path in (ws / "s.mcap", ws / "slim.pt", ws / "d" / "manifest.json"):
            assert path.stat().st_mode & 0o777 == 0o666 & ~umask, path
        for path in (ws / "bagdir", ws / "d"):
            assert path.stat().st_mode & 0o777 == 0o777 & ~umask, path
    finally:
        os.umask(old)


# -- the property-based round ----------------------------------------------------------------

_NUMBER_TEXT = st.one_of(
    st.integers(-(10**6), 10**6).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.text(alphabet="0123456789x,.-+naif ", max_size=12),
)
_INGEST_OPTIONS = (
    "--max-range",
    "--sync-tolerance-s",
    "--min-motion",
    "--valid-status",
    "--size",
    "--intrinsics",
    "--stride",
    "--offset-s",
    "--val-fraction",
    "--tof-fov",
)
_PROPERTY = settings(
    max_examples=20,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


def _check_outcome(result: Result, made: Path) -> None:
    """Assert the outcome of a random command: success, or one error line and nothing made."""
    assert "Traceback" not in result.output, result.output
    assert isinstance(result.exception, SystemExit | None), repr(result.exception)
    assert result.exit_code in (0, 1, 2), result.output
    if result.exit_code != 0:
        assert len(_error_lines(result)) == 1, result.output
        assert not made.exists()
    if made.exists():
        shutil.rmtree(made) if made.is_dir() else made.unlink()


@_PROPERTY
@given(options=st.lists(st.tuples(st.sampled_from(_INGEST_OPTIONS), _NUMBER_TEXT), max_size=3))
def test_random_ingest_options(inputs: Inputs, ws: Path, options: list[tuple[str, str]]) -> None:
    before = _snapshot(inputs.root, inputs.ds)
    args = ["ingest", str(inputs.log), "-o", "d", "--size", "64"]
    result = CliRunner().invoke(cli, [*args, *(x for pair in options for x in pair)])
    _check_outcome(result, ws / "d")
    assert _snapshot(inputs.root, inputs.ds) == before


@_PROPERTY
@given(
    frames=st.integers(-2, 3),
    width=st.integers(-8, 48),
    height=st.integers(-8, 40),
    fx=_NUMBER_TEXT,
    seed=st.integers(-3, 3),
    drop=_NUMBER_TEXT,
)
def test_random_simulate_options(
    ws: Path, frames: int, width: int, height: int, fx: str, seed: int, drop: str
) -> None:
    args = ["simulate", "-o", "s.mcap", "--workers", "1", "--frames", str(frames)]
    args += ["--width", str(width), "--height", str(height), "--seed", str(seed)]
    result = CliRunner().invoke(cli, [*args, "--fx", fx, "--drop-rate", drop])
    _check_outcome(result, ws / "s.mcap")


@_PROPERTY
@given(
    start=_NUMBER_TEXT,
    end=_NUMBER_TEXT,
    stride=_NUMBER_TEXT,
    depth_range=_NUMBER_TEXT,
    port=st.one_of(st.integers(-10, 0), st.integers(65_536, 70_000)),
)
def test_random_view_options(
    inputs: Inputs, ws: Path, start: str, end: str, stride: str, depth_range: str, port: int
) -> None:
    before = _snapshot(inputs.root)
    args = ["view", str(inputs.log), "--save", "v.rrd", "--start", start, "--end", end]
    args += ["--stride", stride, "--depth-range", depth_range]
    result = CliRunner().invoke(cli, args)
    _check_outcome(result, ws / "v.rrd")
    # Only ports out of range: a valid one would serve until Ctrl-C.
    served = CliRunner().invoke(cli, ["view", str(inputs.log), "--serve", "--grpc-port", str(port)])
    assert served.exit_code == 2 and len(_error_lines(served)) == 1
    assert _snapshot(inputs.root) == before
