r"""How well could the registration tracker's sources be fused? Scored offline on a row's real frames.

Replays each recorded episode of a finished registration row (its task results' ``actions``)
in the simulator and runs the row's registration tracker on every frame, as
``replay_trackers.py`` does. At every replanning step it keeps each source's estimate (start
and goal references, each with the searches of ``search_centre``), its lambda (eq. 4), the
simulator's true pixels and the calibrated cameras, and scores ways of fusing them, against
the truth (px, mean over views and designated pixels):

* ``view``: the tracker's own estimate: each view's lambda-weighted mean over its sources;
* ``plane``: those per-view estimates made one world point on the designated point's
  horizontal plane (its height triangulated from the two designated pixels at the start;
  ``envs.cameras.plane_point_fit``), reprojected into every view;
* ``plane_weighted``: the same with each view weighted by its sources' summed lambda;
* ``best_source``: an oracle that takes, per view and pixel, the source nearest the truth (a
  bound on what any pick of one source could do);
* ``start_reference`` / ``goal_reference``: the paper's two sources alone (the reference
  search around each reference's own pixel).

It also reports the fused estimate's signed error along the push direction (from the true
pixel toward its goal; positive: the tracker puts the block nearer its goal than it is) and,
per episode, ``plane_weighted`` − ``view`` with a Wilcoxon signed-rank test. All split by the
true distance to the goal (the 5 cm success radius, 9 cm). The actions stay the recorded ones,
so this measures tracking, not what a better tracker would have made the robot do.

    python benchmarks/view_fusion_offline.py --config configs/benchmark/push_cpu.yaml \
        configs/benchmark/overlays/search_both.yaml \
        --row outputs/benchmark/push_cpu_seed3_half:registration_approach_half \
        --registration_checkpoint runs/registration/tensorboard/version_0/checkpoints/last.ckpt \
        --output benchmarks/results/view_fusion_seed3_half_s50.json
"""

from __future__ import annotations

import sys

import numpy as np
import torch

from vf_lightning.envs.cameras import triangulate
from vf_lightning.evaluation import benchmark as bm
from vf_lightning.evaluation import replay_cli
from vf_lightning.planning.trackers import TrackEstimate, fused_pixels, plane_reprojection

VARIANTS = ("view", "plane", "plane_weighted", "best_source", "start_reference", "goal_reference")
#: true goal distance bins (m): inside the success radius, near it, farther
DISTANCE_BINS = ((0.0, 0.05), (0.05, 0.09), (0.09, float("inf")))


def split_sources(pixels: np.ndarray, weights: np.ndarray, num_pixels: int) -> tuple[np.ndarray, np.ndarray]:
    """``pixels [V, R * P, 2]`` and ``weights [V, R * P]`` (source-major, as
    :class:`~vf_lightning.planning.trackers.TrackEstimate`) -> ``[V, R, P, 2]``, ``[V, R, P]``."""
    v, n, _ = pixels.shape
    if n % num_pixels or weights.shape != (v, n):
        raise ValueError(f"pixels [V, R*P, 2] = {pixels.shape} and weights {weights.shape} do not hold P={num_pixels} pixels per source")
    r = n // num_pixels
    return pixels.reshape(v, r, num_pixels, 2), weights.reshape(v, r, num_pixels)


def view_fused(sources: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """``[V, P, 2]``: each view's lambda-weighted mean over its sources (the tracker's estimate,
    :func:`~vf_lightning.planning.trackers.fused_pixels`)."""
    v, r, p, _ = sources.shape
    estimate = TrackEstimate(torch.as_tensor(sources).reshape(v, r * p, 2), None, torch.as_tensor(weights).reshape(v, r * p))
    return fused_pixels(estimate, p).double().numpy()


def plane_fused(per_view: np.ndarray, matrices: np.ndarray, heights: np.ndarray, view_weights: np.ndarray | None = None) -> np.ndarray:
    """``[V, P, 2]``: the per-view estimates ``per_view [V, P, 2]`` made one point of each
    designated pixel's plane and reprojected, as ``RegistrationTracker(plane_fusion=True)`` does
    (:func:`~vf_lightning.planning.trackers.plane_reprojection`; ``view_weights [V, P]``, ``None``:
    equally)."""
    weights = None if view_weights is None else torch.as_tensor(view_weights, dtype=torch.float64)
    return plane_reprojection(torch.as_tensor(per_view, dtype=torch.float64), matrices, heights, weights).numpy()


def best_source(sources: np.ndarray, true: np.ndarray) -> np.ndarray:
    """``[V, P, 2]``: per view and pixel, the source nearest the truth (an oracle pick)."""
    d = np.linalg.norm(sources - true[:, None], axis=-1)  # [V, R, P]
    pick = d.argmin(1)  # [V, P]
    v, p = np.meshgrid(np.arange(sources.shape[0]), np.arange(sources.shape[2]), indexing="ij")
    return sources[v, pick, p]


def error(estimate: np.ndarray, true: np.ndarray) -> float:
    """Mean over views and pixels of the distance (px)."""
    return float(np.linalg.norm(estimate - true, axis=-1).mean())


def along_goal(estimate: np.ndarray, true: np.ndarray, goal: np.ndarray) -> float:
    """Mean signed error (px) along the unit vector from each true pixel to its goal (0 where
    the pixel is at its goal): positive puts the block nearer its goal than it is."""
    toward = goal - true
    norm = np.linalg.norm(toward, axis=-1, keepdims=True)
    unit = np.where(norm > 1e-6, toward / np.maximum(norm, 1e-6), 0.0)
    return float(((estimate - true) * unit).sum(-1).mean())


def score_point(pixels, weights, true, goal, matrices, heights) -> dict[str, float]:
    """Every variant's error (px) and the tracker's along-goal error at one replan."""
    true, goal = np.asarray(true, dtype=np.float64), np.asarray(goal, dtype=np.float64)
    sources, lam = split_sources(np.asarray(pixels, dtype=np.float64), np.asarray(weights, dtype=np.float64), true.shape[1])
    view = view_fused(sources, lam)
    out = {
        "view": error(view, true),
        "plane": error(plane_fused(view, matrices, heights), true),
        "plane_weighted": error(plane_fused(view, matrices, heights, lam.sum(1)), true),
        "best_source": error(best_source(sources, true), true),
        "start_reference": error(sources[:, 0], true),
        "goal_reference": error(sources[:, min(1, sources.shape[1] - 1)], true),
        "along_goal": along_goal(view, true, goal),
    }
    return out


def replay_task(cfg: bm.BenchmarkConfig, result: dict, registration) -> dict:
    """One task: the scores of every replan after the first, with its true goal distance."""
    from vf_lightning.planning.trackers import GroundTruthTracker, RegistrationTracker

    env, task, obs = bm.replay_start(cfg, result)
    reg = cfg.registration
    tracker = RegistrationTracker(registration, reg.use_start, reg.use_goal, search_centre=reg.search_centre, centre_step=reg.centre_step)
    goal_pixels = torch.as_tensor(task.goal_pixels, dtype=torch.float32)
    designated = torch.as_tensor(task.designated_pixels, dtype=torch.float32)
    if not (reg.use_start and reg.use_goal):
        raise ValueError("view_fusion_offline needs the start and goal references (registration.use_start and use_goal)")
    estimate = tracker.reset(obs, designated, goal_pixels, bm.goal_images_of(task))
    truth = GroundTruthTracker(list(task.designated_objects))
    true = truth.reset(obs, designated, goal_pixels).pixels
    matrices = np.asarray(obs.camera_matrices, dtype=np.float64)
    if matrices.shape[0] < 2:
        raise ValueError(f"view_fusion_offline needs two or more views; the suite renders {matrices.shape[0]}")
    heights = np.array([triangulate(designated[:, k].numpy(), matrices)[2] for k in range(designated.shape[1])])
    points = []
    for step, action in enumerate(np.asarray(result["actions"], dtype=np.float64)):
        if step % cfg.planner.replan_every == 0 and step > 0:
            points.append({"step": step, "distance": float(task.evaluate(env)["distance"]),
                           **score_point(estimate.pixels.numpy(), estimate.weights.numpy(), true.numpy(), goal_pixels.numpy(), matrices, heights)})
        obs = bm.observation_of(env, env.step(action))
        estimate = tracker.update(obs, None, None)
        true = truth.update(obs, None, None).pixels
    env.close()
    return {"task_index": int(result["task_index"]), "success": bool(result["success"]), "points": points}


def summarize(tasks: list[dict]) -> dict:
    """Per distance bin (and all): each variant's median / mean / p90 / share > 3 px, the
    along-goal error's mean, and the per-episode ``plane_weighted`` − ``view`` difference."""
    from scipy.stats import wilcoxon

    bins = {"all": (0.0, float("inf")), **{f"{lo:g}-{hi:g} m": (lo, hi) for lo, hi in DISTANCE_BINS}}
    out = {}
    for label, (lo, hi) in bins.items():
        rows = [q for t in tasks for q in t["points"] if lo <= q["distance"] < hi]
        if not rows:
            continue
        entry = {"replans": len(rows)}
        for name in VARIANTS:
            e = np.array([q[name] for q in rows])
            entry[name] = {"median": float(np.median(e)), "mean": float(e.mean()), "p90": float(np.percentile(e, 90)), "above_3px": float(np.mean(e > 3))}
        entry["along_goal_mean"] = float(np.mean([q["along_goal"] for q in rows]))
        diffs = [np.mean([q["plane_weighted"] - q["view"] for q in t["points"] if lo <= q["distance"] < hi])
                 for t in tasks if any(lo <= q["distance"] < hi for q in t["points"])]
        d = np.array(diffs)
        nonzero = d[np.abs(d) > 1e-12]
        entry["episodes"] = int(d.size)
        entry["plane_weighted_minus_view"] = {
            "mean": float(d.mean()), "se": float(d.std(ddof=1) / np.sqrt(d.size)) if d.size > 1 else float("nan"),
            "better": int((d < 0).sum()), "worse": int((d > 0).sum()),
            "wilcoxon_p": float(wilcoxon(nonzero).pvalue) if nonzero.size >= 2 else float("nan"),
        }
        out[label] = entry
    return out


def markdown(summary: dict) -> str:
    lines = ["| true distance | replans | " + " | ".join(f"{v} median / mean" for v in VARIANTS) + " | along-goal error (px) | episodes: plane_weighted − view (px) |",
             "|---|---|" + "---|" * (len(VARIANTS) + 2)]
    for label, s in summary.items():
        d = s["plane_weighted_minus_view"]
        lines.append(f"| {label} | {s['replans']} | " + " | ".join(f"{s[v]['median']:.2f} / {s[v]['mean']:.2f}" for v in VARIANTS)
                     + f" | {s['along_goal_mean']:+.2f} | {d['mean']:+.3f} ± {d['se']:.3f} ({d['better']} better, {d['worse']} worse; p {d['wilcoxon_p']:.2g}) |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = replay_cli.replay_parser(__doc__.split("\n\n")[0], output_help="write per-task scores and the summary as JSON here", num_threads=True)
    p.add_argument("--registration_checkpoint", required=True, help="registration .ckpt")
    args = p.parse_args(argv)
    try:
        cfg, results = replay_cli.load_row(args)
        registration = bm.registration_model(cfg, args.registration_checkpoint)
        tasks = [replay_task(cfg, results[i], registration) for i in sorted(results)]
    except (ValueError, FileNotFoundError) as exc:
        p.error(str(exc))
    summary = summarize(tasks)
    print(markdown(summary))
    replay_cli.write_output(args, argv, summary, tasks)
    return 0


if __name__ == "__main__":
    sys.exit(main())
