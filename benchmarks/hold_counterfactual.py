r"""What ``planner.hold_within_px`` would have made of a finished benchmark row, without replanning.

A controller with ``hold_within_px`` acts exactly as one without it until the first replanning
step at which its tracker puts the designated pixels within the tolerance of their goals
(:func:`vf_lightning.planning.mpc.tracked_goal_distance`); from then on it executes the rest
action, and the block, at rest, stays where it is. So the row's recorded episode (its task
results' ``actions``) says what the hold would have done: this script replays each episode in
the simulator, runs the tracker on every real frame (the registration network, or the
simulator's ground truth). At the first replanning step inside each tolerance it branches:
from that state it steps the rest action and asks the tracker again at every step, as the
held controller does (a hold ends beyond ``--release_ratio`` times the tolerance, as
``planner.hold_release_ratio``). Held to the end, the task's outcome is the state the branch ends in. If
the estimate leaves the tolerance, the controller would plan again and the replay cannot
follow: that task is "released", its outcome unknown, and the summary gives a range. Without
a hold the outcome is the recorded one. Outcomes use the
recorded trace's distances; the replay's own distances are compared with them
(``replay_divergence_m``): rows recorded before session 26 stored their actions to 6
decimals, which contacts amplify to millimetres over an episode, so a hold decided after the
replay diverged is approximate (the summary gives the largest divergence where a hold began).

    python benchmarks/hold_counterfactual.py --config configs/benchmark/push_cpu.yaml \
        --row outputs/benchmark/push_cpu_s26:registration --tracker registration \
        --registration_checkpoint outputs/registration_s26_2000.ckpt --hold_px 1 2 3 4 \
        --output benchmarks/results/hold_counterfactual_registration_s26.json

With ``--tracker predictor`` (predictor propagation, ``--checkpoint`` the row's predictor) the
model advects the designated pixel along the replayed episode from the same contexts the
controller gave it.
"""

from __future__ import annotations

import copy
import sys

import numpy as np
import torch

from vf_lightning.evaluation import benchmark as bm
from vf_lightning.evaluation import replay_cli

TRACKERS = ("ground_truth", "registration", "predictor")


def replay_task(cfg: bm.BenchmarkConfig, result: dict, tracker_name: str, registration, hold_px: list[float], predictor=None, release_ratio: float = 2.0) -> dict:
    """One task: the tracked goal distance (px) and true distance (m) at each replanning step.

    ``predictor`` (for ``tracker_name="predictor"``): the planning model; its propagation is
    fed the contexts the controller built (the last real frames and the executed actions).
    """
    from vf_lightning.planning.mpc import tracked_goal_distance
    from vf_lightning.planning.predictor import PlanningContext
    from vf_lightning.planning.trackers import GroundTruthTracker, build_tracker

    env, task, obs = bm.replay_start(cfg, result)
    index = int(result["task_index"])
    objects = list(task.designated_objects)
    options = bm.tracker_options(cfg, bm.RowConfig(tracker=tracker_name))
    tracker = build_tracker(tracker_name, predictor, registration, objects, **options)
    goal_images = bm.goal_images_of(task)
    goal_pixels = torch.as_tensor(task.goal_pixels, dtype=torch.float32)
    estimate = tracker.reset(obs, torch.as_tensor(task.designated_pixels, dtype=torch.float32), goal_pixels, goal_images)
    actions = np.asarray(result["actions"], dtype=np.float64)
    recorded = {int(e["step"]): float(e["distance"]) for e in result.get("trace", [])}
    recorded_error = {int(e["step"]): float(e["tracker_error"]) for e in result.get("trace", [])}
    truth = GroundTruthTracker(objects)
    true_pixels = truth.reset(obs, torch.as_tensor(task.designated_pixels, dtype=torch.float32), goal_pixels).pixels
    every = cfg.planner.replan_every
    points = []
    frames, states, executed = [obs.images.float()], [obs.state], []
    tc = int(getattr(predictor, "context_frames", 1))

    def context_of(frames, states, executed):  # as VisualMPC._context builds it before acting
        return PlanningContext.from_history(frames, states, executed, tc, actions.shape[1], None, objects, obs.camera_matrices) if predictor is not None else None

    def hold_branch(step: int, tol: float) -> dict:
        """From ``step`` on, the rest action while the tracker stays within ``tol`` (the held controller)."""
        saved = env.get_sim_state()
        held_tracker = copy.copy(tracker)  # trackers replace, never mutate, their state on update
        f, st, ex = list(frames), list(states), list(executed)
        rest = np.zeros(actions.shape[1])
        released = None
        for k in range(step, len(actions)):
            context = context_of(f, st, ex)
            o = bm.observation_of(env, env.step(rest))
            ex.append(torch.zeros(actions.shape[1]))
            f.append(o.images.float())
            st.append(o.state)
            if k + 1 < len(actions) and tracked_goal_distance(held_tracker.update(o, context, ex[-1].unsqueeze(0)), goal_pixels) > release_ratio * tol:
                released = k + 1  # the controller would plan again here: the replay cannot follow
                break
        scores = task.evaluate(env)
        env.set_sim_state(saved)
        return {"released_step": released, "held_final_distance": float(scores["distance"]), "held_success": bool(scores["success"])}

    branches: dict[str, dict] = {}
    for step, action in enumerate(actions):
        context = context_of(frames, states, executed)
        if step % every == 0:
            replayed = float(task.evaluate(env)["distance"])
            distance = recorded.get(step, replayed)
            tracked = tracked_goal_distance(estimate, goal_pixels)
            points.append({
                "step": step,
                "tracked_px": tracked,
                "distance": distance,
                "replay_divergence_m": abs(replayed - distance),
                # the tracker's error against the simulator, replayed and as the row recorded it
                "tracker_error": bm.tracker_error(estimate.pixels, true_pixels),
                "recorded_tracker_error": recorded_error.get(step, float("nan")),
                "success": bool(distance < task.threshold),
            })
            for tol in hold_px:
                if str(tol) not in branches and tracked <= tol:
                    branches[str(tol)] = {"step": step, **hold_branch(step, tol)}
        timestep = env.step(action)
        obs = bm.observation_of(env, timestep)
        executed.append(torch.as_tensor(action, dtype=torch.float32))
        frames.append(obs.images.float())
        states.append(obs.state)
        estimate = tracker.update(obs, context, executed[-1].unsqueeze(0))
        true_pixels = truth.update(obs, None, None).pixels
    final = float(task.evaluate(env)["distance"])
    env.close()
    # the trace records 0 at step 0 by definition (both are the task's pixel), so compare after it
    mismatch = [abs(q["tracker_error"] - q["recorded_tracker_error"]) for q in points[1:] if np.isfinite(q["recorded_tracker_error"])]
    out = {
        "task_index": index,
        "max_tracker_error_mismatch_px": max(mismatch, default=0.0),
        "success": bool(result["success"]),
        "final_distance": float(result["final_distance"]),
        "final_replay_divergence_m": abs(final - float(result["final_distance"])),
        "points": points,
        "hold": {},
    }
    for tol in hold_px:
        b = branches.get(str(tol))
        if b is None:
            out["hold"][str(tol)] = {"step": None, "released_step": None, "success": out["success"], "final_distance": out["final_distance"],
                                     "replay_divergence_m": out["final_replay_divergence_m"]}
            continue
        first = next(q for q in points if q["step"] == b["step"])
        released = b["released_step"] is not None
        out["hold"][str(tol)] = {
            "step": b["step"],
            "released_step": b["released_step"],
            # held to the end: the state the rest actions leave; released: unknown (None)
            "success": None if released else b["held_success"],
            "final_distance": None if released else b["held_final_distance"],
            "success_at_hold": first["success"],
            "replay_divergence_m": first["replay_divergence_m"],
        }
    return out


def summarize(tasks: list[dict], hold_px: list[float]) -> dict:
    """Per tolerance: successes with the hold (a range where a hold was released, since the
    replanned remainder is unknown), holds, and their outcomes against the row as run."""
    n = len(tasks)
    base = sum(t["success"] for t in tasks)
    rows = {"none": {"successes": base, "tasks": n, "max_tracker_error_mismatch_px": max(t["max_tracker_error_mismatch_px"] for t in tasks)}}
    for tol in hold_px:
        pairs = [(t, t["hold"][str(tol)]) for t in tasks]
        held = [(t, x) for t, x in pairs if x["step"] is not None]
        kept = [(t, x) for t, x in held if x["released_step"] is None]
        released = [(t, x) for t, x in held if x["released_step"] is not None]
        known = sum(x["success"] for _, x in pairs if x["step"] is None) + sum(x["success"] for _, x in kept)
        rows[str(tol)] = {
            "tasks": n,
            "successes_min": known,
            "successes_max": known + len(released),
            "held": len(held),
            "held_to_the_end": len(kept),
            "released": len(released),
            "held_inside_radius": sum(x["success_at_hold"] for _, x in held),
            "held_outside_radius": sum(not x["success_at_hold"] for _, x in held),
            "saved": sum(x["success"] and not t["success"] for t, x in kept),
            "lost": sum(t["success"] and not x["success"] for t, x in kept),
            "max_divergence_m_at_hold": max((x["replay_divergence_m"] for _, x in held), default=0.0),
        }
    return rows


def markdown(rows: dict) -> str:
    """The summary as a Markdown table, with the replay's largest tracker-error mismatch."""
    lines = [
        "| hold_within_px | success | held | held to the end | released (outcome unknown) | held inside / outside the radius | saved | lost | replay divergence at the hold (mm, max) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for tol, r in rows.items():
        n = r["tasks"]
        if tol == "none":
            s = r["successes"]
            lines.append(f"| none (as run) | {s}/{n} ({100 * s / n:.0f} %) | – | – | – | – | – | – | – |")
            continue
        lo, hi = r["successes_min"], r["successes_max"]
        success = f"{lo}/{n} ({100 * lo / n:.0f} %)" if lo == hi else f"{lo}-{hi}/{n} ({100 * lo / n:.0f}-{100 * hi / n:.0f} %)"
        lines.append(
            f"| {tol} | {success} | {r['held']} | {r['held_to_the_end']} | {r['released']} | {r['held_inside_radius']} / {r['held_outside_radius']} "
            f"| {r['saved']} | {r['lost']} | {1000 * r['max_divergence_m_at_hold']:.2f} |"
        )
    lines.append("")
    lines.append(f"Largest difference between the replayed and the recorded tracker error: {rows['none']['max_tracker_error_mismatch_px']:.3f} px.")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = replay_cli.replay_parser(__doc__.split("\n\n")[0], output_help="write per-task points and the summary as JSON here", num_threads=True)
    p.add_argument("--tracker", choices=TRACKERS, required=True, help="the tracker whose estimate decides the hold (the row's own)")
    p.add_argument("--registration_checkpoint", default=None, help="registration .ckpt (--tracker registration)")
    p.add_argument("--checkpoint", default=None, help="the row's predictor .ckpt (--tracker predictor; default: the config's predictor.checkpoint)")
    p.add_argument("--hold_px", type=float, nargs="+", default=[1.0, 2.0, 3.0, 4.0], help="tolerances (px at the images' size)")
    p.add_argument("--release_ratio", type=float, default=2.0, help="as planner.hold_release_ratio: a hold ends beyond this times the tolerance")
    args = p.parse_args(argv)
    try:
        if any(not t > 0 for t in args.hold_px):
            raise ValueError(f"--hold_px must all be > 0; got {args.hold_px}")
        if not args.release_ratio >= 1.0:
            raise ValueError(f"--release_ratio must be >= 1; got {args.release_ratio}")
        cfg, results = replay_cli.load_row(args)
        registration = None
        if args.tracker == "registration":
            if args.registration_checkpoint is None:
                raise ValueError("--tracker registration needs --registration_checkpoint")
            registration = bm.registration_model(cfg, args.registration_checkpoint)
        predictor = None
        if args.tracker == "predictor":
            from vf_lightning.planning.predictor import VideoPredictor

            pc = cfg.predictor
            checkpoint = args.checkpoint or pc.checkpoint
            if checkpoint is None:
                raise ValueError("--tracker predictor needs --checkpoint (or predictor.checkpoint in the config)")
            predictor = VideoPredictor.from_checkpoint(checkpoint, pc.class_path, pc.device, pc.chunk_size, precision=pc.precision, conv_backend=pc.conv_backend)
    except (ValueError, FileNotFoundError) as exc:
        p.error(str(exc))
    tasks = [replay_task(cfg, results[i], args.tracker, registration, args.hold_px, predictor, args.release_ratio) for i in sorted(results)]
    rows = summarize(tasks, args.hold_px)
    print(markdown(rows))
    replay_cli.write_output(args, argv, rows, tasks)
    return 0


if __name__ == "__main__":
    sys.exit(main())
