r"""Paired comparison of two finished benchmark rows on the tasks both have finished.

Each side is ``OUTPUT_DIR:ROW`` (an ``evaluate`` output folder and a row name in it), so the
same row under two planner settings (two output folders) or two rows of one run compare the
same way (`vf_lightning.evaluation.paired`); or ``FILE.json:LABEL``, a row kept in a committed
row archive (``benchmarks/archive_rows.py``). Reads task JSONs only; no model runs.

    python benchmarks/compare_rows.py --a outputs/benchmark/push_cpu_s17_icem:registration \
        --b outputs/benchmark/push_cpu_s19_tie:registration --output benchmarks/results/paired.json

Several planner streams: repeat ``--a`` and ``--b``, once per stream, in the same order (the
k-th ``--a`` is paired with the k-th ``--b``); the gap is then the mean over streams, with the
task as the unit (`paired.compare_streams`):

    python benchmarks/compare_rows.py --a GT_DIR:ground_truth_registration --a GT_DIR1:ground_truth_seed1 \
        --b REG_DIR:registration --b REG_DIR1:registration --labels ground_truth,registration

Several trainings of one recipe, each with its own rows on the same tasks and planner stream,
pool the same way (each pair is one checkpoint's two rows); ``--pair_labels`` names each pair's
line of the table (default ``stream 0``, ``stream 1``, ...):

    python benchmarks/compare_rows.py --a RETRAIN.json:ground_truth_seed2 --a SEED1.json:gt_seed1 \
        --b RETRAIN.json:registration_seed2 --b SEED1.json:registration_seed1 \
        --labels ground_truth,registration --pair_labels retrain,seed1
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from vf_lightning.evaluation import paired


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--a", required=True, action="append",
                    help="baseline side, OUTPUT_DIR:ROW or a row archive's FILE.json:LABEL; once per planner stream")
    ap.add_argument("--b", required=True, action="append",
                    help="compared side, OUTPUT_DIR:ROW or a row archive's FILE.json:LABEL; once per planner stream")
    ap.add_argument("--labels", default=None, help="two comma-separated column names for the table (default: the specs)")
    ap.add_argument("--pair_labels", default=None,
                    help="comma-separated names of the --a/--b pairs, one per pair, for the table's lines "
                         "(default: stream 0, stream 1, ...), e.g. the planner offsets or the trainings pooled")
    ap.add_argument("--outcome_tolerance", type=float, default=0.01, help="m; as suite.outcome_tolerance")
    ap.add_argument("--output", default=None, help="write the statistics as JSON here")
    args = ap.parse_args(argv)
    if len(args.a) != len(args.b):
        ap.error(f"--a and --b pair stream by stream: got {len(args.a)} --a ({args.a}) and {len(args.b)} --b ({args.b})")
    labels = args.labels.split(",") if args.labels else [" + ".join(args.a), " + ".join(args.b)]
    if len(labels) != 2:
        ap.error(f"--labels needs two comma-separated names, got {args.labels!r}")
    single = len(args.a) == 1
    pair_labels = args.pair_labels.split(",") if args.pair_labels else None
    if pair_labels is not None and len(pair_labels) != len(args.a):
        ap.error(f"--pair_labels needs one name per --a/--b pair: got {len(pair_labels)} ({args.pair_labels!r}) "
                 f"for {len(args.a)} pairs")
    try:
        rows = []
        for spec_a, spec_b in zip(args.a, args.b):
            rows.append((paired.load_spec(spec_a, "--a"), paired.load_spec(spec_b, "--b")))
        if single:
            stats = paired.compare_rows(*rows[0], args.outcome_tolerance)
        else:
            stats = paired.compare_streams(rows, args.outcome_tolerance)
    except (ValueError, FileNotFoundError) as exc:
        ap.error(str(exc))
    if args.output:  # before the table, so that a closed pipe (| head) cannot cost the file
        Path(args.output).parent.mkdir(parents=True, exist_ok=True)
        sides = {"a": args.a[0], "b": args.b[0]} if single else {"a": args.a, "b": args.b, "pair_labels": pair_labels}
        Path(args.output).write_text(json.dumps({**sides, **stats}, indent=1) + "\n")
    print(paired.markdown(stats, *labels) if single else paired.markdown_streams(stats, *labels, pair_labels))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
