r"""Which cost term ranked CEM's samples, replan by replan, in a finished row (task JSONs only).

Rows whose cost reports its terms (``ApproachCost``: ``base``, ``pull``, ...) carry in each
replan's trace entry ``std_<term>`` (the term's standard deviation over the first iteration's
samples) and ``rho_<term>`` (its rank correlation with the total cost;
``vf_lightning.planning.predictor.term_statistics``). This splits the replans into

* *still*: the block outside its task's radius (``--radius``, m) and moving less than
  ``--still_move`` (m) by the next replan: the planner chose a plan that pushed nothing;
* *moving*: outside the radius and moving more;

and gives, per group, the median ``rho`` of every term, how often the pull ran against the
total (``rho_pull < 0``: samples nearer the push point ranked worse) and the median ratio of
the base's spread to the pull's.

    python benchmarks/cost_terms.py --row outputs/benchmark/push_cpu_seed3_noise:ground_truth_approach_noise_1px \
        --output benchmarks/results/cost_terms_seed3_noise_s52.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from vf_lightning.evaluation import paired


def replans(result: dict, radius: float, still_move: float) -> list[dict]:
    """The trace entries of one task result that carry term statistics, each with its group
    (``"still"``, ``"moving"`` or ``"inside"``, the block within ``radius`` of its goal)."""
    trace = result.get("trace") or []
    distances = [float(t["distance"]) for t in trace] + [float(result["final_distance"])]
    out = []
    for k, entry in enumerate(trace):
        if not any(key.startswith("rho_") for key in entry):
            continue
        if distances[k] <= radius:
            group = "inside"
        else:
            group = "still" if abs(distances[k + 1] - distances[k]) < still_move else "moving"
        out.append({"task_index": int(result["task_index"]), "step": int(entry["step"]), "group": group,
                    **{key: float(v) for key, v in entry.items() if key.startswith(("rho_", "std_"))}})
    return out


def summarize(entries: list[dict]) -> dict:
    """Per group: the number of replans, the median of each ``rho_<term>``, the share with
    ``rho_pull < 0`` and the median ``std_base / std_pull``."""
    out = {}
    for group in ("still", "moving", "inside"):
        rows = [e for e in entries if e["group"] == group]
        if not rows:
            out[group] = {"replans": 0}
            continue
        terms = sorted({k[4:] for e in rows for k in e if k.startswith("rho_")})
        summary: dict = {"replans": len(rows), **{f"median_rho_{t}": float(np.median([e[f"rho_{t}"] for e in rows if f"rho_{t}" in e])) for t in terms}}
        pulls = [e for e in rows if "rho_pull" in e and "std_pull" in e]
        if pulls:
            summary["pull_against_total"] = float(np.mean([e["rho_pull"] < 0 for e in pulls]))
            summary["median_std_base_over_pull"] = float(np.median([e["std_base"] / max(e["std_pull"], 1e-9) for e in pulls]))
        out[group] = summary
    return out


def markdown(summary: dict) -> str:
    lines = ["| replans | n | median rho base | median rho pull | rho pull < 0 | median std base / std pull |", "|---|---|---|---|---|---|"]
    for group, s in summary.items():
        if not s["replans"]:
            continue
        lines.append(f"| {group} | {s['replans']} | {s.get('median_rho_base', float('nan')):.2f} | {s.get('median_rho_pull', float('nan')):.2f} | "
                     f"{100 * s.get('pull_against_total', float('nan')):.0f} % | {s.get('median_std_base_over_pull', float('nan')):.1f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--row", required=True, metavar="DIR:ROW", help="a finished row (DIR:ROW or a row archive's FILE.json:LABEL)")
    p.add_argument("--radius", type=float, default=0.05, help="m: the tasks' success radius (the push suite's 5 cm)")
    p.add_argument("--still_move", type=float, default=0.005, help="m: a replan is still when the block moved less by the next one")
    p.add_argument("--output", default=None, help="write the per-replan entries and the summary as JSON here")
    args = p.parse_args(argv)
    try:
        for name in ("radius", "still_move"):
            value = getattr(args, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"--{name} must be a positive distance (m), got {value}")
        results = paired.load_spec(args.row, "--row")
        entries = [e for i in sorted(results) for e in replans(results[i], args.radius, args.still_move)]
        if not entries:
            raise ValueError(f"--row {args.row!r}: no replan carries term statistics (rows run before session 52, or a cost without terms)")
    except (ValueError, FileNotFoundError) as exc:
        p.error(str(exc))
    summary = summarize(entries)
    if args.output:
        Path(args.output).parent.mkdir(parents=True, exist_ok=True)
        Path(args.output).write_text(json.dumps({"argv": argv if argv is not None else sys.argv[1:], "summary": summary, "replans": entries}, indent=1) + "\n")
    print(markdown(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
