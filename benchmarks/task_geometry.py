r"""Outcome of each row's tasks against where the gripper starts (push suites).

For every task of a suite, rebuilds the start scene and measures the gripper's distance to
the designated block's outline and which side of the block it is on
(`vf_lightning.envs.tasks.push_start_geometry`: goal-side cosine +1 = between the block and
its goal, where a push moves the block away from the goal). Then counts each row's finished
tasks (`outputs/.../tasks/ROW/*.json`) by outcome (`evaluation.benchmark.task_outcome`) on
each side. Seconds of simulator time; no model runs.

For each wrong-way task it also reports the onset: the replan whose executed actions first
took the block more than the outcome tolerance further from the goal, and what that replan
promised, ``(median cost - plan cost) / |median cost|`` of its first CEM iteration (near 0:
a tie broken by noise; large: the model was confident in the push that went wrong).

    python benchmarks/task_geometry.py --config configs/benchmark/push_cpu.yaml \
        --output_dir outputs/benchmark/push_cpu_s17_icem --rows registration,predictor_propagation \
        --output benchmarks/results/task_geometry_s18.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

import vf_lightning  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from vf_lightning.evaluation import benchmark as bm
from vf_lightning.evaluation import paired


def geometry(cfg: bm.BenchmarkConfig, tasks: list[int]) -> dict[int, dict[str, float]]:
    from vf_lightning.envs import tasks as env_tasks

    out = {}
    for i in tasks:
        env, task = bm.build_task(cfg, i)
        try:
            out[i] = env_tasks.push_start_geometry(env, task)
        finally:
            env.close()
    return out


def outcomes(results: dict[int, dict], tolerance: float) -> dict[int, str]:
    return {i: bm.task_outcome(result, tolerance) for i, result in results.items()}


def wrong_way_onset(result: dict, tolerance: float) -> dict[str, float] | None:
    """``{"step", "promised"}`` of the replan after which the goal distance first grew by more
    than ``tolerance`` (m) between consecutive replans (or to the end); ``None`` if it never did
    or the trace lacks the costs."""
    trace = result.get("trace") or []
    distances = [float(e["distance"]) for e in trace] + [float(result["final_distance"])]
    for k in range(len(trace)):
        if distances[k + 1] > distances[k] + tolerance:
            entry = trace[k]
            if "best_cost" not in entry or "median_cost" not in entry or not entry["median_cost"]:
                return None
            promised = (float(entry["median_cost"]) - float(entry["best_cost"])) / abs(float(entry["median_cost"]))
            return {"step": float(entry["step"]), "promised": promised}
    return None


def onsets(results: dict[int, dict], tolerance: float) -> dict[int, dict[str, float]]:
    found = {}
    for i, result in results.items():
        onset = wrong_way_onset(result, tolerance) if bm.task_outcome(result, tolerance) == "wrong_way" else None
        if onset is not None:
            found[i] = onset
    return found


def table(geo: dict[int, dict[str, float]], per_row: dict[str, dict[int, str]]) -> str:
    sides = (("goal side (cos > 0)", lambda c: c > 0), ("behind (cos <= 0)", lambda c: c <= 0))
    lines = [
        "| row | start | tasks | " + " | ".join(bm.OUTCOMES) + " | median gripper gap (cm) |",
        "|---|---|---|" + "---|" * len(bm.OUTCOMES) + "---|",
    ]
    for row, found in per_row.items():
        for label, keep in sides:
            idx = [i for i in found if i in geo and keep(geo[i]["goal_side_cosine"])]
            counts = [sum(found[i] == k for i in idx) for k in bm.OUTCOMES]
            gap = f"{100 * np.median([geo[i]['gripper_gap'] for i in idx]):.1f}" if idx else "–"
            lines.append(f"| {row} | {label} | {len(idx)} | " + " | ".join(map(str, counts)) + f" | {gap} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", required=True, help="benchmark YAML (the suite and env of the run)")
    ap.add_argument("--output_dir", required=True, help="the evaluate run's output_dir")
    ap.add_argument("--rows", required=True, help="comma-separated row names")
    ap.add_argument("--tasks", default=None, help="task range, e.g. 0:50 (default: the whole suite)")
    ap.add_argument("--output", default=None, help="write per-task geometry and outcomes as JSON here")
    args = ap.parse_args(argv)
    cfg, _ = bm.parse_config(["--config", args.config])
    tasks = bm.parse_task_range(args.tasks, bm.num_tasks(cfg.suite))
    try:
        loaded = {row.strip(): paired.load_row(Path(args.output_dir), row.strip()) for row in args.rows.split(",")}
    except (FileNotFoundError, ValueError) as exc:
        ap.error(str(exc))
    tol = cfg.suite.outcome_tolerance
    per_row = {row: outcomes(results, tol) for row, results in loaded.items()}
    geo = geometry(cfg, tasks)
    print(table(geo, per_row))
    per_row_onsets = {row: onsets(results, tol) for row, results in loaded.items()}
    for row, found in per_row_onsets.items():
        if found:
            promised = [o["promised"] for o in found.values()]
            print(
                f"{row}: {len(found)} wrong-way onsets; promised improvement median {np.median(promised):.2f} "
                f"(min {min(promised):.2f}, max {max(promised):.2f}); onset step median {np.median([o['step'] for o in found.values()]):.0f}"
            )
    if args.output:
        records = [
            {
                "task_index": i,
                **geo[i],
                **{row: found.get(i) for row, found in per_row.items()},
                **{f"{row}_wrong_way_onset": found[i] for row, found in per_row_onsets.items() if i in found},
            }
            for i in tasks
        ]
        Path(args.output).parent.mkdir(parents=True, exist_ok=True)
        Path(args.output).write_text(json.dumps(records, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
