"""Multiply-accumulates and CPU speed of the networks for every preset.

Run: .venv/bin/python benchmarks/speed.py [--runs 5] [--size 256] [--threads 2]
     .venv/bin/python benchmarks/speed.py --device cuda [--compile]

MACs come from PyTorch's own FLOP counter (torch.utils.flop_counter, 2 FLOPs per MAC) at the
paper's 256x256 input with an 8x8 zone grid, for the DepthNet and for one PoseNet pair. Speed is
DepthNet inference frames per second at batch 1 and 8, in fp32 and in mixed precision (bf16
autocast on the CPU, fp16 on a GPU) with channels-last memory: the median of `--runs` timed runs
after two warm-up runs. The presets take turns within each run (one pass of each, then the next
round), so load from other processes on a shared machine hits them alike, and each figure's
ratio to Monodepth2 (`x md2`) is measured in one run. `--compile` adds a column with the
mixed-precision net through `torch.compile`; `--fp32-only` leaves mixed precision out (on a CPU
without native bf16, AMX or AVX512-BF16, bf16 autocast is emulated and several times slower).
`--cpu-time --threads 1` times by the CPU time of the one thread that runs the net instead of the
wall clock: on a machine shared with other jobs it counts only the work, not the waiting.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import torch
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

from selftof.models import MODEL_PRESETS, build_depth_net, build_pose_net, model_preset

WARMUP_RUNS = 2
BATCHES = (1, 8)
GRID = 8
PAPER_GMACS = {"monodepth2": "2.38", "selftof": "2.59"}
"""The paper's DepthNet figures at 256x256 (Sec. III-B). They match the encoders alone (RGB, plus
ToF for SelfToF) to 0.01 GMACs, so the decoder seems to have been left out of that count; the
table gives both."""


def gmacs(net: nn.Module, *inputs: torch.Tensor) -> float:
    """Return the multiply-accumulates of one forward pass, in billions."""
    with torch.no_grad(), FlopCounterMode(display=False) as counter:
        net(*inputs)
    return counter.get_total_flops() / 2e9


def mixed_dtype(device: torch.device) -> torch.dtype:
    """Return the autocast dtype of the mixed-precision column: bf16 on the CPU (AMX), fp16 on a
    GPU (tensor cores on every CUDA card, bf16 only on recent ones)."""
    return torch.bfloat16 if device.type == "cpu" else torch.float16


def median_fps(
    nets: dict[str, nn.Module],
    image: torch.Tensor,
    tof: torch.Tensor,
    runs: int,
    bf16: bool,
    compiled: bool = False,
    clock: Callable[[], float] = time.perf_counter,
) -> dict[str, float]:
    """Return each net's median frames per second of DepthNet inference, the nets taking turns
    pass by pass (`bf16`: mixed precision and channels-last; `compiled`: torch.compile too)."""
    device = image.device
    if bf16:
        nets = {name: net.to(memory_format=torch.channels_last) for name, net in nets.items()}
        image = image.contiguous(memory_format=torch.channels_last)
    run = {name: torch.compile(net) if compiled else net for name, net in nets.items()}
    times: dict[str, list[float]] = {name: [] for name in nets}
    autocast = torch.autocast(device.type, dtype=mixed_dtype(device), enabled=bf16)
    with torch.inference_mode(), autocast:
        for i in range(WARMUP_RUNS + runs):
            for name, net in run.items():
                start = clock()
                net(image, tof)
                if device.type == "cuda":  # kernels run asynchronously: wait for them
                    torch.cuda.synchronize(device)
                if i >= WARMUP_RUNS:
                    times[name].append(clock() - start)
    for net in nets.values():
        net.to(memory_format=torch.contiguous_format)
    return {name: image.shape[0] / statistics.median(t) for name, t in times.items()}


def main() -> None:
    """Print the MAC table and the speed table."""
    parser = argparse.ArgumentParser(description="MACs and CPU speed of the networks.")
    parser.add_argument("--runs", type=int, default=5, help="timed runs per figure")
    parser.add_argument("--size", type=int, default=256, help="square input size, pixels")
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    parser.add_argument("--device", default="cpu", help="device of the speed table: cpu, cuda")
    parser.add_argument("--compile", action="store_true", help="add a torch.compile column")
    parser.add_argument("--fp32-only", action="store_true", help="leave mixed precision out")
    parser.add_argument(
        "--cpu-time",
        action="store_true",
        help="time by the calling thread's CPU time (frames per CPU second; with --threads 1)",
    )
    args = parser.parse_args()
    if args.cpu_time and args.threads != 1:
        parser.error("--cpu-time measures one thread: pass --threads 1")
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    size = args.size
    where = torch.cuda.get_device_name(device) if device.type == "cuda" else "CPU"
    print(
        f"torch {torch.__version__}, {args.threads} threads, {where}, input {size}x{size}, grid 8x8"
    )

    gen = torch.Generator().manual_seed(0)
    image = torch.rand(1, 3, size, size, generator=gen)
    tof = 0.5 + 3.0 * torch.rand(1, 1, GRID, GRID, generator=gen)
    nets = {}
    macs = {}
    for name in MODEL_PRESETS:
        cfg = model_preset(name, grid=(GRID, GRID))
        net = nets[name] = build_depth_net(cfg).eval()
        pose_net = build_pose_net(cfg).eval()
        encoders = gmacs(net.encoder, image)
        if net.tof_encoder is not None:
            encoders += gmacs(net.tof_encoder, tof)
        macs[name] = (gmacs(net, image, tof), encoders, gmacs(pose_net, image, image, tof, tof))

    base = macs["monodepth2"][0]
    print("\nGMACs          DepthNet  x monodepth2  encoders only  paper  PoseNet")
    for name, (depth_macs, encoders, pose_macs) in macs.items():
        paper = PAPER_GMACS.get(name, "-")
        print(
            f"{name:<14} {depth_macs:8.3f} {depth_macs / base:13.3f} {encoders:14.3f} "
            f"{paper:>6} {pose_macs:8.3f}"
        )

    mixed_name = "bf16" if mixed_dtype(device) is torch.bfloat16 else "fp16"
    columns = [("fp32", False, False)]
    if not args.fp32_only:
        columns.append((f"{mixed_name}+channels-last", True, False))
        if args.compile:
            columns.append(("+ torch.compile", True, True))
    print("\npreset         batch" + "".join(f"  {c:>22} fps  x md2" for c, _, _ in columns))
    for net in nets.values():
        net.to(device)
    for batch in BATCHES:
        images = torch.rand(batch, 3, size, size, generator=gen).to(device)
        zones = (0.5 + 3.0 * torch.rand(batch, 1, GRID, GRID, generator=gen)).to(device)
        clock = time.thread_time if args.cpu_time else time.perf_counter
        figures = [
            median_fps(nets, images, zones, args.runs, bf16, comp, clock)
            for _, bf16, comp in columns
        ]
        for name in nets:
            line = f"{name:<14} {batch:5d}"
            for fps in figures:
                line += f"  {fps[name]:26.1f}  {fps[name] / fps['monodepth2']:5.2f}"
            print(line)


if __name__ == "__main__":
    main()
