"""Paired comparison of two benchmark rows on the same tasks.

Two rows of a fixed suite (or the same row under two planner settings, written to two
output folders) see the same seeded start scenes, so the honest comparison is paired: which
tasks one solved and the other did not. With 50 tasks, the unpaired binomial errors of two
success rates (~5-7 points each) hide differences a paired test can see, and they hide the
opposite too: a "gain" of 6 points made of 5 tasks won and 2 lost is not a gain.

:func:`compare_rows` returns, on the tasks both rows finished: each row's successes; the
discordant pairs (``a_only``, ``b_only``); the paired success difference ``b - a`` with its
standard error of the mean of the per-task differences (+1, 0, -1; ddof 1); the exact two-sided
sign-test (McNemar) p-value on the discordant pairs; the mean paired improvement difference
(m); and the transition counts between :data:`~vf_lightning.evaluation.benchmark.OUTCOMES`.
:func:`compare_streams` does the same over several planner streams of both rows, with the
task as the unit, and :func:`compare_many` compares several variants of one row.

A row lives in its ``evaluate`` output folder (``OUTPUT_DIR:ROW``), which is a run output
and stays out of git, so a fresh machine cannot pair a new row with an old one.
:func:`archive_rows` copies finished rows into one JSON file that can be committed
(``benchmarks/results/``; ``benchmarks/archive_rows.py``), and every loader here reads
``FILE.json:LABEL`` from such a file as it reads ``OUTPUT_DIR:ROW`` (:func:`load_spec`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from vf_lightning.evaluation.benchmark import OUTCOMES, _mean_se, task_outcome

__all__ = [
    "archive_rows",
    "check_same_tasks",
    "compare_many",
    "compare_rows",
    "compare_streams",
    "load_archive",
    "load_row",
    "load_spec",
    "markdown",
    "markdown_streams",
    "parse_labelled_specs",
    "parse_row_spec",
    "predicted_motion",
    "sign_test_p",
]


# what every loader checks a task result has: the keys the comparisons read
_RESULT_KEYS = ("task_index", "success", "initial_distance", "final_distance")


def parse_row_spec(spec: str, what: str = "a row") -> tuple[Path, str]:
    """``"OUTPUT_DIR:ROW"`` (an ``evaluate`` output folder and a row in it) -> ``(Path, row)``."""
    folder, sep, row = spec.rpartition(":")
    if not sep or not folder or not row:
        raise ValueError(f"{what}: expected OUTPUT_DIR:ROW (e.g. outputs/benchmark/push_cpu:registration), got {spec!r}")
    return Path(folder), row


def parse_labelled_specs(items: Sequence[str], flag: str = "--row") -> dict[str, str]:
    """``["LABEL=OUTPUT_DIR:ROW", ...]`` (repeated ``--row`` options) -> ``{label: spec}``, in order.

    Raises:
        ValueError: an item without a label or a spec, or a label given twice; both named.
    """
    out: dict[str, str] = {}
    for item in items:
        label, sep, spec = item.partition("=")
        if not sep or not label or not spec:
            raise ValueError(f"{flag} {item!r}: expected LABEL=OUTPUT_DIR:ROW")
        if label in out:
            raise ValueError(f"{flag} {item!r}: the label {label!r} is given twice")
        out[label] = spec
    return out


def load_row(output_dir: str | Path, row: str) -> dict[int, dict[str, Any]]:
    """The finished task results of ``row`` in an ``evaluate`` output folder, by task index."""
    folder = Path(output_dir) / "tasks" / row
    if not folder.is_dir():
        raise FileNotFoundError(f"no finished tasks of row {row!r}: {folder} does not exist")
    found: dict[int, dict[str, Any]] = {}
    for path in sorted(folder.glob("*.json")):
        try:
            result = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path} is not a task result (invalid JSON: {exc})") from exc
        for key in _RESULT_KEYS:
            if key not in result:
                raise ValueError(f"{path} is not a task result: it has no {key!r}")
        found[int(result["task_index"])] = result
    return found


def load_archive(path: str | Path, label: str) -> dict[int, dict[str, Any]]:
    """The task results stored under ``tasks[label]`` of a row archive (:func:`archive_rows`;
    the hand-written ``closed_loop_*.json`` files of earlier sessions have the same layout)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no row archive {path}")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path} is not a row archive (invalid JSON: {exc})") from exc
    rows = data.get("tasks") if isinstance(data, dict) else None
    if not isinstance(rows, dict):
        raise ValueError(f"{path} is not a row archive: it has no 'tasks' mapping of label to task results")
    if label not in rows:
        raise ValueError(f"{path} has no row {label!r}; it has {sorted(rows)}")
    found: dict[int, dict[str, Any]] = {}
    for k, result in enumerate(rows[label]):
        missing = [key for key in _RESULT_KEYS if key not in result]
        if missing:
            raise ValueError(f"{path}: tasks[{label!r}][{k}] is not a task result: it has no {missing[0]!r}")
        found[int(result["task_index"])] = result
    return found


def load_spec(spec: str, what: str = "a row") -> dict[int, dict[str, Any]]:
    """A row named by ``OUTPUT_DIR:ROW`` (an ``evaluate`` output folder) or ``FILE.json:LABEL``
    (a row archive, :func:`archive_rows`) -> its task results by task index."""
    path, row = parse_row_spec(spec, what)
    if path.suffix == ".json":
        return load_archive(path, row)
    return load_row(path, row)


def archive_rows(rows: Mapping[str, str], command: str = "", note: str = "") -> dict[str, Any]:
    """Finished rows, ``label -> OUTPUT_DIR:ROW`` (or another archive's ``FILE.json:LABEL``), as one
    JSON-ready row archive: ``{"command", "note", "sources", "tasks": {label: [result, ...]}}``, each
    row's task results in task order and whole (the executed ``actions`` and the per-replan
    ``trace`` included, which replays and outcome classes read). :func:`load_archive` reads it.

    Raises:
        ValueError: no row, an empty label, or a spec that does not name a row.
        FileNotFoundError: a spec's folder or file does not exist.
    """
    if not rows:
        raise ValueError("archive_rows needs at least one LABEL -> OUTPUT_DIR:ROW")
    tasks: dict[str, list[dict[str, Any]]] = {}
    for label, spec in rows.items():
        if not label:
            raise ValueError(f"empty label for row {spec!r}")
        found = load_spec(spec, f"row {label!r}")
        tasks[label] = [found[i] for i in sorted(found)]
    return {"command": command, "note": note, "sources": dict(rows), "tasks": tasks}


def sign_test_p(wins: int, losses: int) -> float:
    """Exact two-sided binomial sign test of ``wins`` against ``losses`` (ties dropped): the
    probability under p = 1/2 of a split at least as uneven. 1.0 when there are no pairs."""
    if wins < 0 or losses < 0:
        raise ValueError(f"wins and losses must be counts >= 0; got {wins}, {losses}")
    n = wins + losses
    if n == 0:
        return 1.0
    k = min(wins, losses)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0**n
    return min(1.0, 2.0 * tail)


#: what makes two results of one task index the same task: its seed (the suite's seed plus the
#: index), its family and, since session 46, its task identity (a hash of the start and goal as
#: built: the same seed can give another scene after a code change); a result without the field
#: (older results, hand-written archives) is not checked on it
_TASK_KEYS = ("seed", "family", "task_identity")


def check_same_tasks(rows: Mapping[str, Mapping[int, Mapping[str, Any]]], tasks: Sequence[int]) -> None:
    """Check that every row's result of each task index in ``tasks`` is the same task.

    ``rows``: label -> task index -> result. Two rows of one suite see task ``i`` built from
    the same seed and family; rows of suites with another seed or family order are not paired.

    Raises:
        ValueError: a task index whose results differ in seed, family or task identity; the
            message names the index, the field and both rows' values.
    """
    labels = list(rows)
    for i in tasks:
        for key in _TASK_KEYS:
            seen = [(label, rows[label][i][key]) for label in labels if key in rows[label][i]]
            for label, value in seen[1:]:
                if value != seen[0][1]:
                    raise ValueError(
                        f"task {i} is another task in row {label!r} than in row {seen[0][0]!r}: {seen[0][0]!r} has "
                        f"{key} {seen[0][1]!r}, {label!r} has {key} {value!r} (another suite seed or family order, or a scene "
                        "that changed?); "
                        f"paired rows need the same {key} for each task index"
                    )


def compare_rows(
    a: Mapping[int, Mapping[str, Any]], b: Mapping[int, Mapping[str, Any]], outcome_tolerance: float = 0.01
) -> dict[str, Any]:
    """Paired statistics of rows ``a`` and ``b`` (task index -> result) on their common tasks.

    Raises:
        ValueError: the rows have no finished task in common, or a common index is not the
            same task in both (:func:`check_same_tasks`: another seed or family).
    """
    common = sorted(set(a) & set(b))
    if not common:
        raise ValueError(f"the two rows share no finished task (a has {sorted(a)}, b has {sorted(b)})")
    check_same_tasks({"a": a, "b": b}, common)
    n = len(common)
    sa = [bool(a[i]["success"]) for i in common]
    sb = [bool(b[i]["success"]) for i in common]
    a_only = [i for i, x, y in zip(common, sa, sb) if x and not y]
    b_only = [i for i, x, y in zip(common, sa, sb) if y and not x]
    d, se = _mean_se([float(y) - float(x) for x, y in zip(sa, sb)])
    gains = [
        (float(b[i]["initial_distance"]) - float(b[i]["final_distance"]))
        - (float(a[i]["initial_distance"]) - float(a[i]["final_distance"]))
        for i in common
    ]
    mean_gain, gain_se = _mean_se(gains)
    transitions = {f"{x}->{y}": 0 for x in OUTCOMES for y in OUTCOMES}
    for i in common:
        transitions[f"{task_outcome(dict(a[i]), outcome_tolerance)}->{task_outcome(dict(b[i]), outcome_tolerance)}"] += 1
    return {
        "tasks": common,
        "num_tasks": n,
        "a_successes": sum(sa),
        "b_successes": sum(sb),
        "a_only": a_only,
        "b_only": b_only,
        "success_difference": d,
        "success_difference_se": se,
        "sign_test_p": sign_test_p(len(b_only), len(a_only)),
        "improvement_difference": mean_gain,
        "improvement_difference_se": gain_se,
        "transitions": {k: v for k, v in transitions.items() if v},
    }


def compare_streams(
    pairs: Sequence[tuple[Mapping[int, Mapping[str, Any]], Mapping[int, Mapping[str, Any]]]],
    outcome_tolerance: float = 0.01,
) -> dict[str, Any]:
    """Paired statistics of rows ``a`` and ``b`` over several planner streams.

    ``pairs[s]`` is ``(a, b)`` run with planner stream ``s`` (``planner.seed_offset``): the
    same tasks and checkpoints, another random stream of the planner. One stream's paired
    difference carries the planner's sampling noise (on the push suite it moves a quarter of
    the outcomes), so the gap between two rows is measured here as the mean over streams.

    The unit is the task, not the episode: episodes of one task under two streams share the
    scene and the goal, so they are not independent. Each task's difference is the mean over
    streams of ``b - a`` (success 1/0); ``success_difference`` is its mean over the tasks every
    row of every stream finished, ``success_difference_se`` its standard error over tasks
    (ddof 1), and ``sign_test_p`` the sign test on the tasks whose mean difference is nonzero.
    Also: the successes of each side summed over streams (``a_successes``, ``b_successes``, of
    ``num_episodes``), and each stream's own :func:`compare_rows` statistics (``streams``).

    Raises:
        ValueError: no pair, no finished task common to every row of every stream, or a
            common index that is not the same task in every row (:func:`check_same_tasks`).
    """
    if not pairs:
        raise ValueError("compare_streams needs at least one (a, b) pair of rows")
    common = sorted(set.intersection(*(set(a) & set(b) for a, b in pairs)))
    if not common:
        sizes = [(len(a), len(b)) for a, b in pairs]
        raise ValueError(f"no finished task is common to every row of every stream (tasks per (a, b) pair: {sizes})")
    check_same_tasks({f"{side} of pair {k}": row for k, (a, b) in enumerate(pairs) for side, row in (("a", a), ("b", b))}, common)
    streams = [compare_rows({i: a[i] for i in common}, {i: b[i] for i in common}, outcome_tolerance) for a, b in pairs]
    per_task = [
        sum(float(bool(b[i]["success"])) - float(bool(a[i]["success"])) for a, b in pairs) / len(pairs) for i in common
    ]
    d, se = _mean_se(per_task)
    wins, losses = sum(x > 0 for x in per_task), sum(x < 0 for x in per_task)
    return {
        "tasks": common,
        "num_tasks": len(common),
        "num_streams": len(pairs),
        "num_episodes": len(common) * len(pairs),
        "a_successes": sum(s["a_successes"] for s in streams),
        "b_successes": sum(s["b_successes"] for s in streams),
        "success_difference": d,
        "success_difference_se": se,
        "tasks_b_ahead": wins,
        "tasks_a_ahead": losses,
        "sign_test_p": sign_test_p(wins, losses),
        "streams": streams,
    }


def markdown_streams(
    stats: Mapping[str, Any], a_label: str, b_label: str, pair_labels: Sequence[str] | None = None
) -> str:
    """:func:`compare_streams` as a Markdown table: one line per stream and the mean over streams.

    ``pair_labels`` names each ``(a, b)`` pair's line (default ``stream k``, k from 0), e.g. the
    planner streams' real offsets, or the trainings when the pairs pool several checkpoints.

    Raises:
        ValueError: ``pair_labels`` does not have one name per pair.
    """
    n = stats["num_tasks"]
    names = [f"stream {k}" for k in range(len(stats["streams"]))] if pair_labels is None else list(pair_labels)
    group = "streams" if pair_labels is None else "pairs"
    if len(names) != len(stats["streams"]):
        raise ValueError(f"pair_labels needs one name per (a, b) pair: got {len(names)} ({names}) for {len(stats['streams'])} pairs")
    lines = [f"| {n} tasks | {a_label} | {b_label} | {b_label} - {a_label} (points, paired) |", "|---|---|---|---|"]
    for name, s in zip(names, stats["streams"]):
        lines.append(
            f"| {name} | {s['a_successes']} | {s['b_successes']} | "
            f"{100 * s['success_difference']:+.1f} ± {100 * s['success_difference_se']:.1f} |"
        )
    e = stats["num_episodes"]
    lines += [
        f"| all {stats['num_streams']} {group} ({e} episodes) | {stats['a_successes']} ({100 * stats['a_successes'] / e:.1f} %) | "
        f"{stats['b_successes']} ({100 * stats['b_successes'] / e:.1f} %) | "
        f"**{100 * stats['success_difference']:+.1f} ± {100 * stats['success_difference_se']:.1f}** |",
        "",
        f"Standard error over tasks of each task's mean difference over {group}; {stats['tasks_b_ahead']} tasks favour "
        f"{b_label}, {stats['tasks_a_ahead']} favour {a_label}, sign test p = {stats['sign_test_p']:.3g}.",
    ]
    return "\n".join(lines) + "\n"


def predicted_motion(results: Sequence[Mapping[str, Any]], still_px: float = 1.0) -> dict[str, Any] | None:
    """How far the model moved the designated pixel in the planner's samples, over a row's replans.

    From each task's per-replan ``trace`` entry ``max_pixel_motion`` (the largest predicted
    motion of a designated pixel over the replan's samples, px): ``replans``, the share of
    replans in which no sample moves it ``still_px`` or more (``still_share``: the cost is
    flat there, and the planner wanders) and the mean largest motion (``max_motion_mean``).
    ``None`` when no result has such a trace (rows of the simulator or of older runs).
    """
    if not (math.isfinite(still_px) and still_px > 0):
        raise ValueError(f"still_px must be a finite number > 0, got {still_px!r}")
    motions = [
        float(step["max_pixel_motion"])
        for r in results
        for step in (r.get("trace") or [])
        if step.get("max_pixel_motion") is not None
    ]
    if not motions:
        return None
    return {
        "replans": len(motions),
        "still_share": sum(m < still_px for m in motions) / len(motions),
        "max_motion_mean": sum(motions) / len(motions),
    }


def compare_many(rows: Mapping[str, Mapping[int, Mapping[str, Any]]], still_px: float = 1.0) -> dict[str, Any]:
    """Several variants of one row (label -> task index -> result) on their common tasks.

    Where one variant was chosen because its row was the best, comparing each newcomer with it
    alone measures the newcomer against a lucky draw. This gives, on the tasks every variant
    finished: each variant's successes and the mean of the others' (``others_mean``); how many
    variants solve each task (``solved_by``, in task order) and its histogram
    (``solved_by_histogram[k]``: tasks solved by exactly ``k`` variants); the mean over all
    variants with its standard error over variants (``mean_successes``, ``mean_successes_se``);
    and each variant's :func:`predicted_motion` over those tasks (``predicted_motion``, ``None``
    for a variant without traces), which tells a cautious model from an overconfident one.

    Raises:
        ValueError: fewer than two variants, no finished task common to all, or a common index
            that is not the same task in every variant (:func:`check_same_tasks`).
    """
    if len(rows) < 2:
        raise ValueError(f"compare_many needs at least 2 variants; got {list(rows)}")
    common = sorted(set.intersection(*(set(r) for r in rows.values())))
    if not common:
        raise ValueError(f"the variants share no finished task ({ {k: len(v) for k, v in rows.items()} } tasks each)")
    check_same_tasks(rows, common)
    solved = {label: [bool(r[i]["success"]) for i in common] for label, r in rows.items()}
    counts = {label: sum(s) for label, s in solved.items()}
    per_task = [sum(solved[label][j] for label in rows) for j in range(len(common))]
    total = sum(counts.values())
    mean, se = _mean_se([float(c) for c in counts.values()])
    return {
        "tasks": common,
        "num_tasks": len(common),
        "successes": counts,
        "others_mean": {label: (total - c) / (len(rows) - 1) for label, c in counts.items()},
        "mean_successes": mean,
        "mean_successes_se": se,
        "solved_by": per_task,
        "solved_by_histogram": [per_task.count(k) for k in range(len(rows) + 1)],
        "predicted_motion": {label: predicted_motion([r[i] for i in common], still_px) for label, r in rows.items()},
    }


def markdown(stats: Mapping[str, Any], a_label: str, b_label: str) -> str:
    """The comparison as a short Markdown table and an outcome-transition list."""
    n = stats["num_tasks"]
    lines = [
        f"| paired, {n} tasks | {a_label} | {b_label} |",
        "|---|---|---|",
        f"| successes | {stats['a_successes']} ({100 * stats['a_successes'] / n:.0f} %) | {stats['b_successes']} ({100 * stats['b_successes'] / n:.0f} %) |",
        f"| solved by this row only | {len(stats['a_only'])} {stats['a_only']} | {len(stats['b_only'])} {stats['b_only']} |",
        "",
        f"Success difference ({b_label} - {a_label}): {100 * stats['success_difference']:+.1f} ± "
        f"{100 * stats['success_difference_se']:.1f} points (paired), sign test p = {stats['sign_test_p']:.3g}; "
        f"improvement difference {100 * stats['improvement_difference']:+.2f} ± {100 * stats['improvement_difference_se']:.2f} cm.",
        "",
        "Outcome transitions (a -> b): " + ", ".join(f"{k} {v}" for k, v in stats["transitions"].items()),
    ]
    return "\n".join(lines) + "\n"
