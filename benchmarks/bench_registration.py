"""Registration network: locate pixel error vs frame gap h, against identity and OpenCV trackers,
and training throughput on this machine.

    python benchmarks/bench_registration.py --checkpoint runs/registration/.../last.ckpt
    python benchmarks/bench_registration.py --throughput_only

Accuracy: held-out trajectories of the play data (the PlayDataModule's validation split with
the training run's ``val_fraction`` and ``seed``), ground-truth object pixels from the
simulator, pairs ``(t, t + h)`` for h = 1..8; see
:mod:`vf_lightning.evaluation.registration_eval` for the methods (network + median window,
identity, OpenCV MIL and pyramidal Lucas-Kanade, both tracking sequentially through every
frame t..t+h). Throughput: training steps of the configured network, loss and batch size on
random data of the configured image size (no data loading), so it measures the model alone.

Runs with one intra-op thread by default (``--threads``) because the CPU is shared.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import cv2
import torch
import yaml

from vf_lightning.evaluation.registration_eval import (
    METHODS,
    evaluate_registration,
    format_report,
    load_heldout,
)
from vf_lightning.models.registration import RegistrationNetwork, UnFlowLoss
from vf_lightning.models.registration_module import RegistrationModule, load_registration_network


def _init_args(node: dict) -> dict:
    return dict(node.get("init_args", {}))


def throughput(config_path: Path, steps: int, warmup: int = 2) -> dict:
    """Seconds per training step of the configured module on random batches."""
    cfg = yaml.safe_load(config_path.read_text())
    model_args = _init_args(cfg["model"])
    network = RegistrationNetwork(**_init_args(model_args.pop("network")))
    loss = UnFlowLoss(**_init_args(model_args.pop("loss")))
    module = RegistrationModule(network=network, loss=loss, **model_args)
    data = _init_args(cfg["data"])
    env = data.get("collection", {}).get("env", {})
    h, w = int(env.get("image_height", 48)), int(env.get("image_width", 64))
    views = len(env.get("cameras", ["front", "side"]))
    b = int(data.get("batch_size", 8))
    frames = int(data.get("context_frames", 1)) + int(data.get("horizon", 8))
    images = torch.rand(b, frames, views, 3, h, w)
    opt = module.configure_optimizers()
    times = []
    for i in range(warmup + steps):
        t0 = time.perf_counter()
        first, second, _gaps = module._sample_pairs(images, module.h_max)
        terms, _ = module._pair_loss(first, second)
        opt.zero_grad()
        terms["loss"].backward()
        opt.step()
        if i >= warmup:
            times.append(time.perf_counter() - t0)
    per_step = sum(times) / len(times)
    max_steps = int(cfg.get("trainer", {}).get("max_steps", 0))
    return {
        "batch_windows": b,
        "pairs_per_step": b * views,
        "image_size": [h, w],
        "seconds_per_step": per_step,
        "pairs_per_second": b * views / per_step,
        "config_max_steps": max_steps,
        "projected_train_minutes": max_steps * per_step / 60.0,
        "parameters": sum(p.numel() for p in network.parameters()),
    }


def _merge(report, reused: dict, methods: list[str]) -> None:
    """Copy ``methods`` from an earlier report's JSON after checking it used the same pairs."""
    for key in ("moving_count", "static_count"):
        mine = {int(g): n for g, n in getattr(report, key).items()}
        theirs = {int(g): n for g, n in reused[key].items() if int(g) in mine}
        if mine != theirs:
            raise ValueError(f"--reuse was computed on other pairs: {key} {theirs} here {mine}")
    for m in methods:
        for key in ("moving_error", "static_error", "moving_median", "moving_stderr"):
            values = reused.get(key, {}).get(m, {})  # older reports have no moving_stderr
            getattr(report, key)[m] = {g: values.get(str(g), values.get(g, math.nan)) for g in report.gaps}
        report.seconds[m] = reused["seconds"][m]
        report.methods.append(m)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", type=Path, help="RegistrationModule checkpoint (fit output)")
    parser.add_argument("--config", type=Path, default=Path("configs/registration.yaml"))
    parser.add_argument("--data_dir", type=Path, default=Path("data/push"))
    parser.add_argument("--val_fraction", type=float, default=0.1, help="the training run's data.val_fraction")
    parser.add_argument("--seed", type=int, default=0, help="the training run's data.seed")
    parser.add_argument("--gaps", type=int, nargs="+", default=list(range(1, 9)))
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    parser.add_argument("--window", type=int, default=2, help="median window half width w")
    parser.add_argument("--max_trajectories", type=int, default=None)
    parser.add_argument("--moving_threshold", type=float, default=1.0)
    parser.add_argument("--max_static_pairs", type=int, default=100)
    parser.add_argument("--max_moving_pairs", type=int, default=100)
    parser.add_argument("--mil_upscale", type=int, default=4)
    parser.add_argument("--mil_box", type=int, default=10)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--throughput_steps", type=int, default=10, help="0 = skip the throughput measurement")
    parser.add_argument("--throughput_only", action="store_true")
    parser.add_argument("--json", type=Path, default=None, help="also write the results here")
    parser.add_argument(
        "--reuse",
        type=Path,
        default=None,
        help="a --json of an earlier run on the same pairs (same data and pair options): take the "
        "methods it has from there instead of recomputing them (the trackers are slow on a shared CPU)",
    )
    args = parser.parse_args()
    if args.throughput_steps < 0:
        parser.error(f"--throughput_steps must be >= 0, got {args.throughput_steps}")
    if args.throughput_only and args.throughput_steps == 0:
        parser.error("--throughput_only needs --throughput_steps >= 1")

    torch.set_num_threads(args.threads)
    cv2.setNumThreads(args.threads)
    print(f"torch threads: {torch.get_num_threads()} (set with --threads; the CPU is shared)")
    results: dict = {}
    if args.throughput_steps:
        tp = throughput(args.config, args.throughput_steps)
        results["throughput"] = tp
        print(
            f"training throughput ({args.config}): {tp['seconds_per_step']:.3f} s/step, "
            f"{tp['pairs_per_second']:.1f} pairs/s ({tp['pairs_per_step']} pairs/step, both directions, "
            f"{tp['image_size'][0]}x{tp['image_size'][1]}, {tp['parameters']} parameters); "
            f"max_steps={tp['config_max_steps']} -> about {tp['projected_train_minutes']:.1f} min of model time"
        )
    if not args.throughput_only:
        reused = json.loads(args.reuse.read_text())["accuracy"] if args.reuse else None
        methods = [m for m in args.methods if reused is None or m == "identity" or m not in reused["methods"]]
        uses_net = any(m.startswith("network") for m in methods)
        if uses_net and args.checkpoint is None:
            parser.error("--checkpoint is required to evaluate the network")
        network = load_registration_network(args.checkpoint) if uses_net else None
        t0 = time.perf_counter()
        trajectories = load_heldout(args.data_dir, args.val_fraction, args.seed, args.max_trajectories)
        print(f"{len(trajectories)} held-out trajectories from {args.data_dir} ({time.perf_counter() - t0:.1f} s)")
        report = evaluate_registration(
            trajectories,
            network,
            gaps=args.gaps,
            methods=methods,
            window=args.window,
            moving_threshold=args.moving_threshold,
            max_static_pairs_per_gap=args.max_static_pairs,
            max_moving_pairs_per_gap=args.max_moving_pairs,
            mil_box_size=args.mil_box,
            mil_upscale=args.mil_upscale,
        )
        if reused is not None:
            _merge(report, reused, [m for m in args.methods if m not in methods])
        print(format_report(report))
        results["accuracy"] = report.as_dict()
        baselines = [m for m in report.methods if not m.startswith("network")]
        for net in (m for m in report.methods if m.startswith("network")):
            better = [
                g
                for g in report.gaps
                if g >= 4
                and all(
                    report.moving_error[net][g] < report.moving_error[m][g]
                    for m in baselines
                    if not math.isnan(report.moving_error[m][g])
                )
            ]
            print(f"{net} better than every baseline on moving pairs for h >= 4 at h = {better}")
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=2, default=float))


if __name__ == "__main__":
    main()
