"""Does the video predictor predict pushes? Designated-pixel propagation on held-out pushes.

Planning with the pixel-distance cost only works when the predictor moves a designated
pixel's distribution together with the object it sits on. PSNR says little about that: the
pushed block covers ~20 of 3072 pixels. This benchmark measures it directly on held-out play
windows in which an object moves (simulator ground truth):

* the designated pixel is the moved object's reference point at the last context frame, in
  every view; the predictor rolls the 13 future frames out with the *recorded* actions,
  carrying a one-hot distribution at that pixel (exactly the planner's predictor
  propagation);
* at every predicted frame, the error of the distribution's expected pixel to the object's
  true pixel, against the ``static`` baseline (the pixel does not move: what a predictor that
  never predicts contact gives);
* the ``motion captured``: the predicted displacement projected on the true one, over the
  true displacement's length, at the last frame (1 = the push predicted in full, 0 = none);
* the ``action effect``: the mean absolute change of the predicted frames when the recorded
  future actions are replaced by zeros, over the mean absolute change of the real frames
  from the last context frame (0 = the predictor ignores its actions; a model that moves the
  gripper as commanded is well above 0).

Uses the validation trajectories of ``PlayDataModule`` (same data set, split and seed as
training), so nothing here was trained on. Run::

    python benchmarks/bench_sna_propagation.py --checkpoint outputs/sna/checkpoints/last.ckpt
    python benchmarks/bench_sna_propagation.py --checkpoint A.ckpt --checkpoint B.ckpt   # compare
"""

from __future__ import annotations

import argparse
import json
import time

import h5py
import numpy as np
import torch

from vf_lightning.data.datamodule import PlayDataModule
from vf_lightning.data.store import read_trajectory
from vf_lightning.models.video_prediction import load_predictor
from vf_lightning.planning.pixels import distribution_mean, points_to_distributions


def moving_windows(dm: PlayDataModule, min_motion: float, max_windows: int) -> list[dict[str, np.ndarray]]:
    """Held-out windows whose most-moved object travels ``>= min_motion`` m after the context.

    One window per validation trajectory (the start with the largest motion), each a dict of
    ``images [T, V, H, W, 3]``, ``actions [T-1, A]``, ``pixels [T, V, 2]`` of the moved object,
    ``visible [T, V]``.
    """
    window, ctx = dm.sequence_length, dm.context_frames
    out = []
    for shard, key, length in dm.val_trajectories:
        with h5py.File(dm.data_dir / shard, "r") as fh:
            group = fh[key]
            positions = group["ground_truth/object_positions"][:]  # [T, N, 3]
            best, best_start, best_obj = 0.0, None, None
            for s in range(length - window + 1):
                disp = np.linalg.norm(positions[s + window - 1, :, :2] - positions[s + ctx - 1, :, :2], axis=-1)
                if disp.max() > best:
                    best, best_start, best_obj = float(disp.max()), s, int(disp.argmax())
            if best < min_motion:
                continue
            data = read_trajectory(group, best_start, best_start + window, views=dm.view_indices, ground_truth=True)
        gt = data["ground_truth"]
        out.append(
            {
                "images": np.asarray(data["images"]),
                "actions": np.asarray(data["actions"], dtype=np.float32),
                "pixels": np.asarray(gt["object_pixels"])[:, best_obj][:, dm.view_indices],
                "visible": np.asarray(gt["object_visible"])[:, best_obj][:, dm.view_indices],
                "motion_m": best,
            }
        )
        if len(out) >= max_windows:
            break
    return out


@torch.inference_mode()
def evaluate(checkpoint: str, windows: list[dict[str, np.ndarray]], context_frames: int, batch: int) -> dict:
    net = load_predictor(checkpoint, "cpu")
    if net.context_frames != context_frames:
        raise ValueError(f"{checkpoint} has context_frames={net.context_frames}, the data windows {context_frames}")
    errors, static_errors, captured, effect, change = [], [], [], [], []
    t0 = time.process_time()
    for i in range(0, len(windows), batch):
        chunk = windows[i : i + batch]
        images = torch.from_numpy(np.stack([w["images"] for w in chunk])).permute(0, 1, 2, 5, 3, 4).float() / 255
        actions = torch.from_numpy(np.stack([w["actions"] for w in chunk]))
        pixels = torch.from_numpy(np.stack([w["pixels"] for w in chunk])).float()  # [B, T, V, 2]
        visible = torch.from_numpy(np.stack([w["visible"] for w in chunk]))  # [B, T, V]
        b, _, v, _, h, wd = images.shape
        start = pixels[:, context_frames - 1]  # [B, V, 2]
        pd = points_to_distributions(start[:, :, None], h, wd)  # [B, V, 1, H, W]
        out = net.rollout(
            images[:, :context_frames],
            None,
            actions[:, context_frames - 1 :],
            pd,
            context_actions=actions[:, : context_frames - 1],
        )
        still = net.rollout(
            images[:, :context_frames],
            None,
            torch.zeros_like(actions[:, context_frames - 1 :]),
            None,
            context_actions=actions[:, : context_frames - 1],
        )
        effect.append((out.images - still.images).abs().mean().item())
        change.append((images[:, context_frames:] - images[:, context_frames - 1 : context_frames]).abs().mean().item())
        pred = distribution_mean(out.pixel_distributions[:, :, :, 0])  # [B, H, V, 2]
        true = pixels[:, context_frames:]  # [B, H, V, 2]
        vis = visible[:, context_frames:].float()
        err = (pred - true).norm(dim=-1)
        static = (start[:, None] - true).norm(dim=-1)
        errors.append((err * vis).sum(dim=(0, 2)) / vis.sum(dim=(0, 2)).clamp_min(1))
        static_errors.append((static * vis).sum(dim=(0, 2)) / vis.sum(dim=(0, 2)).clamp_min(1))
        d_true = true[:, -1] - start  # [B, V, 2]
        d_pred = pred[:, -1] - start
        length = d_true.norm(dim=-1)
        keep = (length > 1.0) & visible[:, -1]
        captured.append(((d_pred * d_true).sum(-1) / length.clamp_min(1e-6) ** 2)[keep])
    err = torch.stack(errors).mean(0)
    static = torch.stack(static_errors).mean(0)
    cap = torch.cat(captured)
    return {
        "checkpoint": checkpoint,
        "windows": len(windows),
        "error_px_per_step": [round(x, 3) for x in err.tolist()],
        "static_px_per_step": [round(x, 3) for x in static.tolist()],
        "error_px_mean": round(err.mean().item(), 3),
        "static_px_mean": round(static.mean().item(), 3),
        "motion_captured_median": round(cap.median().item(), 3) if cap.numel() else float("nan"),
        "motion_captured_mean": round(cap.mean().item(), 3) if cap.numel() else float("nan"),
        "action_effect": round(float(np.mean(effect)) / float(np.mean(change)), 3),
        "cpu_s": round(time.process_time() - t0, 1),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", action="append", required=True, help="VideoPredictionModule .ckpt (repeatable)")
    p.add_argument("--data_dir", default="data/push")
    p.add_argument("--min_motion", type=float, default=0.02, help="object travel after the context (m)")
    p.add_argument("--max_windows", type=int, default=60)
    p.add_argument("--batch", type=int, default=20)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--json", default=None, help="also write the results here")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    dm = PlayDataModule(data_dir=args.data_dir, context_frames=2, horizon=13, num_workers=0, verify_checksums=False)
    dm.setup()
    windows = moving_windows(dm, args.min_motion, args.max_windows)
    if not windows:
        raise SystemExit(f"no held-out window in {args.data_dir} moves an object >= {args.min_motion} m")
    print(f"{len(windows)} held-out windows, object travel {np.mean([w['motion_m'] for w in windows]) * 100:.1f} cm on average")
    results = [evaluate(c, windows, dm.context_frames, args.batch) for c in args.checkpoint]
    print("| checkpoint | error (px) | static (px) | error at step 13 | static at step 13 | motion captured (median) | action effect |")
    print("|---|---|---|---|---|---|---|")
    for r in results:
        print(
            f"| {r['checkpoint']} | {r['error_px_mean']} | {r['static_px_mean']} | {r['error_px_per_step'][-1]} | "
            f"{r['static_px_per_step'][-1]} | {r['motion_captured_median']} | {r['action_effect']} |"
        )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=1)


if __name__ == "__main__":
    main()
