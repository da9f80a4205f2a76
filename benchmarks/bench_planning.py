"""Speed of one visual-MPC replanning step, and how well it uses the CPU.

Measures one CEM replanning step (default M=200 samples, 3 iterations, H=13 predicted frames,
48x64 images, 2 views, 1 designated pixel) with the SNA predictor and the pixel-distance cost,
exactly as :class:`vf_lightning.planning.mpc.VisualMPC` runs it, and reports

* seconds per replanning step (median of ``--repeats``),
* the model's FLOP/s during that step (FLOPs counted with ``torch.utils.flop_counter`` on one
  batched rollout, times the iterations, over the step's wall time),
* the same-run fp32 GEMM FLOP/s (``--gemm_size`` square ``torch.mm``) and the ratio of the two,
* the same per CPU-second of this process (fairer when others share the cores).

Run (the machine is shared: one intra-op thread by default, say so when reporting)::

    python benchmarks/bench_planning.py                      # untrained SNA sized as configs/sna.yaml
    python benchmarks/bench_planning.py --checkpoint outputs/sna/checkpoints/last.ckpt
    python benchmarks/bench_planning.py --num_samples 50 --ngf 8   # a quicker look
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import torch
from torch.utils.flop_counter import FlopCounterMode

from vf_lightning.base import Goal
from vf_lightning.planning.costs import PixelDistanceCost
from vf_lightning.planning.optimizers import CEM, ICEM
from vf_lightning.planning.pixels import points_to_distributions
from vf_lightning.planning.predictor import PlanningContext, VideoPredictor, objective


def gemm_flops(size: int, repeats: int = 5, dtype: torch.dtype = torch.float32) -> float:
    """FLOP/s of a ``size x size`` matmul in ``dtype`` (best of ``repeats``)."""
    a = torch.randn(size, size, dtype=dtype)
    b = torch.randn(size, size, dtype=dtype)
    torch.mm(a, b)
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        torch.mm(a, b)
        best = min(best, time.perf_counter() - t)
    return 2.0 * size**3 / best


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", default=None, help="trained VideoPredictionModule .ckpt (default: untrained SNA)")
    p.add_argument("--ngf", type=int, default=8, help="width of the untrained SNA (configs/sna.yaml: 8; ignored with --checkpoint)")
    p.add_argument("--num_samples", type=int, default=200)
    p.add_argument("--num_iterations", type=int, default=3)
    p.add_argument("--horizon", type=int, default=13)
    p.add_argument("--views", type=int, default=2)
    p.add_argument("--height", type=int, default=48)
    p.add_argument("--width", type=int, default=64)
    p.add_argument("--chunk_size", type=int, default=None)
    p.add_argument("--precision", choices=["32", "bf16", "auto"], default="32", help="bf16 = bfloat16 autocast; auto = bf16 where native")
    p.add_argument("--conv_backend", choices=["auto", "onednn", "native"], default="onednn", help="CPU conv kernels (vf_lightning.precision.resolve_conv_backend)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--repeats", type=int, default=1)
    p.add_argument("--gemm_size", type=int, default=1024)
    p.add_argument("--num_elites", type=int, default=10)
    p.add_argument("--optimizer", choices=["cem", "icem"], default="cem", help="icem: population decay, elite reuse, coloured noise")
    p.add_argument("--population_decay", type=float, default=1.25, help="icem: iteration i draws M * decay**-i samples")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    if args.checkpoint:
        predictor = VideoPredictor.from_checkpoint(args.checkpoint, chunk_size=args.chunk_size, return_images=False, precision=args.precision, conv_backend=args.conv_backend)
    else:
        from vf_lightning.models.sna import SNAPredictor

        predictor = VideoPredictor(SNAPredictor(action_dim=2, ngf=args.ngf), chunk_size=args.chunk_size, return_images=False, precision=args.precision, conv_backend=args.conv_backend)
    action_dim = predictor.action_dim or 2
    v, h, w = args.views, args.height, args.width
    context = PlanningContext(images=torch.rand(predictor.context_frames, v, 3, h, w))
    if getattr(predictor.network, "num_action_maps", 0):  # action maps: a state and a top-down calibration (speed only)
        top_down = torch.tensor([[100.0, 0.0, 0.0, w / 2], [0.0, 100.0, 0.0, h / 2], [0.0, 0.0, 0.0, 1.0]])
        context.states = torch.zeros(predictor.context_frames, predictor.network.state_dim or 3)
        context.camera_matrices = top_down.expand(v, 3, 4).clone()
    designated = torch.tensor([[20.0, 30.0]]).expand(v, 1, 2)
    pixel_distributions = points_to_distributions(designated, h, w)
    goal = Goal(goal_pixels=torch.tensor([[30.0, 45.0]]).expand(v, 1, 2))
    fn = objective(predictor, PixelDistanceCost(), context, pixel_distributions, goal)
    common = dict(num_samples=args.num_samples, num_iterations=args.num_iterations, num_elites=args.num_elites, action_repeat=3, initial_std=0.03)
    if args.optimizer == "icem":
        cem = ICEM(population_decay=args.population_decay, **common)
    else:
        cem = CEM(**common)

    # FLOPs of one batched rollout of all M samples: counted on a few samples (the network's
    # cost is linear in the batch; the context is encoded per sample) and scaled to M
    count_m = min(args.num_samples, 8)
    with FlopCounterMode(display=False) as counter:
        fn(torch.zeros(count_m, args.horizon, action_dim))
    sample_flops = counter.get_total_flops() / count_m
    rollout_flops = sample_flops * args.num_samples

    gemm_before = gemm_flops(args.gemm_size)
    times, cpu_times = [], []
    for r in range(args.repeats):
        t, c = time.perf_counter(), time.process_time()
        result = cem.optimize(fn, args.horizon, action_dim, generator=torch.Generator().manual_seed(r))
        times.append(time.perf_counter() - t)
        cpu_times.append(time.process_time() - c)
    gemm_after = gemm_flops(args.gemm_size)
    gemm_bf16 = gemm_flops(args.gemm_size, dtype=torch.bfloat16)
    seconds = statistics.median(times)
    cpu_seconds = statistics.median(cpu_times)
    evaluated = int(sum(h["num_samples"] for h in result.history))  # iCEM: fewer in later iterations
    model_flops = sample_flops * evaluated / seconds
    # on a time-shared machine the wall clock includes other people's work: FLOPs per
    # CPU-second of this process (with one thread) is the fairer utilisation figure
    cpu_flops = sample_flops * evaluated / cpu_seconds
    gemm = max(gemm_before, gemm_after)
    report = {
        "threads": args.threads,
        "precision": predictor.precision,  # resolved ("auto" -> "32" or "bf16")
        "conv_backend": predictor.conv_backend,  # resolved ("auto" -> "onednn" or "native")
        "model": args.checkpoint or f"untrained SNA ngf={args.ngf}",
        "M": args.num_samples,
        "iterations": args.num_iterations,
        "optimizer": args.optimizer if args.optimizer == "cem" else f"icem (population_decay {args.population_decay})",
        "sequences_evaluated": evaluated,
        "H": args.horizon,
        "views": v,
        "image": f"{h}x{w}",
        "seconds_per_replan": round(seconds, 3),
        "cpu_seconds_per_replan": round(cpu_seconds, 3),
        "rollout_gflop": round(rollout_flops / 1e9, 2),
        "model_gflops_per_s": round(model_flops / 1e9, 2),
        "gemm_gflops_per_s": round(gemm / 1e9, 2),
        "model_over_gemm": round(model_flops / gemm, 3),
        "model_gflops_per_cpu_s": round(cpu_flops / 1e9, 2),
        "model_per_cpu_s_over_gemm": round(cpu_flops / gemm, 3),
        "bf16_gemm_gflops_per_s": round(gemm_bf16 / 1e9, 2),
    }
    print(json.dumps(report, indent=2))
    print(
        f"one replanning step (M={args.num_samples}, {args.num_iterations} iterations, H={args.horizon}, "
        f"{h}x{w}, {v} views, {args.threads} thread(s), precision {predictor.precision}, conv {predictor.conv_backend}, shared machine): {seconds:.2f} s; "
        f"model {model_flops / 1e9:.2f} GFLOP/s = {model_flops / gemm:.1%} of same-run fp32 GEMM ({gemm / 1e9:.1f} GFLOP/s); "
        f"{cpu_seconds:.2f} CPU-s, {cpu_flops / 1e9:.2f} GFLOP per CPU-second = {cpu_flops / gemm:.1%} of the GEMM"
    )


if __name__ == "__main__":
    main()
