r"""Paired comparison of two tracker variants replayed on the same recorded episodes.

``replay_trackers.py`` writes, per task and replanning step, each variant's tracking error on
the frames of a finished row. Two variants replayed on the same row's frames (in one file or
two) are paired replan by replan and episode by episode:

* per replan (after the first, which is exact), split by the designated object's rotation since
  the start (``evaluation.benchmark.rotation_bin``) and by whether the object is within
  ``--near_goal_m`` of its goal: the fused error's median and mean for each variant, the share
  above 3 px, and the share of replans where B is better / worse than A by more than
  ``--margin_px``;
* per episode (the mean fused error over its replans): B − A with its standard error, how many
  episodes B improves and worsens, and the Wilcoxon signed-rank p; the same over the replans
  where the object had turned 15 degrees or more and where it was near the goal.

Several rows pool: ``--a`` and ``--b`` take one ``FILE:VARIANT`` per row, in the same order
(each A is paired with the B at its position; both must hold the same tasks and steps).

    python benchmarks/compare_replays.py \
        --a benchmarks/results/replay_trackers_yaw_seed2_s42.json:both+yaw benchmarks/results/replay_trackers_yaw_seed1_s42.json:both+yaw \
        --b benchmarks/results/replay_trackers_yaw_window20_seed2_s43.json:both+yaw benchmarks/results/replay_trackers_yaw_window20_seed1_s43.json:both+yaw
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from scipy.stats import wilcoxon

from vf_lightning.evaluation import benchmark as bm


def load_variant(spec: str, flag: str) -> dict[int, list[dict]]:
    """``FILE:VARIANT`` -> ``{task_index: [{"step", "rotation_deg", "distance", "fused"}, ...]}``
    (every replan, the first included)."""
    path, sep, variant = spec.rpartition(":")
    if not sep or not path or not variant:
        raise ValueError(f"{flag} {spec!r}: expected FILE:VARIANT (a replay_trackers.py JSON and one of its variants)")
    if not Path(path).is_file():
        raise FileNotFoundError(f"{flag} {spec!r}: no file {path!r}")
    tasks = json.loads(Path(path).read_text())["tasks"]
    have = sorted({k for t in tasks for q in t["points"] for k, v in q.items() if isinstance(v, dict)})
    if variant not in have:
        raise ValueError(f"{flag} {spec!r}: {path} has variants {have}, not {variant!r}")
    return {int(t["task_index"]): [{"step": q["step"], "rotation_deg": q.get("rotation_deg"), "distance": q["distance"],
                                    "fused": q[variant]["fused"]} for q in t["points"]] for t in tasks}


def pair(a: dict[int, list[dict]], b: dict[int, list[dict]], a_spec: str, b_spec: str) -> list[tuple[int, list[tuple[dict, float]]]]:
    """Per task, its replans after the first as ``(A's point, B's fused error)``; the two must be
    replays of the same episodes."""
    if sorted(a) != sorted(b):
        raise ValueError(f"{a_spec!r} and {b_spec!r} replay different tasks: {sorted(a)} against {sorted(b)}")
    out = []
    for i in sorted(a):
        if [q["step"] for q in a[i]] != [q["step"] for q in b[i]]:
            raise ValueError(f"task {i}: {a_spec!r} and {b_spec!r} replan at different steps (not the same episode)")
        out.append((i, [(qa, qb["fused"]) for qa, qb in zip(a[i][1:], b[i][1:])]))
    return out


def replan_split(pairs: list[tuple[dict, float]], margin: float) -> dict:
    ea = np.array([q["fused"] for q, _ in pairs])
    eb = np.array([e for _, e in pairs])
    return {"replans": int(ea.size), "a_median": float(np.median(ea)), "a_mean": float(ea.mean()), "b_median": float(np.median(eb)),
            "b_mean": float(eb.mean()), "a_above_3px": float(np.mean(ea > 3.0)), "b_above_3px": float(np.mean(eb > 3.0)),
            "b_better": float(np.mean(eb < ea - margin)), "b_worse": float(np.mean(eb > ea + margin))}


def episode_split(tasks: list[tuple[int, list[tuple[dict, float]]]], keep) -> dict:
    """B − A of the per-episode mean fused error over the replans ``keep`` selects."""
    d = np.array([np.mean([e - q["fused"] for q, e in replans if keep(q)]) for _, replans in tasks if any(keep(q) for q, _ in replans)])
    if d.size == 0:
        return {"episodes": 0}
    nonzero = d[d != 0]
    p = float(wilcoxon(nonzero).pvalue) if nonzero.size else 1.0
    return {"episodes": int(d.size), "mean_difference": float(d.mean()), "se": float(d.std(ddof=1) / np.sqrt(d.size)) if d.size > 1 else 0.0,
            "b_better": int(np.sum(d < 0)), "b_worse": int(np.sum(d > 0)), "wilcoxon_p": p}


def compare(a_specs: list[str], b_specs: list[str], near_goal_m: float = 0.05, margin_px: float = 0.1) -> dict:
    if len(a_specs) != len(b_specs) or not a_specs:
        raise ValueError(f"--a and --b need one FILE:VARIANT each per row, in the same order; got {len(a_specs)} and {len(b_specs)}")
    tasks = [t for sa, sb in zip(a_specs, b_specs) for t in pair(load_variant(sa, "--a"), load_variant(sb, "--b"), sa, sb)]
    every = [r for _, replans in tasks for r in replans]
    splits: dict[str, dict] = {}
    for span in bm.ROTATION_BIN_LABELS:
        chosen = [r for r in every if r[0]["rotation_deg"] is not None and bm.rotation_bin(r[0]["rotation_deg"]) == span]
        if chosen:
            splits[f"turned {span} deg"] = replan_split(chosen, margin_px)
    near = [r for r in every if r[0]["distance"] < near_goal_m]
    if near:
        splits[f"within {100 * near_goal_m:g} cm of the goal"] = replan_split(near, margin_px)
    splits["all"] = replan_split(every, margin_px)
    episodes = {
        "all": episode_split(tasks, lambda q: True),
        "turned 15 deg or more": episode_split(tasks, lambda q: q["rotation_deg"] is not None and q["rotation_deg"] >= 15.0),
        f"within {100 * near_goal_m:g} cm of the goal": episode_split(tasks, lambda q: q["distance"] < near_goal_m),
    }
    return {"a": a_specs, "b": b_specs, "near_goal_m": near_goal_m, "margin_px": margin_px, "replans": splits, "episodes": episodes}


def markdown(result: dict) -> str:
    m = result["margin_px"]
    lines = [f"| replans | n | fused error median / mean (px), A | B | > 3 px, A → B | B better / worse by {m:g} px |", "|---|---|---|---|---|---|"]
    for name, s in result["replans"].items():
        lines.append(f"| {name} | {s['replans']} | {s['a_median']:.2f} / {s['a_mean']:.2f} | {s['b_median']:.2f} / {s['b_mean']:.2f} "
                     f"| {100 * s['a_above_3px']:.1f} → {100 * s['b_above_3px']:.1f} % | {100 * s['b_better']:.0f} / {100 * s['b_worse']:.0f} % |")
    lines += ["", "| per episode (mean over its replans) | episodes | B − A (px) | B better / worse | Wilcoxon p |", "|---|---|---|---|---|"]
    for name, e in result["episodes"].items():
        if e["episodes"]:
            lines.append(f"| {name} | {e['episodes']} | {e['mean_difference']:+.3f} ± {e['se']:.3f} | {e['b_better']} / {e['b_worse']} | {e['wilcoxon_p']:.2g} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--a", nargs="+", required=True, metavar="FILE:VARIANT", help="the baseline, one replay_trackers.py JSON and variant per row")
    p.add_argument("--b", nargs="+", required=True, metavar="FILE:VARIANT", help="the variant compared, in the same row order as --a")
    p.add_argument("--near_goal_m", type=float, default=0.05, help="m: replans with the object this close to its goal form a split")
    p.add_argument("--margin_px", type=float, default=0.1, help="px: a replan counts as better or worse beyond this margin")
    p.add_argument("--output", default=None, help="write the comparison as JSON here")
    args = p.parse_args(argv)
    if not (np.isfinite(args.near_goal_m) and args.near_goal_m > 0) or not (np.isfinite(args.margin_px) and args.margin_px >= 0):
        p.error(f"--near_goal_m must be > 0 and --margin_px >= 0; got {args.near_goal_m} and {args.margin_px}")
    try:
        result = compare(args.a, args.b, args.near_goal_m, args.margin_px)
    except (ValueError, FileNotFoundError) as exc:
        p.error(str(exc))
    print(markdown(result))
    if args.output:
        Path(args.output).parent.mkdir(parents=True, exist_ok=True)
        Path(args.output).write_text(json.dumps({"argv": list(argv if argv is not None else sys.argv[1:]), **result}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
