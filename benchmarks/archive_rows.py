r"""Copy finished benchmark rows into one JSON file that can be committed (no model runs).

An ``evaluate`` output folder is a run output and stays out of git, so when the machine goes,
its rows go with it, and a later row can no longer be paired with them task by task. This
writes the rows' task results, whole, into one row archive
(`vf_lightning.evaluation.paired.archive_rows`). Every comparison script then reads
``FILE.json:LABEL`` wherever it reads ``OUTPUT_DIR:ROW``:

    python benchmarks/archive_rows.py \
        --row gt_seed2=outputs/benchmark/push_cpu_s37:ground_truth_registration \
        --row registration_seed2=outputs/benchmark/push_cpu_s37:registration \
        --command "python -m vf_lightning evaluate ..." --output benchmarks/results/rows_push_s37.json
    python benchmarks/compare_rows.py --a benchmarks/results/rows_push_s37.json:gt_seed2 \
        --b benchmarks/results/rows_push_s37.json:registration_seed2

An existing archive is not replaced unless ``--overwrite`` is given.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from vf_lightning.evaluation import paired


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--row", action="append", default=[], metavar="LABEL=OUTPUT_DIR:ROW", help="one row to keep; repeat")
    ap.add_argument("--command", default="", help="the command that produced the rows, kept in the archive")
    ap.add_argument("--note", default="", help="what the rows are (checkpoint, machine, planner stream)")
    ap.add_argument("--output", required=True, help="the archive to write (.json)")
    ap.add_argument("--overwrite", action="store_true", help="replace an existing archive")
    args = ap.parse_args(argv)
    out = Path(args.output)
    if out.suffix != ".json":
        ap.error(f"--output {args.output!r}: expected a .json file, which the loaders read as FILE.json:LABEL")
    if out.exists() and not args.overwrite:
        ap.error(f"--output {args.output!r} exists; pass --overwrite to replace it")
    try:
        rows = paired.parse_labelled_specs(args.row)
    except ValueError as exc:
        ap.error(str(exc))
    if not rows:
        ap.error("give at least one --row LABEL=OUTPUT_DIR:ROW")
    try:
        archive = paired.archive_rows(rows, command=args.command, note=args.note)
    except (ValueError, FileNotFoundError) as exc:
        ap.error(str(exc))
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(json.dumps(archive, indent=None, separators=(",", ":")) + "\n")
    os.replace(tmp, out)  # a reader never sees half an archive
    for label, results in archive["tasks"].items():
        solved = sum(bool(r["success"]) for r in results)
        print(f"{label}: {len(results)} tasks, {solved} solved ({rows[label]})")
    print(f"wrote {out} ({out.stat().st_size // 1024} KiB)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
