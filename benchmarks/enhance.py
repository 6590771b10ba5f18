"""Enhancement throughput: `enhance_log` end to end against the network alone, and bf16 vs fp32.

Simulates a session (640x480 rgb8 camera at 30 Hz, 8x8 ToF at 15 Hz, ground truth; or takes
`--log`), writes a checkpoint of a freshly initialised SelfToF DepthNet at `--size` (or takes
`--model`: the speed is the same, the accuracy figures mean more with a trained one), then
times, taking turns, best of `--repeat`:

- model only: the same number of frames through the same estimator (`ModelEstimator`, same
  batch size, device, precision and memory format) from laid-out inputs already in memory;
- end to end: `enhance_log` of the whole log (plan, stamp pass, read, pair, decode, lay out, run
  the network, resample, write and compress the copy), wall time from the call to the renamed
  file, and in steady state (from the first batch out to the last).

The aim is end-to-end frames/s >= 0.9 x model-only frames/s on the same machine.
`--backend onnxruntime` times the model exported as an ONNX graph (`selftof export --format
onnx`) instead; `--compare-backends` also times the network alone with torch in fp32 and with
onnxruntime, taking turns, and says which is faster on this machine. `--compare-flip` also
times the network alone with flip averaging on and off (`--flip-average`), taking turns.
Like the `selftof` command, the script lets OpenMP threads sleep while they wait
(OMP_WAIT_POLICY=PASSIVE) unless the environment says otherwise.
Then it compares the depth of a bf16 run with an fp32 run (relative difference) and both with
the ground truth (abs-rel, each depth pixel against the ground truth it projects onto).

    .venv/bin/python benchmarks/enhance.py --frames 150 --repeat 3
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import tempfile
import time
from pathlib import Path

# As the `selftof` command does, before torch loads (set OMP_WAIT_POLICY yourself to compare).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np
import torch

from selftof.config import to_dict
from selftof.device import autocast_dtype, resolve_device
from selftof.inference.enhance import EnhanceConfig, enhance_log
from selftof.inference.estimate import FrameInput, ModelEstimator, OnnxEstimator
from selftof.io.checkpoint import save_checkpoint
from selftof.io.decode import decode_depth, decode_intrinsics
from selftof.io.reader import open_log
from selftof.models.config import model_preset
from selftof.models.depth_net import build_depth_net
from selftof.models.loading import load_depth_model

GRID = 8
CAMERA_INFO = "/camera/color/camera_info"
GT = "/ground_truth/depth"
DEPTH = "/selftof/depth"
DEPTH_INFO = "/selftof/camera_info"


def machine() -> str:
    """Describe the machine the figures come from."""
    import platform

    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no GPU"
    return (
        f"{platform.processor() or platform.machine()}, {torch.get_num_threads()} torch threads, "
        f"torch {torch.__version__}, {gpu}, OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY')}"
    )


def simulated_log(work: Path, frames: int, seed: int, image: str) -> Path:
    """Simulate a session with the default (640x480) camera once; reuse it afterwards."""
    from selftof.sim.config import SimConfig
    from selftof.sim.session import simulate_session

    log = work / f"session-{seed}-{frames}-{image}.mcap"
    if not log.exists():
        print(f"simulating {frames} frames into {log} ...", flush=True)
        simulate_session(SimConfig(seed=seed, frames=frames, image_format=image), log)  # type: ignore[arg-type]
    return log


def without_ground_truth(log: Path) -> Path:
    """Return a copy of a simulated log without its ground-truth topics, as robots record."""
    from selftof.io.passthrough import PassthroughReader, RawMessage
    from selftof.io.writer import LogWriter

    out = log.with_name(log.stem + "-no-gt.mcap")
    if out.exists():
        return out
    with PassthroughReader(log) as source, LogWriter(out) as writer:
        channels: dict[object, int] = {}
        for record in source.records():
            if not isinstance(record, RawMessage) or record.channel.topic.startswith("/ground"):
                continue
            channel = record.channel
            if channel not in channels:
                assert channel.schema is not None
                schema = channel.schema
                schema_id = writer.register_schema(schema.name, schema.encoding, schema.data)
                channels[channel] = writer.register_channel(
                    channel.topic, channel.message_encoding, schema_id
                )
            writer.write_raw(
                channels[channel],
                record.data,
                record.log_time_ns,
                record.publish_time_ns,
                record.sequence,
            )
    return out


def fresh_model(work: Path, size: int) -> Path:
    """Write a checkpoint of a freshly initialised SelfToF DepthNet at `size` x `size`."""
    path = work / f"selftof-init-{size}.pt"
    if not path.exists():
        torch.manual_seed(0)
        cfg = model_preset("selftof")
        state = {f"depth_net.{k}": v for k, v in build_depth_net(cfg).state_dict().items()}
        config = {"model": to_dict(cfg), "height": size, "width": size}
        save_checkpoint(path, {"config": config, "model": state, "step": 0})
    return path


def onnx_model(model: str, work: Path) -> str:
    """Export `model` as an ONNX graph into `work` once (`selftof export --format onnx`)."""
    from selftof.models.onnx import export_onnx_model

    path = work / f"{Path(model).stem}.onnx"
    if not path.exists():
        print(f"exporting {model} to {path} ...", flush=True)
        print(export_onnx_model(model, path).to_text().splitlines()[2], flush=True)
    return str(path)


def compare_flip(cfg: EnhanceConfig, frames: int, repeat: int) -> None:
    """Print the network-alone frames/s with flip averaging on and off (torch, taking turns)."""
    best = {True: float("inf"), False: float("inf")}
    for _ in range(repeat):
        for flip in best:
            wall, _ = model_only(dataclasses.replace(cfg, flip_average=flip), frames)
            best[flip] = min(best[flip], wall)
    on, off = frames / best[True], frames / best[False]
    print(f"\nnetwork alone, best of {repeat}: flip averaging on {on:.1f} frames/s, off {off:.1f}")
    print(f"  one pass is {off / on:.2f}x as fast")


def model_only(cfg: EnhanceConfig, frames: int) -> tuple[float, float]:
    """Return (wall s, CPU s) of `frames` frames through the estimator enhance builds."""
    assert cfg.model is not None
    device = resolve_device(cfg.device)
    estimator: ModelEstimator | OnnxEstimator
    if cfg.backend == "onnxruntime":
        from selftof.models.onnx import read_onnx_model

        described = read_onnx_model(cfg.model)
        estimator = OnnxEstimator(described, cfg.threads)
        height, width = described.input_size
    else:
        model = load_depth_model(cfg.model, device)
        dtype = autocast_dtype(cfg.precision, device)
        channels_last = dtype is not None or device.type == "cuda"
        estimator = ModelEstimator(
            model, device, dtype, channels_last, flip_average=cfg.flip_average
        )
        height, width = model.input_size
    rng = np.random.default_rng(0)
    batch = [
        FrameInput(
            rng.integers(0, 256, (height, width, 3), dtype=np.uint8),
            rng.uniform(1.0, 3.0, (GRID, GRID)).astype(np.float32),
            np.ones((GRID, GRID), bool),
        )
        for _ in range(cfg.batch_size)
    ]
    estimator.estimate(batch)  # warm-up: kernel selection, allocations
    if device.type == "cuda":
        torch.cuda.synchronize()
    wall, cpu = time.perf_counter(), time.process_time()
    done = 0
    while done < frames:
        n = min(cfg.batch_size, frames - done)
        estimator.estimate(batch[:n])
        done += n
    if device.type == "cuda":
        torch.cuda.synchronize()
    return time.perf_counter() - wall, time.process_time() - cpu


def end_to_end(log: Path, out: Path, cfg: EnhanceConfig) -> tuple[float, float, float, int]:
    """Return (wall s, CPU s, steady-state frames/s, frames) of one `enhance_log` run."""
    marks: list[tuple[float, int]] = []

    def progress(done: int, total: int | None) -> None:
        marks.append((time.perf_counter(), done))

    wall, cpu = time.perf_counter(), time.process_time()
    summary = enhance_log(log, out, cfg, progress, force=True)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    (t0, n0), (t1, n1) = marks[0], marks[-1]
    steady = (n1 - n0) / (t1 - t0) if t1 > t0 else float("nan")
    return wall, cpu, steady, summary.camera_frames


def depth_frames(path: Path) -> tuple[list[np.ndarray], list[float]]:
    """Return an enhanced log's depth images and each one's abs-rel against the ground truth
    it projects onto (through the saved CameraInfo and the camera's)."""
    from selftof.inference.points import backproject

    with open_log(path) as reader:
        k_cam = decode_intrinsics(next(reader.messages([CAMERA_INFO])))
        gt = {(d := decode_depth(m)).stamp_ns: d.depth_m for m in reader.messages([GT])}
        infos = {m.log_time_ns: decode_intrinsics(m) for m in reader.messages([DEPTH_INFO])}
        depth = [(decode_depth(m), infos[m.log_time_ns]) for m in reader.messages([DEPTH])]
    images, abs_rel = [], []
    for frame, k in depth:
        images.append(frame.depth_m)
        points, _, _ = backproject(np.where(frame.depth_m > 0, frame.depth_m, np.nan), k)
        if not len(points):
            continue
        u = np.round(k_cam.fx * points[:, 0] / points[:, 2] + k_cam.cx).astype(int)
        v = np.round(k_cam.fy * points[:, 1] / points[:, 2] + k_cam.cy).astype(int)
        inside = (u >= 0) & (u < k_cam.width) & (v >= 0) & (v < k_cam.height)
        g = gt[frame.stamp_ns][v[inside], u[inside]]
        z = points[inside, 2]
        has = g > 0
        if has.any():
            abs_rel.append(float(np.mean(np.abs(z[has] - g[has]) / g[has])))
    return images, abs_rel


def compare_backends(
    cfg: EnhanceConfig, model: str, exported: str, frames: int, repeat: int
) -> None:
    """Print the network alone with torch in fp32 and with onnxruntime, best of `repeat`."""
    sides = {
        "torch fp32": dataclasses.replace(cfg, model=model, backend="torch", precision="fp32"),
        "onnxruntime fp32": dataclasses.replace(cfg, model=exported, backend="onnxruntime"),
    }
    best = dict.fromkeys(sides, float("inf"))
    for _ in range(repeat):
        for name, side in sides.items():
            best[name] = min(best[name], model_only(side, frames)[0])
    print(f"\nnetwork alone, {frames} frames, batch {cfg.batch_size}, best of {repeat}:")
    for name, wall in best.items():
        print(f"  {name:<18}{frames / wall:>8.1f} frames/s")
    fast = min(best, key=best.__getitem__)
    slow = max(best, key=best.__getitem__)
    print(f"  faster here: {fast} ({best[slow] / best[fast]:.2f}x {slow})")


def main() -> None:
    """Print the throughput table and the bf16 vs fp32 comparison."""
    parser = argparse.ArgumentParser(description="Enhancement throughput vs the network alone.")
    parser.add_argument("--log", type=Path, help="log to enhance [default: simulate one]")
    parser.add_argument("--frames", type=int, default=150, help="frames to simulate")
    parser.add_argument("--seed", type=int, default=1, help="simulation seed")
    parser.add_argument("--image", default="raw", help="simulated camera: raw (rgb8) or jpeg")
    parser.add_argument(
        "--no-gt", action="store_true", help="time a copy without the ground-truth topics"
    )
    parser.add_argument("--model", help="checkpoint or run [default: a fresh SelfToF net]")
    parser.add_argument("--size", type=int, default=256, help="fresh model's input size")
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--device", default="auto")
    parser.add_argument("--precision", default="auto")
    parser.add_argument("--output-size", default="model")
    parser.add_argument("--compression", default="zstd", help="output chunk compression")
    parser.add_argument("--threads", type=int, help="torch threads [default: torch's]")
    parser.add_argument(
        "--backend",
        default="torch",
        choices=["torch", "onnxruntime"],
        help="what runs the model (onnxruntime: the model exported as an ONNX graph first)",
    )
    parser.add_argument(
        "--compare-backends",
        action="store_true",
        help="also time the network alone with torch (fp32) and onnxruntime, taking turns",
    )
    parser.add_argument(
        "--compare-flip",
        action="store_true",
        help="also time the network alone with flip averaging on and off, taking turns",
    )
    parser.add_argument("--no-accuracy", action="store_true", help="skip bf16 vs fp32")
    parser.add_argument("--repeat", type=int, default=2, help="timed runs of each, best kept")
    parser.add_argument("--work", type=Path, help="folder for the log and the outputs")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)

    work = args.work or Path(tempfile.mkdtemp(prefix="selftof-bench-enhance-"))
    work.mkdir(parents=True, exist_ok=True)
    log = args.log or simulated_log(work, args.frames, args.seed, args.image)
    timed_log = without_ground_truth(log) if args.no_gt else log
    model = args.model or str(fresh_model(work, args.size))
    if args.backend == "onnxruntime" or args.compare_backends:
        exported = onnx_model(model, work)
    cfg = EnhanceConfig(
        model=exported if args.backend == "onnxruntime" else model,
        backend=args.backend,
        threads=args.threads,
        batch_size=args.batch_size,
        device=args.device,
        precision=args.precision,
        output_size=args.output_size,
        compression=args.compression,
    )
    print(f"machine: {machine()}")
    print(f"log: {timed_log} ({timed_log.stat().st_size / 2**20:.0f} MiB); model: {model}")

    best_model, best_e2e = (float("inf"), 0.0), (float("inf"), 0.0, 0.0)
    frames = 0
    for _ in range(args.repeat):
        wall, cpu, steady, frames = end_to_end(timed_log, work / "out.mcap", cfg)
        if wall < best_e2e[0]:
            best_e2e = (wall, cpu, steady)
        m_wall, m_cpu = model_only(cfg, frames)
        if m_wall < best_model[0]:
            best_model = (m_wall, m_cpu)
    precision = autocast_dtype(cfg.precision, resolve_device(cfg.device))
    model_fps = frames / best_model[0]
    e2e_fps = frames / best_e2e[0]
    print(
        f"\n{frames} frames, batch {cfg.batch_size}, "
        f"{'fp32' if precision is None else precision}, output {cfg.compression}, "
        f"best of {args.repeat}"
    )
    print(f"{'':<28}{'frames/s':>10}{'wall s':>9}{'CPU s':>9}")
    print(f"{'model only':<28}{model_fps:>10.1f}{best_model[0]:>9.2f}{best_model[1]:>9.2f}")
    print(f"{'end to end':<28}{e2e_fps:>10.1f}{best_e2e[0]:>9.2f}{best_e2e[1]:>9.2f}")
    print(f"{'end to end, steady state':<28}{best_e2e[2]:>10.1f}")
    print(
        f"ratio end-to-end / model-only: {e2e_fps / model_fps:.2f} (steady: "
        f"{best_e2e[2] / model_fps:.2f}); aim >= 0.9"
    )

    if args.compare_backends:
        compare_backends(cfg, model, exported, frames, args.repeat)
    if args.compare_flip:
        compare_flip(cfg, frames, args.repeat)
    if args.no_accuracy or args.backend == "onnxruntime":
        return
    fp32_out, bf16_out = work / "fp32.mcap", work / "bf16.mcap"
    enhance_log(log, fp32_out, dataclasses.replace(cfg, precision="fp32"), force=True)
    enhance_log(log, bf16_out, dataclasses.replace(cfg, precision="bf16"), force=True)
    fp32, fp32_err = depth_frames(fp32_out)
    bf16, bf16_err = depth_frames(bf16_out)
    a, b = np.stack(fp32), np.stack(bf16)
    both = np.isfinite(a) & np.isfinite(b) & (a > 0)
    rel = np.abs(b[both] - a[both]) / a[both]
    print("\nbf16 vs fp32 depth (same frames, same model):")
    print(
        f"  relative difference: median {np.median(rel):.4f}, 95th percentile "
        f"{np.percentile(rel, 95):.4f}, max {rel.max():.4f}"
    )
    print(f"  abs-rel vs ground truth: fp32 {np.mean(fp32_err):.4f}, bf16 {np.mean(bf16_err):.4f}")


if __name__ == "__main__":
    main()
