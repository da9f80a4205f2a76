"""How well can the UnFlow objective itself locate moved objects? (issue 6 diagnostic)

The registration network is trained to minimise :class:`~vf_lightning.models.registration.UnFlowLoss`.
This script removes the network: for held-out moving pairs ``(I_t, I_{t+h})`` it optimises a
free per-pixel flow field in both directions directly on that loss (Adam from zero flow), then
locates the ground-truth object point with :func:`~vf_lightning.models.registration.locate`
exactly as the evaluation does. The result is what the loss can give on these pairs when
optimised per pair; a network trained on the same loss amortises that optimisation and
normally does no better. If this number is above the OpenCV tracker's error on the same kind
of pairs, more training steps alone cannot meet the issue's target: the loss (or the data)
has to change.

It also reports the loss at zero flow and at a "ground-truth disk" flow (zero except the true
displacement within 3 px of the object point), i.e. how much the loss rewards the correct
object motion at all.

Run::

    python benchmarks/bench_registration_objective.py --gap 4 --pairs 24
    python benchmarks/bench_registration_objective.py --gap 4 --smoothness 0.1 1.0 --census_radius 2 3
    python benchmarks/bench_registration_objective.py --gap 4 --coarse_to_fine 4   # 1/8 res first
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from pathlib import Path

import numpy as np
import torch

from vf_lightning.evaluation.registration_eval import collect_pairs, load_heldout, locate_sequential
from vf_lightning.models.registration import UnFlowLoss, locate


def _pair_images(trajectories, pairs, index: np.ndarray, gap: int) -> tuple[torch.Tensor, torch.Tensor]:
    def image(k: int, offset: int) -> torch.Tensor:
        traj = trajectories[pairs.trajectory[k]]
        return torch.as_tensor(traj.images[pairs.start[k] + offset, pairs.view[k]]).permute(2, 0, 1).float() / 255.0

    first = torch.stack([image(k, 0) for k in index])
    second = torch.stack([image(k, gap) for k in index])
    return first, second


def free_flow_optimum(
    first, second, loss: UnFlowLoss, iterations: int, lr: float, stages: list[UnFlowLoss] | None = None
) -> tuple[torch.Tensor, float]:
    """Adam on per-pixel flows ``F_{a<-b}``, ``F_{b<-a}`` from zero; returns ``F_{a<-b}`` and the final loss.

    With ``stages`` (coarse-to-fine), the iterations are split evenly over those losses and
    then ``loss`` itself, in order; the returned loss value is always ``loss``'s.
    """
    n, _, h, w = first.shape
    flow_ab = torch.zeros(n, 2, h, w, requires_grad=True)
    flow_ba = torch.zeros(n, 2, h, w, requires_grad=True)
    opt = torch.optim.Adam([flow_ab, flow_ba], lr=lr)
    schedule = [*(stages or []), loss]
    for k, stage in enumerate(schedule):
        steps = iterations // len(schedule) + (1 if k < iterations % len(schedule) else 0)
        for _ in range(steps):
            terms = stage(first, second, flow_ab, flow_ba)
            opt.zero_grad()
            terms["loss"].backward()
            opt.step()
    with torch.no_grad():
        value = float(loss(first, second, flow_ab, flow_ba)["loss"])
    return flow_ab.detach(), value


def coarse_to_fine_stages(levels: int, **loss_kwargs) -> list[UnFlowLoss]:
    """Losses on pyramid levels ``>= k`` only (equal weights), for ``k = levels-1 .. 1``."""
    return [UnFlowLoss(scales=[0.0] * k + [1.0] * (levels - k), **loss_kwargs) for k in range(levels - 1, 0, -1)]


def disk_flows(reference: torch.Tensor, target: torch.Tensor, h: int, w: int, radius: float = 3.0):
    """Zero flow except the true displacement within ``radius`` px of the object (both directions)."""
    rows, cols = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")

    def disk(points: torch.Tensor) -> torch.Tensor:
        return (((rows - points[:, 0, None, None]) ** 2 + (cols - points[:, 1, None, None]) ** 2) <= radius**2).float()

    shift = (target - reference)[:, :, None, None]
    return disk(reference)[:, None] * shift, -disk(target)[:, None] * shift


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data_dir", type=Path, default=Path("data/push"))
    p.add_argument("--val_fraction", type=float, default=0.1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max_trajectories", type=int, default=60)
    p.add_argument("--gap", type=int, default=4)
    p.add_argument("--pairs", type=int, default=24, help="moving pairs optimised (first ones found)")
    p.add_argument("--smoothness", type=float, nargs="+", default=[1.0])
    p.add_argument("--census_radius", type=int, nargs="+", default=[2])
    p.add_argument("--census_weight", type=float, default=1.0)
    p.add_argument("--scales", type=float, nargs="+", default=[1.0, 0.5, 0.25])
    p.add_argument("--iterations", type=int, default=400)
    p.add_argument("--lr", type=float, default=0.1)
    p.add_argument("--windows", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument(
        "--coarse_to_fine",
        type=int,
        default=0,
        help="pyramid levels of a coarse-to-fine schedule before the loss itself (0: off; 4: 1/8 res first)",
    )
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--no_mil", action="store_true", help="skip the OpenCV MIL tracker on the same pairs")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args()
    if args.pairs < 1 or args.iterations < 1 or args.gap < 1:
        p.error(f"need --pairs, --iterations and --gap >= 1; got {args.pairs}, {args.iterations}, {args.gap}")
    torch.set_num_threads(args.threads)

    trajectories = load_heldout(args.data_dir, args.val_fraction, args.seed, args.max_trajectories)
    pairs = collect_pairs(trajectories, args.gap, max_static_pairs=0)
    index = np.nonzero(pairs.moving)[0][: args.pairs]
    if len(index) == 0:
        raise SystemExit(f"no moving pair at gap {args.gap} in {len(trajectories)} held-out trajectories")
    first, second = _pair_images(trajectories, pairs, index, args.gap)
    reference = torch.as_tensor(pairs.reference_points[index], dtype=torch.float32)
    target = torch.as_tensor(pairs.target_points[index], dtype=torch.float32)
    identity = float((reference - target).norm(dim=-1).mean())
    mil = float("nan")
    if not args.no_mil:  # the paper's baseline on the same pairs, sequential through t..t+h
        found = locate_sequential(trajectories, pairs.subset(index), "mil", {})
        mil = float(np.linalg.norm(found - pairs.target_points[index], axis=-1).mean())
    print(
        f"{len(index)} moving pairs at h={args.gap} from {len(trajectories)} held-out trajectories; "
        f"identity error {identity:.2f} px, OpenCV MIL {mil:.2f} px"
    )

    results = {"gap": args.gap, "pairs": int(len(index)), "identity_error": identity, "mil_error": mil, "settings": []}
    for smooth, radius in itertools.product(args.smoothness, args.census_radius):
        kwargs = {"smoothness_weight": smooth, "census_weight": args.census_weight, "census_radius": radius}
        loss = UnFlowLoss(scales=args.scales, **kwargs)
        stages = coarse_to_fine_stages(args.coarse_to_fine, **kwargs) if args.coarse_to_fine > 1 else None
        zero = torch.zeros(len(index), 2, *first.shape[-2:])
        gt_ab, gt_ba = disk_flows(reference, target, *first.shape[-2:])
        with torch.no_grad():
            at_zero = float(loss(first, second, zero, zero)["loss"])
            at_disk = float(loss(first, second, gt_ab, gt_ba)["loss"])
        t0 = time.perf_counter()
        flow, final = free_flow_optimum(first, second, loss, args.iterations, args.lr, stages)
        errors = {w: float((locate(reference[:, None], flow, window=w)[:, 0] - target).norm(dim=-1).mean()) for w in args.windows}
        row = {
            "smoothness_weight": smooth,
            "census_radius": radius,
            "coarse_to_fine_levels": args.coarse_to_fine,
            "loss_zero_flow": at_zero,
            "loss_gt_disk_flow": at_disk,
            "loss_free_flow_optimum": final,
            "locate_error": errors,
            "seconds": time.perf_counter() - t0,
        }
        results["settings"].append(row)
        errs = ", ".join(f"w={w}: {e:.2f}" for w, e in errors.items())
        print(
            f"smoothness {smooth} census r={radius}: loss zero {at_zero:.4f} / GT disk {at_disk:.4f} / "
            f"optimum {final:.4f}; locate error at the optimum {errs} px (identity {identity:.2f}, MIL {mil:.2f})",
            flush=True,
        )
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
