"""Paired comparison of two finished benchmark rows on the tasks both have finished.

Each side is ``OUTPUT_DIR:ROW`` (an ``evaluate`` output folder and a row name in it), so the
same row under two planner settings (two output folders) or two rows of one run compare the
same way (`vf_lightning.evaluation.paired`). Reads task JSONs only; no model runs.

    python benchmarks/compare_rows.py --a outputs/benchmark/push_cpu_s17_icem:registration \
        --b outputs/benchmark/push_cpu_s19_tie:registration --output benchmarks/results/paired.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from vf_lightning.evaluation import paired


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--a", required=True, help="baseline side, OUTPUT_DIR:ROW")
    ap.add_argument("--b", required=True, help="compared side, OUTPUT_DIR:ROW")
    ap.add_argument("--labels", default=None, help="two comma-separated column names for the table (default: the specs)")
    ap.add_argument("--outcome_tolerance", type=float, default=0.01, help="m; as suite.outcome_tolerance")
    ap.add_argument("--output", default=None, help="write the statistics as JSON here")
    args = ap.parse_args(argv)
    try:
        (dir_a, row_a), (dir_b, row_b) = paired.parse_row_spec(args.a, "--a"), paired.parse_row_spec(args.b, "--b")
        stats = paired.compare_rows(paired.load_row(dir_a, row_a), paired.load_row(dir_b, row_b), args.outcome_tolerance)
    except (ValueError, FileNotFoundError) as exc:
        ap.error(str(exc))
    labels = args.labels.split(",") if args.labels else [args.a, args.b]
    if len(labels) != 2:
        ap.error(f"--labels needs two comma-separated names, got {args.labels!r}")
    print(paired.markdown(stats, *labels))
    if args.output:
        Path(args.output).parent.mkdir(parents=True, exist_ok=True)
        Path(args.output).write_text(json.dumps({"a": args.a, "b": args.b, **stats}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
