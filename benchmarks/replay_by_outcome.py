r"""Split a replay probe (``bench_cost_ranking.py --replay``) by what another row did on each task.

The probe walks e.g. the simulator oracle's successful episodes and ranks the oracle's next
actions among the samples. This groups its probes by the outcome class
(``evaluation.benchmark.task_outcome``: success, untouched, wrong way, short) that a learned
row reached on the same task, and by whether the replayed plan pushes the block toward the
goal (more than ``--push_px``) or moves nothing (under ``--still_px``). Reads JSON only; no
model runs.

    python benchmarks/replay_by_outcome.py --probes benchmarks/results/replay_oracle_dna2600_s25.json \
        --row benchmarks/results/closed_loop_dna_s22.json:dna_ground_truth_registration
    python benchmarks/replay_by_outcome.py --probes P.json --row outputs/benchmark/push_cpu_s25_dna2600:ground_truth_registration

``--row`` is ``OUTPUT_DIR:ROW`` (an ``evaluate`` folder) or ``FILE.json:KEY`` (a saved
``{"tasks": {KEY: [task results]}}`` file from ``benchmarks/results``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from vf_lightning.evaluation import paired
from vf_lightning.evaluation.benchmark import task_outcome

OUTCOMES = ("success", "untouched", "wrong_way", "short")


def load_outcomes(spec: str, tolerance: float = 0.01) -> dict[int, str]:
    """``OUTPUT_DIR:ROW`` or ``FILE.json:KEY`` -> outcome class per task index."""
    results = paired.load_spec(spec, "--row (or FILE.json:KEY)")
    return {i: task_outcome(r, tolerance) for i, r in results.items()}


def group_stats(probes: list[dict[str, Any]]) -> dict[str, float]:
    """Mean reference rank (and median), elite share and progress over ``probes``."""
    def values(key: str) -> np.ndarray:
        return np.asarray([p[key] for p in probes], dtype=np.float64)

    if not probes:
        return {"probes": 0.0, "tasks": 0.0}
    rank = values("reference_model_rank")
    return {
        "probes": float(len(probes)),
        "tasks": float(len({p["task_index"] for p in probes})),
        "model_rank": float(rank.mean()),
        "model_rank_median": float(np.median(rank)),
        "true_rank": float(values("reference_true_rank").mean()),
        "model_elite": float(values("reference_model_elite").mean()),
        "progress_model": float(values("reference_progress_model").mean()),
        "progress_true": float(values("reference_progress_true").mean()),
    }


def split(probes: list[dict[str, Any]], outcomes: dict[int, str], push_px: float = 1.0, still_px: float = 0.2) -> dict[str, dict[str, float]]:
    """The groups of the table: all pushing / still probes, and pushing ones per outcome class
    (with each task's first pushing probe for the untouched and solved tasks)."""
    missing = sorted({p["task_index"] for p in probes} - set(outcomes))
    if missing:
        raise ValueError(f"the row has no result for the probed tasks {missing}")
    if probes and "reference_model_rank" not in probes[0]:
        raise ValueError("the probes have no reference scores: run bench_cost_ranking.py with --replay")
    pushing = [p for p in probes if p["reference_progress_true"] > push_px]
    out = {
        "all": group_stats(probes),
        "pushing": group_stats(pushing),
        "still": group_stats([p for p in probes if abs(p["reference_progress_true"]) < still_px]),
    }
    for cls in OUTCOMES:
        mine = [p for p in pushing if outcomes[p["task_index"]] == cls]
        out[f"pushing/{cls}"] = group_stats(mine)
        firsts: dict[int, dict[str, Any]] = {}
        for p in sorted(mine, key=lambda p: p["step"]):
            firsts.setdefault(p["task_index"], p)
        out[f"first_push/{cls}"] = group_stats(list(firsts.values()))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--probes", required=True, help="bench_cost_ranking.py --replay output (JSON); its first checkpoint, or one saved entry")
    ap.add_argument("--row", required=True, help="OUTPUT_DIR:ROW or FILE.json:KEY: the row whose outcome classes group the tasks")
    ap.add_argument("--push_px", type=float, default=1.0, help="the replayed plan pushes when it moves the pixel more than this toward the goal")
    ap.add_argument("--still_px", type=float, default=0.2, help="... and moves nothing under this")
    ap.add_argument("--output", default=None, help="write the groups as JSON here")
    args = ap.parse_args(argv)
    try:
        data = json.loads(Path(args.probes).read_text())
        entry = data[0] if isinstance(data, list) else data
        groups = split(entry["probes"], load_outcomes(args.row), args.push_px, args.still_px)
    except (ValueError, FileNotFoundError, KeyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print("| probes | n (tasks) | model rank of the replayed plan (median) | in the model's elites | progress toward the goal, model / true (px) |")
    print("|---|---|---|---|---|")
    for name, g in groups.items():
        if g["probes"]:
            print(f"| {name} | {g['probes']:.0f} ({g['tasks']:.0f}) | {g['model_rank']:.2f} ({g['model_rank_median']:.2f}) | {100 * g['model_elite']:.0f} % | {g['progress_model']:+.2f} / {g['progress_true']:+.2f} |")
    if args.output:
        Path(args.output).write_text(json.dumps(groups, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
