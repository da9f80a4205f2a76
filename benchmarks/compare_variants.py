r"""Several variants of one benchmark row on the tasks they all finished (no model runs).

Each ``--row LABEL=OUTPUT_DIR:ROW`` (or ``LABEL=FILE.json:KEY``, a row of a row archive,
``benchmarks/archive_rows.py``) is one variant (another checkpoint, another planner setting).
Prints each variant's successes next to the mean of the others, how many variants solve each
task, the mean over variants, and how far each variant's model moved the designated pixel
in the planner's samples (a cautious model leaves the cost flat, an overconfident one promises
pushes that do not happen): the reference a newcomer should be judged against when the default
was itself picked for its row (`vf_lightning.evaluation.paired.compare_many`).

    python benchmarks/compare_variants.py \
        --row ft1=outputs/benchmark/push_cpu_s28_ground_truth_registration:ground_truth_registration \
        --row ft2=outputs/benchmark/push_cpu_s30_ft2_gt:ground_truth_registration \
        --tasks 0:32 --output benchmarks/results/variants_gt_s34.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from vf_lightning.evaluation import paired


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--row", action="append", default=[], metavar="LABEL=OUTPUT_DIR:ROW", help="one variant; repeat (at least 2)")
    ap.add_argument("--tasks", default=None, help="only these task indices, 'a:b' (default: every common task)")
    ap.add_argument("--still_px", type=float, default=1.0,
                    help="a replan whose samples move the designated pixel less than this (px) counts as still (default 1)")
    ap.add_argument("--output", default=None, help="write the statistics as JSON here")
    args = ap.parse_args(argv)
    try:
        rows = {label: paired.load_spec(spec, f"--row {label}") for label, spec in paired.parse_labelled_specs(args.row).items()}
        if args.tasks is not None:
            lo, sep, hi = args.tasks.partition(":")
            if not sep or not lo.isdigit() or not hi.isdigit() or int(lo) >= int(hi):
                raise ValueError(f"--tasks {args.tasks!r}: expected 'a:b' with whole numbers a < b")
            keep = range(int(lo), int(hi))
            rows = {k: {i: r for i, r in v.items() if i in keep} for k, v in rows.items()}
        stats = paired.compare_many(rows, still_px=args.still_px)
    except (ValueError, FileNotFoundError) as exc:
        ap.error(str(exc))
    n = stats["num_tasks"]
    print(f"| variant ({n} common tasks) | successes | mean of the others | replans with no sample moving the pixel {args.still_px:g} px | largest predicted motion per replan (px) |")
    print("|---|---|---|---|---|")
    for label, c in stats["successes"].items():
        motion = stats["predicted_motion"][label]
        still = f"{100 * motion['still_share']:.0f} %" if motion else "–"
        largest = f"{motion['max_motion_mean']:.1f}" if motion else "–"
        print(f"| {label} | {c} ({100 * c / n:.0f} %) | {stats['others_mean'][label]:.1f} | {still} | {largest} |")
    print(f"\nMean over {len(rows)} variants: {stats['mean_successes']:.1f} ± {stats['mean_successes_se']:.1f} of {n}.")
    print("Variants solving each task: " + "".join(str(k) if k < 10 else "+" for k in stats["solved_by"]))
    print("Tasks solved by exactly k variants: " + ", ".join(f"{k}: {c}" for k, c in enumerate(stats["solved_by_histogram"])))
    if args.output:
        Path(args.output).parent.mkdir(parents=True, exist_ok=True)
        Path(args.output).write_text(json.dumps({"rows": args.row, **stats}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
