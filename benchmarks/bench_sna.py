"""Speed of the SNA predictor on this machine: FLOPs, training FLOP/s, batched rollout frames/s.

Prints, for each configuration (fp32 / bf16 autocast, contiguous / channels_last):

* FLOPs per predicted frame (one view), forward and forward+backward, counted with
  ``torch.utils.flop_counter.FlopCounterMode``;
* achieved training FLOP/s and its ratio to a same-run fp32 GEMM (``torch.mm`` of
  ``--gemm`` square matrices; a bf16 GEMM is printed too);
* batched rollout frames/s for ``M`` action sequences of horizon ``H`` (shared context,
  ``inference_mode``) and the same ratio.

Default: one thread (the machine is shared); ``--threads 2`` for the whole CPU.

    python benchmarks/bench_sna.py --ngf 16 --height 48 --width 64 --views 2
"""

from __future__ import annotations

import argparse
import contextlib
import time

import torch
from torch.utils.flop_counter import FlopCounterMode

from vf_lightning.models.sna import SNAPredictor

#: the clock of every timing: CPU time of this process with one thread (the machine is shared
#: by several engineers, so wall time mostly measures the others; CPU time excludes steal and
#: waiting), wall time with more threads. Set in main().
clock = time.process_time


def gemm_flops(n: int, dtype: torch.dtype, seconds: float = 1.0) -> float:
    """Achieved FLOP/s of an ``n x n`` matrix product in ``dtype``."""
    a = torch.randn(n, n, dtype=dtype)
    b = torch.randn(n, n, dtype=dtype)
    for _ in range(3):
        a @ b
    reps, t0 = 0, clock()
    while clock() - t0 < seconds:
        a @ b
        reps += 1
    return 2 * n**3 * reps / (clock() - t0)


def to_memory_format(x: torch.Tensor, channels_last: bool) -> torch.Tensor:
    if not channels_last:
        return x
    b, t, v, c, h, w = x.shape
    return (
        x.reshape(b * t * v, c, h, w)
        .contiguous(memory_format=torch.channels_last)
        .view(b, t, v, c, h, w)
    )


def count_flops(net: SNAPredictor, images, actions, backward: bool) -> int:
    with FlopCounterMode(display=False) as counter:
        out = net(images, actions)
        if backward:
            (out.images.float().abs().mean() + out.flows.float().abs().mean()).backward()
    net.zero_grad(set_to_none=True)
    return counter.get_total_flops()


def autocast(bf16: bool):
    return torch.autocast("cpu", dtype=torch.bfloat16) if bf16 else contextlib.nullcontext()


def time_training(net, images, actions, bf16: bool, steps: int) -> float:
    opt = torch.optim.Adam(net.parameters(), 1e-3)
    times = []
    for i in range(steps + 1):
        t0 = clock()
        with autocast(bf16):
            out = net(images, actions)
            loss = (
                out.images.float() - images[:, 1:]
            ).abs().mean() + 1e-3 * out.flows.float().diff(dim=-1).abs().mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if i:  # first step warms up
            times.append(clock() - t0)
    return sorted(times)[len(times) // 2]


def time_rollout(net, context, actions, pixels, bf16: bool, reps: int) -> float:
    """Median time of ``reps`` batched rollouts, after a warm-up rollout of 2 samples."""
    with autocast(bf16):
        net.rollout(context, None, actions[:2], pixels)
    times = []
    for _ in range(reps):
        t0 = clock()
        with autocast(bf16):
            net.rollout(context, None, actions, pixels)
        times.append(clock() - t0)
    return sorted(times)[len(times) // 2]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--ngf", type=int, default=16)
    parser.add_argument("--height", type=int, default=48)
    parser.add_argument("--width", type=int, default=64)
    parser.add_argument("--views", type=int, default=2)
    parser.add_argument("--action-dim", type=int, default=2)
    parser.add_argument("--batch", type=int, default=4, help="training batch (sequences)")
    parser.add_argument(
        "--seq", type=int, default=15, help="training sequence length T (2 context + 13)"
    )
    parser.add_argument("--samples", type=int, default=200, help="rollout M")
    parser.add_argument("--horizon", type=int, default=13, help="rollout H")
    parser.add_argument(
        "--pixels", type=int, default=1, help="designated pixels advected in the rollout"
    )
    parser.add_argument("--train-steps", type=int, default=3)
    parser.add_argument("--rollout-reps", type=int, default=1)
    parser.add_argument("--gemm", type=int, default=1024)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument(
        "--variants",
        default="fp32,bf16,fp32+cl,bf16+cl",
        help="comma list of fp32|bf16 with optional +cl (channels_last)",
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    global clock
    clock = time.process_time if args.threads == 1 else time.perf_counter
    torch.manual_seed(0)
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} thread(s) "
        f"(set with --threads; default 1 because the machine is shared); timings in "
        f"{'process CPU seconds' if args.threads == 1 else 'wall seconds'}"
    )
    print(
        f"model: SNA ngf={args.ngf}, images {args.views}x{args.height}x{args.width}, action_dim={args.action_dim}"
    )

    net = SNAPredictor(action_dim=args.action_dim, ngf=args.ngf)
    params = sum(p.numel() for p in net.parameters())
    images = torch.rand(args.batch, args.seq, args.views, 3, args.height, args.width)
    actions = torch.randn(args.batch, args.seq - 1, args.action_dim)
    frames = (
        args.batch * (args.seq - 1) * args.views
    )  # predicted frames per training step (views count)
    fwd = count_flops(net, images[:1, :, :1], actions[:1], backward=False) / (args.seq - 1)
    fwd_bwd = count_flops(net, images[:1, :, :1], actions[:1], backward=True) / (args.seq - 1)
    print(f"parameters: {params:,}")
    print(
        f"FLOPs per predicted frame (one view): forward {fwd / 1e6:.1f} MFLOP, "
        f"forward+backward {fwd_bwd / 1e6:.1f} MFLOP"
    )

    g32 = gemm_flops(args.gemm, torch.float32)
    g16 = gemm_flops(args.gemm, torch.bfloat16)
    print(f"GEMM {args.gemm}^3: fp32 {g32 / 1e9:.1f} GFLOP/s, bf16 {g16 / 1e9:.1f} GFLOP/s")

    context = torch.rand(1, 2, args.views, 3, args.height, args.width)
    plan = torch.randn(args.samples, args.horizon, args.action_dim) * 0.05
    pixels = torch.zeros(1, args.views, args.pixels, args.height, args.width)
    pixels[..., args.height // 2, args.width // 2] = 1.0
    roll_frames = args.samples * args.horizon * args.views
    roll_flops = fwd * (args.samples * args.horizon * args.views)  # context step is shared (B=1)

    print()
    print(
        f"{'variant':<10} {'train s/step':>12} {'train fr/s':>10} {'GFLOP/s':>8} {'/GEMM32':>8} "
        f"{'rollout s':>10} {'roll fr/s':>10} {'GFLOP/s':>8} {'/GEMM32':>8}"
    )
    for variant in args.variants.split(","):
        bf16 = variant.startswith("bf16")
        cl = variant.endswith("+cl")
        torch.manual_seed(0)
        net = SNAPredictor(action_dim=args.action_dim, ngf=args.ngf, channels_last=cl)
        x = to_memory_format(images, cl)
        ctx = to_memory_format(context, cl)
        step = time_training(net, x, actions, bf16, args.train_steps)
        net.eval()
        roll = time_rollout(net, ctx, plan, pixels, bf16, args.rollout_reps)
        train_fps = frames / step
        train_gflops = fwd_bwd * frames / step / 1e9
        roll_gflops = roll_flops / roll / 1e9
        print(
            f"{variant:<10} {step:>12.3f} {train_fps:>10.1f} {train_gflops:>8.2f} {train_gflops * 1e9 / g32:>8.3f} "
            f"{roll:>10.2f} {roll_frames / roll:>10.1f} {roll_gflops:>8.2f} {roll_gflops * 1e9 / g32:>8.3f}"
        )
    print(
        f"\ntraining step = batch {args.batch} x {args.seq - 1} predicted frames x {args.views} views = {frames} frames; "
        f"rollout = M {args.samples} x H {args.horizon} x {args.views} views = {roll_frames} frames "
        f"(+ {args.pixels} designated pixel(s) advected)"
    )


if __name__ == "__main__":
    main()
