r"""Registration-tracker variants on the real frames of a finished benchmark row.

Replays each recorded episode (the task results' ``actions``) in the simulator and, at every
replanning step, asks several registration trackers where the designated pixels are, against
the simulator's ground truth. The frames are the row's own, so the variants see exactly the
states the controller met (including its wrong-way pushes); the actions stay the recorded
ones, so this measures tracking, not what a better tracker would have made the robot do.

Per variant it reports, over the replans after the first:

* ``fused``: the error (px) of the lambda-weighted mean position over the sources (eq. 4);
* ``weighted``: the lambda-weighted mean of the sources' errors, what the registration cost
  effectively sees (it weighs each source's distance to the goal by lambda);
* ``mean``: the unweighted mean over sources (the ``tracker_error`` that rows record);
* the share of replans with a fused error above 3 and 6 px, and the tasks whose fused error
  ever exceeds 6 px ("lost");
* the fused error split by the designated object's rotation since the start (the search is
  over translations; both references show the start yaw);
* the same fused error split by the row's outcome class (``evaluation.benchmark.task_outcome``),
  and, for each wrong-way task, the largest fused error *before the turn*: over the replans
  before the first one at which the object was ``--outcome_tolerance`` further from the goal
  than at the start. A small number there says the track was right when the push went wrong
  (the model's or the planner's failure); a large one, that the tracker misled the planner.

The row may be an ``evaluate`` output folder (``DIR:ROW``) or a row archive of
``benchmarks/archive_rows.py`` (``FILE.json:LABEL``), so archived rows replay on a fresh machine.

    python benchmarks/replay_trackers.py --config configs/benchmark/push_cpu.yaml \
        --row outputs/benchmark/push_cpu_s26:registration \
        --registration_checkpoint outputs/registration_s26_2000.ckpt \
        --variants reference tracked both --output benchmarks/results/replay_trackers_s27.json

Each variant also records its own update time (``update_seconds`` per task,
``seconds_per_update`` in the summary: the tracker alone, without the simulator step or its
render), the tracking cost a closed-loop row pays at every step.
"""

from __future__ import annotations

import sys
import time

import numpy as np
import torch

from vf_lightning.evaluation import benchmark as bm
from vf_lightning.evaluation import replay_cli
from vf_lightning.planning.trackers import SEARCH_CENTRES, fused_pixels


def parse_variant(spec: str) -> tuple[str, int | None, bool, bool]:
    """``"both/1"`` -> ``("both", 1, False, False)``; ``"tracked"`` -> ``("tracked", None, False,
    False)`` (the config's step); a ``+yaw`` suffix (``"both+yaw"``) turns the references by the
    ``--yaw_hypotheses`` (``RegistrationTracker(yaw_hypotheses=...)``): ``("both", None, True,
    False)``; a ``+plane`` suffix fuses the views on the block's plane
    (``RegistrationTracker(plane_fusion=True)``): ``"both+plane"`` -> ``("both", None, False, True)``."""
    base, *suffixes = spec.split("+")
    centre, sep, step = base.partition("/")
    if centre not in SEARCH_CENTRES or (sep and not (step.isdigit() and int(step) >= 1)) \
            or not set(suffixes) <= {"yaw", "plane"} or len(set(suffixes)) != len(suffixes):
        raise ValueError(f"--variants {spec!r}: expected one of {SEARCH_CENTRES}, optionally with /STEP (a whole number of "
                         "pixels >= 1), optionally with +yaw and/or +plane")
    return centre, int(step) if sep else None, "yaw" in suffixes, "plane" in suffixes


def errors_of(estimate, true_pixels: torch.Tensor) -> dict[str, float]:
    """``fused``, ``weighted`` and ``mean`` errors (px) of a registration estimate ``[V, R * P, 2]``
    against the true ``[V, P, 2]`` pixels (see the module docstring)."""
    v, p, _ = true_pixels.shape
    pixels = estimate.pixels.float().reshape(v, -1, p, 2)  # [V, R, P, 2]
    w = estimate.weights.float().reshape(v, -1, p)
    w = w / w.sum(dim=1, keepdim=True).clamp_min(1e-12)  # lambda over the sources of each pixel
    fused = fused_pixels(estimate, p)
    each = (pixels - true_pixels.float().unsqueeze(1)).norm(dim=-1)  # [V, R, P]
    return {
        "fused": float((fused - true_pixels.float()).norm(dim=-1).mean()),
        "weighted": float((w * each).sum(1).mean()),
        "mean": float(each.mean()),
    }


def picked_yaw(tracker) -> dict[str, float]:
    """``{"yaw_deg": ...}``: the turn a yaw-hypothesis tracker picked for the first designated
    pixel at its last estimate (nothing for the other trackers)."""
    return {"yaw_deg": float(tracker.yaw[0])} if tracker.yaw is not None else {}


def first_turn(points: list[dict], tolerance: float) -> int | None:
    """Index of the first replan at which the distance to the goal exceeds the start's by more
    than ``tolerance`` (m), or ``None``."""
    start = points[0]["distance"]
    return next((k for k, q in enumerate(points) if q["distance"] > start + tolerance), None)


def replay_task(cfg: bm.BenchmarkConfig, result: dict, registration, variants: list[str], tolerance: float = 0.01,
                yaw_hypotheses: list[float] | None = None, yaw_prior_px: float = 0.2, yaw_window_deg: float | None = None) -> dict:
    """One task: each variant's errors at every replanning step of the recorded episode, the
    row's outcome class and, for a wrong-way task, the replan of the turn (:func:`first_turn`)."""
    from vf_lightning.planning.trackers import GroundTruthTracker, RegistrationTracker

    env, task, obs = bm.replay_start(cfg, result)
    objects = list(task.designated_objects)
    goal_images = bm.goal_images_of(task)
    goal_pixels = torch.as_tensor(task.goal_pixels, dtype=torch.float32)
    designated = torch.as_tensor(task.designated_pixels, dtype=torch.float32)
    reg = cfg.registration
    trackers = {}
    for name in variants:
        centre, step, turned, plane = parse_variant(name)
        trackers[name] = RegistrationTracker(registration, reg.use_start, reg.use_goal, search_centre=centre, centre_step=step or reg.centre_step,
                                             yaw_hypotheses=yaw_hypotheses if turned else None, yaw_prior_px=yaw_prior_px,
                                             yaw_window_deg=yaw_window_deg if turned else None, plane_fusion=plane)
    estimates = {name: t.reset(obs, designated, goal_pixels, goal_images) for name, t in trackers.items()}
    truth = GroundTruthTracker(objects)
    true_pixels = truth.reset(obs, designated, goal_pixels).pixels
    points = []
    seconds = dict.fromkeys(trackers, 0.0)  # each tracker's own update time (not the simulator's step or render)
    actions = np.asarray(result["actions"], dtype=np.float64)
    yaw0 = np.asarray(obs.ground_truth.object_yaws, dtype=np.float64)[objects]  # the references show these yaws
    for step, action in enumerate(actions):
        if step % cfg.planner.replan_every == 0:
            points.append({"step": step, "distance": float(task.evaluate(env)["distance"]),
                           "rotation_deg": bm.rotation_since(obs.ground_truth.object_yaws, objects, yaw0),
                           "signed_rotation_deg": bm.signed_rotation_since(obs.ground_truth.object_yaws, objects, yaw0),
                           **{name: {**errors_of(e, true_pixels), **picked_yaw(trackers[name])} for name, e in estimates.items()}})
        obs = bm.observation_of(env, env.step(action))
        for name, t in trackers.items():
            began = time.perf_counter()
            estimates[name] = t.update(obs, None, None)
            seconds[name] += time.perf_counter() - began
        true_pixels = truth.update(obs, None, None).pixels
    env.close()
    outcome = bm.task_outcome(result, tolerance)
    turn = first_turn(points, tolerance) if outcome == "wrong_way" else None
    return {"task_index": int(result["task_index"]), "success": bool(result["success"]), "outcome": outcome, "turn": turn, "points": points,
            "updates": len(actions), "update_seconds": seconds}


def summarize(tasks: list[dict], variants: list[str]) -> dict:
    """Per variant: median / mean / 90th percentile of each error over the replans after the
    first, the share above 3 and 6 px (fused), and the tasks that ever exceed 6 px."""
    out = {}
    for name in variants:
        rows = [q[name] for t in tasks for q in t["points"][1:]]
        fused = np.array([r["fused"] for r in rows])
        stats = {
            kind: {"median": float(np.median(v)), "mean": float(np.mean(v)), "p90": float(np.percentile(v, 90))}
            for kind, v in ((k, np.array([r[k] for r in rows])) for k in ("fused", "weighted", "mean"))
        }
        lost = [t["task_index"] for t in tasks if max(q[name]["fused"] for q in t["points"][1:]) > 6.0]
        by_outcome = {}
        for outcome in bm.OUTCOMES:
            f = np.array([q[name]["fused"] for t in tasks if t["outcome"] == outcome for q in t["points"][1:]])
            if f.size:
                by_outcome[outcome] = {"tasks": sum(t["outcome"] == outcome for t in tasks), "replans": int(f.size),
                                       "mean": float(f.mean()), "p90": float(np.percentile(f, 90)), "above_3px": float(np.mean(f > 3.0))}
        before_turn = {  # the replans before the turn (the first, at step 0, is exact by definition)
            t["task_index"]: max((q[name]["fused"] for q in t["points"][1:t["turn"]]), default=0.0)
            for t in tasks if t["outcome"] == "wrong_way" and t["turn"] is not None
        }
        binned: dict[str, list[float]] = {}
        for q in (q for t in tasks for q in t["points"][1:] if "rotation_deg" in q):
            binned.setdefault(bm.rotation_bin(q["rotation_deg"]), []).append(q[name]["fused"])
        by_rotation = {}
        for span in bm.ROTATION_BIN_LABELS:
            if span in binned:
                f = np.array(binned[span])
                by_rotation[span] = {"replans": int(f.size), "mean": float(f.mean()), "median": float(np.median(f)), "above_3px": float(np.mean(f > 3.0))}
        timed = [t for t in tasks if "update_seconds" in t]  # files written before session 44 hold no times
        updates = sum(t["updates"] for t in timed)
        per_update = sum(t["update_seconds"][name] for t in timed) / updates if updates else None
        out[name] = {**stats, "replans": len(rows), "seconds_per_update": per_update, "above_3px": float(np.mean(fused > 3.0)), "above_6px": float(np.mean(fused > 6.0)),
                     "lost_tasks": lost, "by_outcome": by_outcome, "wrong_way_max_before_turn": before_turn, "by_rotation_deg": by_rotation}
    return out


def markdown(summary: dict) -> str:
    lines = [
        "| search_centre | fused error (px) median / mean / p90 | lambda-weighted error median / mean | unweighted mean | replans > 3 px | > 6 px | tasks ever > 6 px "
        "| tracker s / update |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, s in summary.items():
        f, w, m = s["fused"], s["weighted"], s["mean"]
        t = s.get("seconds_per_update")
        lines.append(
            f"| {name} | {f['median']:.2f} / {f['mean']:.2f} / {f['p90']:.2f} | {w['median']:.2f} / {w['mean']:.2f} | {m['mean']:.2f} "
            f"| {100 * s['above_3px']:.1f} % | {100 * s['above_6px']:.1f} % | {len(s['lost_tasks'])} {s['lost_tasks']} | {'-' if t is None else f'{t:.3f}'} |"
        )
    lines += ["", "| search_centre | outcome | tasks | fused error mean / p90 (px) | replans > 3 px |", "|---|---|---|---|---|"]
    for name, s in summary.items():
        for outcome, o in s["by_outcome"].items():
            lines.append(f"| {name} | {outcome} | {o['tasks']} | {o['mean']:.2f} / {o['p90']:.2f} | {100 * o['above_3px']:.1f} % |")
    lines += ["", "| search_centre | object's rotation since the start (deg) | replans | fused error median / mean (px) | replans > 3 px |", "|---|---|---|---|---|"]
    for name, s in summary.items():
        for span, o in s.get("by_rotation_deg", {}).items():
            lines.append(f"| {name} | {span} | {o['replans']} | {o['median']:.2f} / {o['mean']:.2f} | {100 * o['above_3px']:.1f} % |")
    for name, s in summary.items():
        turns = s["wrong_way_max_before_turn"]
        if turns:
            lines.append(f"\n{name}, wrong-way tasks, largest fused error before the turn (px): "
                         + ", ".join(f"task {i}: {e:.2f}" for i, e in turns.items()))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = replay_cli.replay_parser(__doc__.split("\n\n")[0], output_help="write per-task errors and the summary as JSON here", num_threads=True)
    p.add_argument("--registration_checkpoint", required=True, help="registration .ckpt")
    p.add_argument("--variants", nargs="+", default=list(SEARCH_CENTRES),
                   help=f"search_centre values, of {SEARCH_CENTRES}, each optionally with /STEP for its centre_step (e.g. both/1), +yaw "
                        "(the references turned) and +plane (the views fused on the plane: both+plane)")
    p.add_argument("--outcome_tolerance", type=float, default=0.01,
                   help="m: the outcome classes' tolerance (evaluation.benchmark.task_outcome), also the turn's")
    p.add_argument("--yaw_hypotheses", type=float, nargs="+", default=[float(a) for a in range(-60, 61, 10)],
                   help="degrees: the turns of the references (start and goal) that the +yaw variants try")
    p.add_argument("--yaw_prior_px", type=float, default=0.2, help="px per 10 degrees: the +yaw variants' prior on a change of pick")
    p.add_argument("--yaw_window_deg", type=float, default=None,
                   help="degrees: the +yaw variants register only the hypotheses this close to their previous pick (default: all)")
    args = p.parse_args(argv)
    try:
        for v in args.variants:
            parse_variant(v)
        if not (np.isfinite(args.outcome_tolerance) and args.outcome_tolerance > 0):
            raise ValueError(f"--outcome_tolerance must be a positive distance (m), got {args.outcome_tolerance}")
        cfg, results = replay_cli.load_row(args)
        registration = bm.registration_model(cfg, args.registration_checkpoint)
    except (ValueError, FileNotFoundError) as exc:
        p.error(str(exc))
    try:
        tasks = [replay_task(cfg, results[i], registration, args.variants, args.outcome_tolerance, args.yaw_hypotheses, args.yaw_prior_px,
                              args.yaw_window_deg)
                 for i in sorted(results)]
    except ValueError as exc:
        p.error(str(exc))
    summary = summarize(tasks, args.variants)
    print(markdown(summary))
    replay_cli.write_output(args, argv, summary, tasks)
    return 0


if __name__ == "__main__":
    sys.exit(main())
