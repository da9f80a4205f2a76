"""Open loop on held-out play windows: does the predictor move what the action moves?

Session 11's diagnostic (benchmarks/planning_results.md). For a trained
``VideoPredictionModule`` checkpoint it unrolls fixed 15-frame windows (2 context frames,
13 predicted, both views) open loop and reports, over the windows in which the point moves
by more than 1 px:

* **objects**: a designated pixel advected from each object's true pixel in the last context
  frame, as the planner's. Its mean error over the predicted frames against the simulator's
  object pixel, next to the error of a pixel that never moves (ratio < 1: better than static).
  The same is also computed on as many *training* trajectories (``--train_too``): if training and
  held-out ratios agree, the model underfits rather than overfits.
* **gripper**: the same for a pixel started on the fingertip (``gripper_track``); plus the
  correlation, across windows, of its predicted and true displacement at the last frame
  (mean removed: 1 = it knows where each action takes the gripper, 0 = it does not).
* **still objects**: for an object that stays within 1 px all window, how far the predicted
  pixel drifts from it (mean over the predicted frames, and at the last), over all still
  objects and split by whether the true fingertip came within ``--near_px`` of it in that view
  (the gripper passed over it: occluded it, or touched it without moving it). This is the
  paper's SNA-vs-DNA question (Table 1): does the pixel survive an occlusion?
* **gripper in the images**: the centroid of the dark grey (gripper) pixels of the front view,
  predicted against real, at predicted frames 2, 3, 7 and 14: the correlation of their
  displacements with the true fingertip's. On real frames this centroid follows the fingertip
  with correlation 0.95, so it reads where the predicted images put the gripper.

``--png`` writes real (top) and predicted (bottom) front-view frames 1, 2, 3, 5, 7 and 10 of the
first 4 windows.

    python benchmarks/bench_open_loop.py --checkpoint outputs/sna_s9b_3500.ckpt [--windows 80] [--train_too] [--png out.png]
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from vf_lightning.data.datamodule import PlayDataModule, PlayWindowDataset
from vf_lightning.models.video_prediction import VideoPredictionModule
from vf_lightning.planning.pixels import distribution_mean

FRAMES = (2, 3, 7, 14)


def correlation(x: np.ndarray, y: np.ndarray) -> float:
    """Pearson correlation of two ``[N, 2]`` displacement sets, each with its mean removed."""
    x, y = x - x.mean(0), y - y.mean(0)
    den = np.sqrt((x**2).sum() * (y**2).sum())
    return float((x * y).sum() / den) if den > 0 else float("nan")


def gripper_centroid(image: torch.Tensor) -> torch.Tensor | None:
    """``(row, col)`` centroid of the grey, dark pixels of ``image [3, H, W]`` (the gripper)."""
    hi, lo = image.max(0).values, image.min(0).values
    dark = ((hi < 0.42) & (hi - lo < 0.06)).float()
    if dark.sum() < 2:
        return None
    rows = torch.arange(image.shape[1], dtype=torch.float32)[:, None]
    cols = torch.arange(image.shape[2], dtype=torch.float32)[None]
    return torch.stack(((dark * rows).sum() / dark.sum(), (dark * cols).sum() / dark.sum()))


def evaluate(module: VideoPredictionModule, dataset: PlayWindowDataset, windows: int, batch_size: int = 4,
             near_px: float = 4.0) -> dict:
    c = module.net.context_frames
    points: dict[str, list] = {"objects": [], "gripper": []}
    still: list = []
    centroids: list = []
    with torch.no_grad():
        for s in range(0, min(windows, len(dataset)), batch_size):
            items = [dataset[i] for i in range(s, min(s + batch_size, windows, len(dataset)))]
            batch = {k: torch.stack([it[k] for it in items]) for k in items[0]}
            images, actions, states = module._unpack(batch)
            objects = module._track_inputs(batch, images, required=True)
            gripper = module._gripper_inputs(batch, images, required=True)
            out, _ = module._predict_and_score(images, actions, states, objects, gripper=gripper, camera_matrices=module._camera_inputs(batch))
            pred = distribution_mean(out.pixel_distributions[:, c - 1 :].float())  # [B, T-c, V, P, 2]
            pixels = torch.cat((objects[0], gripper[0]), dim=3)
            visible = torch.cat((objects[1], gripper[1]), dim=3)
            true, start = pixels[:, c:], pixels[:, c - 1]
            n_obj = objects[0].shape[3]
            for i in range(pred.shape[0]):
                for v in range(pred.shape[2]):
                    for p in range(pred.shape[3]):
                        if not (visible[i, c - 1, v, p] and visible[i, -1, v, p]):
                            continue
                        t_disp = true[i, -1, v, p] - start[i, v, p]
                        if t_disp.norm() <= 1.0:
                            if p < n_obj and (true[i, :, v, p] - start[i, v, p]).norm(dim=-1).max() <= 1.0:
                                # A still object: how far its predicted pixel drifts, and whether
                                # the true fingertip came within near_px of it (passed over it,
                                # occluding it in this view, or touched it without moving it).
                                drift = (pred[i, :, v, p] - start[i, v, p]).norm(dim=-1)
                                tip_seen = visible[i, c:, v, n_obj].bool()
                                tip_gap = (true[i, :, v, n_obj] - start[i, v, p]).norm(dim=-1)[tip_seen]
                                near = bool(len(tip_gap) and tip_gap.min() <= near_px)
                                still.append((drift.mean().item(), drift[-1].item(), near))
                            continue
                        error = (pred[i, :, v, p] - true[i, :, v, p]).norm(dim=-1).mean().item()
                        static = (start[i, v, p][None] - true[i, :, v, p]).norm(dim=-1).mean().item()
                        p_disp = pred[i, -1, v, p] - start[i, v, p]
                        points["gripper" if p >= n_obj else "objects"].append((error, static, *t_disp.tolist(), *p_disp.tolist()))
                real0 = gripper_centroid(images[i, c - 1, 0])
                for f in FRAMES:
                    if f >= images.shape[1]:
                        continue
                    real, predicted = gripper_centroid(images[i, f, 0]), gripper_centroid(out.images[i, f - 1, 0].float().clamp(0, 1))
                    if real0 is None or real is None or predicted is None:
                        continue
                    tip = (gripper[0][i, f, 0, 0] - gripper[0][i, c - 1, 0, 0]).tolist()
                    centroids.append((f, *tip, *(real - real0).tolist(), *(predicted - real0).tolist()))
    report: dict = {}
    for name, rows in points.items():
        a = np.array(rows)
        if not len(a):
            continue
        t_disp, p_disp = a[:, 2:4], a[:, 4:6]
        report[name] = {
            "n": len(a),
            "error_px": float(a[:, 0].mean()),
            "static_px": float(a[:, 1].mean()),
            "ratio": float(a[:, 0].mean() / a[:, 1].mean()),
            "true_displacement_px": float(np.linalg.norm(t_disp, axis=1).mean()),
            "predicted_displacement_px": float(np.linalg.norm(p_disp, axis=1).mean()),
            "displacement_corr": correlation(p_disp, t_disp),
        }
    for name, pick in (("still_objects", None), ("still_objects_gripper_near", True), ("still_objects_gripper_away", False)):
        rows = [r for r in still if pick is None or r[2] == pick]
        if rows:
            a = np.array([r[:2] for r in rows])
            report[name] = {"n": len(rows), "mean_drift_px": float(a[:, 0].mean()), "final_drift_px": float(a[:, 1].mean()),
                            "near_px": near_px}
    a = np.array(centroids)
    report["gripper_in_images"] = {}
    for f in FRAMES:
        rows = a[a[:, 0] == f] if len(a) else a
        if not len(rows):
            continue
        tip, real, predicted = rows[:, 1:3], rows[:, 3:5], rows[:, 5:7]
        report["gripper_in_images"][f"frame_{f}"] = {
            "n": len(rows),
            "fingertip_displacement_px": float(np.linalg.norm(tip, axis=1).mean()),
            "corr_real_centroid_vs_fingertip": correlation(real, tip),
            "corr_predicted_centroid_vs_fingertip": correlation(predicted, tip),
            "predicted_centroid_displacement_px": float(np.linalg.norm(predicted, axis=1).mean()),
        }
    return report


def save_png(module: VideoPredictionModule, dataset: PlayWindowDataset, path: str) -> None:
    from PIL import Image

    items = [dataset[i] for i in range(4)]
    batch = {k: torch.stack([it[k] for it in items]) for k in items[0]}
    images, actions, states = module._unpack(batch)
    with torch.no_grad():
        out = module.net(images, actions, states, camera_matrices=module._camera_inputs(batch))
    rows = []
    for i in range(len(items)):
        real = [images[i, f, 0] for f in (1, 2, 3, 5, 7, 10)]
        pred = [images[i, 1, 0]] + [out.images[i, f - 1, 0].float().clamp(0, 1) for f in (2, 3, 5, 7, 10)]
        rows.append(torch.cat([torch.cat(real, 2), torch.cat(pred, 2)], 1))
    grid = (torch.cat(rows, 1).permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
    Image.fromarray(np.kron(grid, np.ones((2, 2, 1), np.uint8))).save(path)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--data_dir", default="data/push")
    p.add_argument("--windows", type=int, default=80, help="held-out windows (and training windows with --train_too)")
    p.add_argument("--train_too", action="store_true", help="also score as many training trajectories (underfit or overfit?)")
    p.add_argument("--png", default=None)
    p.add_argument("--near_px", type=float, default=4.0,
                   help="a still object counts as passed over when the true fingertip comes this close (px) in a view")
    p.add_argument("--num_threads", type=int, default=1)
    p.add_argument("--output", default=None, help="write the report as JSON")
    args = p.parse_args()
    torch.set_num_threads(args.num_threads)
    module = VideoPredictionModule.load_from_checkpoint(args.checkpoint, map_location="cpu", weights_only=True).eval()
    dm = PlayDataModule(data_dir=args.data_dir, context_frames=module.net.context_frames, horizon=13, batch_size=4, num_workers=0,
                        object_tracks=True, gripper_track=True, seed=0)
    dm.setup("fit")
    common = dict(directory=dm.data_dir, window=dm.sequence_length, views=dm.view_indices, random_windows=False, seed=1,
                  object_tracks=True, gripper_track=True, camera_matrices=True)
    report = {"checkpoint": args.checkpoint, "held_out": evaluate(module, PlayWindowDataset(trajectories=dm.val_trajectories, **common), args.windows, near_px=args.near_px)}
    if args.train_too:
        rng = np.random.default_rng(0)
        picked = rng.choice(len(dm.train_trajectories), size=len(dm.val_trajectories), replace=False)
        train = PlayWindowDataset(trajectories=[dm.train_trajectories[i] for i in picked], **common)
        report["train"] = evaluate(module, train, args.windows, near_px=args.near_px)
    if args.png:
        save_png(module, PlayWindowDataset(trajectories=dm.val_trajectories, **common), args.png)
    print(json.dumps(report, indent=2))
    if args.output:
        with open(args.output, "w") as fh:
            json.dump(report, fh, indent=2)


if __name__ == "__main__":
    main()
