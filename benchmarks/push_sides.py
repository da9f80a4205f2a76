r"""Which side of the block the gripper was on when a push moved the block, in a finished row.

Replays each recorded episode (the task results' ``actions``) in the simulator, nothing learned,
and cuts it into the row's replanning windows (``planner.replan_every`` steps). For each window
it records how far the designated object's distance to its goal changed (m; positive: away from
the goal) and where the gripper was at the window's start along the line from the object to
its goal (m; positive: on the goal side, between the block and its goal or past it). A block
pushed from its goal side moves away from the goal, so this separates the wrong-way pushes a
tracker or a cost could prevent from those the model predicted wrong.

It reports, for the windows in which the object moved more than ``--min_move`` away from its
goal and for those in which it moved as far toward it, how many there were and how many began
with the gripper on the goal side (``side > 0``), per row and per task.

It also reports the *still* windows: those that began with the object outside its task's
success radius and in which it moved less than ``--still_move``. For each it records how far
the gripper was from the push point (``--push_offset`` behind the object on the line away from
its goal, as ``ApproachCost``'s ``offset_px``), how far it travelled, and how much nearer the
push point it ended (the gain; a gripper going straight there at full speed gains what it
travels). A low gain per distance travelled is an approach that is put off or wanders.

    python benchmarks/push_sides.py --config configs/benchmark/push_cpu.yaml configs/benchmark/overlays/search_both.yaml \
        --row outputs/benchmark/push_cpu_seed3_half:registration_approach_half --output benchmarks/results/push_sides_s51.json
"""

from __future__ import annotations

import sys

import numpy as np

from vf_lightning.evaluation import benchmark as bm
from vf_lightning.evaluation import replay_cli


def window_moves(blocks: np.ndarray, grippers: np.ndarray, goal: np.ndarray, every: int, push_offset: float = 0.05) -> list[dict]:
    """``blocks`` and ``grippers`` ``[T + 1, 2]`` (x, y before each step and after the last),
    ``goal`` ``[2]``: per window of ``every`` steps, its first step, the block's distance to the
    goal at its start (m) and the change of it (m, + away), how far the block moved (m), the
    gripper's position along the block-to-goal unit vector at the window's start (m, + on the
    goal side; 0 with the block at its goal), the gripper's distance at the start to the push
    point ``push_offset`` behind the block (m; the block itself when at its goal), its travel
    over the window and its gain on that push point (start distance - end distance, m)."""
    if every < 1:
        raise ValueError(f"every must be a whole number of steps >= 1, got {every!r}")
    out = []
    for s in range(0, len(blocks) - 1, every):
        e = min(s + every, len(blocks) - 1)
        toward = goal - blocks[s]
        d0, d1 = float(np.linalg.norm(toward)), float(np.linalg.norm(goal - blocks[e]))
        unit = toward / d0 if d0 > 1e-9 else np.zeros(2)
        push = blocks[s] - push_offset * unit
        gap = float(np.linalg.norm(grippers[s] - push))
        out.append({"step": s, "distance": d0, "change": d1 - d0, "moved": float(np.linalg.norm(blocks[e] - blocks[s])),
                    "side": float(np.dot(grippers[s] - blocks[s], unit)), "gap": gap,
                    "travel": float(np.linalg.norm(grippers[e] - grippers[s])), "gain": gap - float(np.linalg.norm(grippers[e] - push))})
    return out


def replay_task(cfg: bm.BenchmarkConfig, result: dict, push_offset: float = 0.05) -> dict:
    """One recorded episode: its windows (:func:`window_moves`) for the first designated point
    (the one whose goal the task scores), its distance at the start and its success radius (m)."""
    env, task, _ = bm.replay_start(cfg, result)
    try:
        goal = np.asarray(task.goal_positions, dtype=np.float64)[0, :2]
        blocks, grippers = [], []

        def record():
            blocks.append(np.asarray(env.ground_truth().point_positions, dtype=np.float64)[0, :2].copy())
            grippers.append(np.asarray(env.physics.gripper_state(), dtype=np.float64)[:2].copy())

        record()
        for action in np.asarray(result["actions"], dtype=np.float64):
            env.step(action)
            record()
    finally:
        env.close()
    return {"task_index": int(result["task_index"]), "success": bool(result["success"]), "outcome": bm.task_outcome(result),
            "initial_distance": float(np.linalg.norm(goal - blocks[0])), "threshold": float(task.threshold),
            "windows": window_moves(np.stack(blocks), np.stack(grippers), goal, cfg.planner.replan_every, push_offset)}


def summarize(tasks: list[dict], min_move: float, still_move: float = 0.005) -> dict:
    """Counts over every task's windows that moved the block more than ``min_move`` (m) away
    from / toward its goal: how many, and how many began with the gripper on the goal side;
    and the still windows (begun outside the task's success radius, the block moved less than
    ``still_move`` m): their share of the windows begun outside it, and the gripper's mean
    distance to the push point at their start, travel and gain (m), and gain per travel."""
    def count(sign: float) -> dict:
        moved = [(t["task_index"], w) for t in tasks for w in t["windows"] if sign * w["change"] > min_move]
        front = [(i, w) for i, w in moved if w["side"] > 0]
        return {"windows": len(moved), "goal_side": len(front), "tasks": sorted({i for i, _ in moved}),
                "goal_side_tasks": sorted({i for i, _ in front})}

    outside = [w for t in tasks for w in t["windows"] if w["distance"] > t["threshold"]]
    still = [w for w in outside if w["moved"] < still_move]
    travel = sum(w["travel"] for w in still)
    still_summary = {"windows": len(still), "outside": len(outside), "still_move": still_move,
                     **{f"mean_{k}": float(np.mean([w[k] for w in still])) if still else float("nan") for k in ("gap", "travel", "gain")},
                     "gain_per_travel": sum(w["gain"] for w in still) / travel if travel > 0 else float("nan")}
    return {"episodes": len(tasks), "min_move": min_move, "away": count(1.0), "toward": count(-1.0), "still": still_summary,
            "outcomes": {o: sum(t["outcome"] == o for t in tasks) for o in bm.OUTCOMES}}


def markdown(summary: dict) -> str:
    lines = ["| the block moved | windows | begun with the gripper on its goal side | tasks | of them on the goal side |", "|---|---|---|---|---|"]
    for key, label in (("away", "away from its goal"), ("toward", "toward its goal")):
        c = summary[key]
        lines.append(f"| {label} (> {100 * summary['min_move']:g} cm) | {c['windows']} | {c['goal_side']} | {len(c['tasks'])} | {len(c['goal_side_tasks'])} |")
    st = summary["still"]
    share = 100 * st["windows"] / st["outside"] if st["outside"] else float("nan")
    lines += ["", "| still windows (block outside its radius, moved < "
              f"{100 * st['still_move']:g} cm) | of the windows begun outside | gripper to push point (cm) | travel (cm) | gain (cm) | gain / travel |",
              "|---|---|---|---|---|---|",
              f"| {st['windows']} | {st['outside']} ({share:.0f} %) | {100 * st['mean_gap']:.1f} | {100 * st['mean_travel']:.1f} | "
              f"{100 * st['mean_gain']:.1f} | {st['gain_per_travel']:.2f} |"]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = replay_cli.replay_parser(__doc__.split("\n\n")[0], output_help="write the per-task windows and the summary as JSON here")
    p.add_argument("--min_move", type=float, default=0.01, help="m: a window counts as a push when the block's distance to its goal changed by more")
    p.add_argument("--still_move", type=float, default=0.005, help="m: a window is still when the block moved less")
    p.add_argument("--push_offset", type=float, default=0.05,
                   help="m: the push point's distance behind the block, away from its goal (0.05: ApproachCost's offset_px 4 in the first camera)")
    args = p.parse_args(argv)
    try:
        for name in ("min_move", "still_move", "push_offset"):
            value = getattr(args, name)
            if not (np.isfinite(value) and (value > 0 or (name == "push_offset" and value == 0))):
                raise ValueError(f"--{name} must be a {'non-negative' if name == 'push_offset' else 'positive'} distance (m), got {value}")
        cfg, results = replay_cli.load_row(args)
    except (ValueError, FileNotFoundError) as exc:
        p.error(str(exc))
    tasks = [replay_task(cfg, results[i], args.push_offset) for i in sorted(results)]
    summary = summarize(tasks, args.min_move, args.still_move)
    print(markdown(summary))
    replay_cli.write_output(args, argv, summary, tasks)
    return 0


if __name__ == "__main__":
    sys.exit(main())
