r"""Reached and kept: how often a row brought the object inside the success radius at some
replanning step, and how often it was still there at the end (no model runs).

A row's success rate mixes two failures: never getting the object to the goal, and getting it
there and pushing it out again. Each task result's ``trace`` holds the true distance to the goal
before every replan, so a task *reached* the goal when one of those distances (or the final
one) is below ``--radius``, and *kept* it when it also succeeded. Rows are named as everywhere
else (``OUTPUT_DIR:ROW`` or a row archive's ``FILE.json:LABEL``), each with a label; rows whose
labels share the part before a ``/`` are also pooled under it:

    python benchmarks/reach_and_keep.py \
        --row gt/seed2=benchmarks/results/rows_push_seed2_0-49_s40.json:gt_train_seed2 \
        --row registration/seed2=benchmarks/results/rows_push_seed2_0-49_s40.json:registration_train_seed2 \
        --output benchmarks/results/reach_and_keep_s41.json

``--radius`` is the suite's success radius in metres (0.05 for ``push``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from vf_lightning.evaluation import paired


def reach_and_keep(results: dict[int, dict], radius: float) -> dict:
    """``tasks``, ``successes``, ``reached`` (inside ``radius`` at a replan or at the end),
    ``kept`` (reached and succeeded), ``reached_then_lost`` and their task lists."""
    reached, kept = [], []
    for index, r in sorted(results.items()):
        if "trace" not in r:
            raise ValueError(f"task {index} has no 'trace' (per-replan distances); rows recorded before session 17 lack it")
        distances = [float(e["distance"]) for e in r["trace"] if "distance" in e] + [float(r["final_distance"])]
        if min(distances) < radius:
            reached.append(index)
            if r["success"]:
                kept.append(index)
    successes = sum(bool(r["success"]) for r in results.values())
    return {"tasks": len(results), "successes": successes, "reached": len(reached), "kept": len(kept),
            "reached_then_lost": sorted(set(reached) - set(kept)), "successes_never_inside_at_a_replan": successes - len(kept)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--row", action="append", default=[], metavar="LABEL=SPEC", help="a row (OUTPUT_DIR:ROW or FILE.json:LABEL); repeat")
    ap.add_argument("--radius", type=float, default=0.05, help="success radius (m); push: 0.05")
    ap.add_argument("--output", default=None, help="write the counts as JSON here")
    args = ap.parse_args(argv)
    if not (math.isfinite(args.radius) and args.radius > 0):
        ap.error(f"--radius must be a positive distance (m), got {args.radius}")
    try:
        specs = paired.parse_labelled_specs(args.row)
        if not specs:
            raise ValueError("give at least one --row LABEL=SPEC")
        rows = {label: reach_and_keep(paired.load_spec(spec, f"--row {label}"), args.radius) for label, spec in specs.items()}
    except (ValueError, FileNotFoundError) as exc:
        ap.error(str(exc))
    pools: dict[str, dict] = {}
    for label, c in rows.items():
        group, sep, _ = label.partition("/")
        if sep:
            p = pools.setdefault(group, {"rows": [], "tasks": 0, "successes": 0, "reached": 0, "kept": 0})
            p["rows"].append(label)
            for key in ("tasks", "successes", "reached", "kept"):
                p[key] += c[key]
    print("| row | tasks | successes | reached the radius | kept | kept / reached | reached, then lost |")
    print("|---|---|---|---|---|---|---|")
    for label, c in [*rows.items(), *((f"{g} (pooled)", p) for g, p in pools.items() if len(p["rows"]) > 1)]:
        share = f"{100 * c['kept'] / c['reached']:.0f} %" if c["reached"] else "–"
        lost = c.get("reached_then_lost")
        lost_text = f"{len(lost)} {lost}" if lost is not None else str(c["reached"] - c["kept"])
        print(f"| {label} | {c['tasks']} | {c['successes']} | {c['reached']} | {c['kept']} | {share} | {lost_text} |")
    if args.output:
        Path(args.output).parent.mkdir(parents=True, exist_ok=True)
        Path(args.output).write_text(json.dumps({"argv": argv if argv is not None else sys.argv[1:], "radius": args.radius,
                                                 "rows": rows, "pooled": pools}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
