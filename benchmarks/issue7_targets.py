r"""Issue 7's push targets, measured from finished rows (task JSONs only; no model runs).

Each ``--training`` names one training of the recipe and its three learned rows on the push
suite, all with one planner stream: ``NAME=GT,REG,PROP`` where each of ``GT`` (ground-truth
registration), ``REG`` (registration) and ``PROP`` (predictor propagation) is ``OUTPUT_DIR:ROW``
or a row archive's ``FILE.json:LABEL``. ``--random`` is the random-actions row of the same
tasks. The table gives, per training and pooled over the trainings (the task as the unit,
`paired.compare_streams`), what the issue asks:

- registration's success rate (target >= 66 %);
- registration - predictor propagation, paired (target >= +20 points);
- registration - ground-truth registration, paired (target >= -15 points);
- registration - random, paired, with its sign-test p ("far above random": p < 0.05 here).

The trainings of planner stream 2. The first three are archived; the fourth (seed 3) is
archived by ``benchmarks/seed_rows.sh --seed 3 --archive benchmarks/results/rows_push_seed3.json``
once its rows finish (leave its ``--training`` out until then):

    python benchmarks/issue7_targets.py \
        --training retrain=R:ground_truth_seed2,R:registration_seed2,R:propagation_seed2 \
        --training seed1=S1:gt_seed1,S1:registration_seed1,P1:propagation_seed1 \
        --training seed2=S2:gt_train_seed2,S2:registration_train_seed2,S2:propagation_train_seed2 \
        --training seed3=S3:gt_seed3,S3:registration_seed3,S3:propagation_seed3 \
        --random R:random_seed2 --output benchmarks/results/issue7_targets.json

with R = benchmarks/results/rows_push_rebuilt_seed2_s38.json, S1 = rows_push_seed1_s39.json,
P1 = rows_push_seed1_propagation_s39.json, S2 = rows_push_seed2_0-49_s40.json and
S3 = rows_push_seed3.json (all in benchmarks/results).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from vf_lightning.evaluation import paired

#: (what, the issue's threshold in points, how it is met)
TARGETS = {
    "registration": 66.0,  # success %, >=
    "registration - propagation": 20.0,  # points, >=
    "registration - ground truth": -15.0,  # points, >=
    "registration - random": 0.05,  # sign-test p, <
}


def parse_training(item: str) -> tuple[str, list[str]]:
    name, sep, specs = item.partition("=")
    rows = specs.split(",")
    if not sep or not name or len(rows) != 3 or not all(rows):
        raise ValueError(f"--training {item!r}: expected NAME=GT,REG,PROP (three OUTPUT_DIR:ROW or FILE.json:LABEL specs)")
    return name, rows


def targets(trainings: dict[str, list[dict]], random_row: dict) -> dict:
    """The issue's figures per training and pooled: ``trainings[name] = [gt, reg, prop]`` rows
    (task index -> result) and the random row."""
    names = list(trainings)
    gt, reg, prop = ([trainings[n][k] for n in names] for k in range(3))
    out: dict = {"trainings": names, "per_training": {}, "pooled": {}}
    for n, (g, r, p) in trainings.items():
        vs_gt = paired.compare_rows(g, r)
        out["per_training"][n] = {
            "registration_success": vs_gt["b_successes"] / vs_gt["num_tasks"],
            "registration - propagation": paired.compare_rows(p, r),
            "registration - ground truth": vs_gt,
            "registration - random": paired.compare_rows(random_row, r),
        }
    pooled = {
        "registration - propagation": paired.compare_streams(list(zip(prop, reg))),
        "registration - ground truth": paired.compare_streams(list(zip(gt, reg))),
        "registration - random": paired.compare_streams([(random_row, r) for r in reg]),
    }
    pooled["registration_success"] = pooled["registration - ground truth"]["b_successes"] / pooled["registration - ground truth"]["num_episodes"]
    out["pooled"] = pooled
    return out


def _gap(stats: dict) -> str:
    return f"{100 * stats['success_difference']:+.1f} ± {100 * stats['success_difference_se']:.1f}"


def markdown(result: dict) -> str:
    names = result["trainings"]
    head = "| target | " + " | ".join(names) + f" | pooled ({len(names)} trainings) | met (pooled)? |"
    lines = [head, "|" + "---|" * (len(names) + 3)]
    per, pooled = result["per_training"], result["pooled"]
    success = [f"{100 * per[n]['registration_success']:.0f} %" for n in names]
    lines.append(f"| registration success ≥ 66 % | {' | '.join(success)} | {100 * pooled['registration_success']:.1f} % | "
                 f"{'yes' if 100 * pooled['registration_success'] >= TARGETS['registration'] else 'no'} |")
    for key, text, threshold in (
        ("registration - propagation", "registration − propagation ≥ +20", TARGETS["registration - propagation"]),
        ("registration - ground truth", "registration − ground truth ≥ −15", TARGETS["registration - ground truth"]),
    ):
        cells = [_gap(per[n][key]) for n in names]
        met = 100 * pooled[key]["success_difference"] >= threshold
        lines.append(f"| {text} (points) | {' | '.join(cells)} | {_gap(pooled[key])} | {'yes' if met else 'no'} |")
    key = "registration - random"
    cells = [f"{_gap(per[n][key])} (p {per[n][key]['sign_test_p']:.2g})" for n in names]
    far = [n for n in names if per[n][key]["sign_test_p"] < TARGETS[key] and per[n][key]["success_difference"] > 0]
    lines.append(f"| registration − random, paired (far above: p < 0.05) | {' | '.join(cells)} | "
                 f"{_gap(pooled[key])} (p {pooled[key]['sign_test_p']:.2g}) | {len(far)} of {len(names)} trainings |")
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--training", action="append", required=True, metavar="NAME=GT,REG,PROP",
                    help="one training's ground-truth, registration and propagation rows; repeat")
    ap.add_argument("--random", required=True, help="the random-actions row of the same tasks (OUTPUT_DIR:ROW or FILE.json:LABEL)")
    ap.add_argument("--output", default=None, help="write the statistics as JSON here")
    args = ap.parse_args(argv)
    try:
        parsed = [parse_training(t) for t in args.training]
        names = [n for n, _ in parsed]
        if len(set(names)) != len(names):
            raise ValueError(f"--training names must be unique, got {names}")
        trainings = {n: [paired.load_spec(s) for s in specs] for n, specs in parsed}
        result = targets(trainings, paired.load_spec(args.random))
    except (ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(markdown(result), end="")
    if args.output:
        Path(args.output).write_text(json.dumps(result, indent=2, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
