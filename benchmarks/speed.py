"""Multiply-accumulates and CPU speed of the networks for every preset.

Run: .venv/bin/python benchmarks/speed.py [--runs 5] [--size 256] [--threads 2]

MACs come from PyTorch's own FLOP counter (torch.utils.flop_counter, 2 FLOPs per MAC) at the
paper's 256x256 input with an 8x8 zone grid, for the DepthNet and for one PoseNet pair. Speed is
DepthNet inference frames per second at batch 1 and 8, in fp32 and in bf16 autocast with
channels-last memory: the median of `--runs` timed runs after two warm-up runs.
"""

from __future__ import annotations

import argparse
import statistics
import time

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


def median_fps(
    net: nn.Module, image: torch.Tensor, tof: torch.Tensor, runs: int, bf16: bool
) -> float:
    """Return the median frames per second of DepthNet inference."""
    if bf16:
        net = net.to(memory_format=torch.channels_last)
        image = image.contiguous(memory_format=torch.channels_last)
    times = []
    with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
        for i in range(WARMUP_RUNS + runs):
            start = time.perf_counter()
            net(image, tof)
            if i >= WARMUP_RUNS:
                times.append(time.perf_counter() - start)
    net.to(memory_format=torch.contiguous_format)
    return image.shape[0] / statistics.median(times)


def main() -> None:
    """Print the MAC table and the speed table."""
    parser = argparse.ArgumentParser(description="MACs and CPU speed of the networks.")
    parser.add_argument("--runs", type=int, default=5, help="timed runs per figure")
    parser.add_argument("--size", type=int, default=256, help="square input size, pixels")
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    size = args.size
    print(f"torch {torch.__version__}, {args.threads} threads, input {size}x{size}, grid 8x8")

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

    print("\npreset         batch  fp32 fps  bf16+channels-last fps")
    for name, net in nets.items():
        for batch in BATCHES:
            images = torch.rand(batch, 3, size, size, generator=gen)
            zones = 0.5 + 3.0 * torch.rand(batch, 1, GRID, GRID, generator=gen)
            fp32 = median_fps(net, images, zones, args.runs, bf16=False)
            mixed = median_fps(net, images, zones, args.runs, bf16=True)
            print(f"{name:<14} {batch:5d} {fp32:9.1f} {mixed:23.1f}")


if __name__ == "__main__":
    main()
