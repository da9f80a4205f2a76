"""``benchmarks/reach_and_keep.py``: reached the success radius at a replan, and kept it."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from config_worker import run_python

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "benchmarks" / "reach_and_keep.py"


def result(index, distances, final, success):
    return {"task_index": index, "success": success, "initial_distance": distances[0], "final_distance": final,
            "trace": [{"step": 3 * k, "distance": d} for k, d in enumerate(distances)]}


def test_counts_reached_kept_and_lost_and_pools_by_label_prefix(tmp_path):
    a = [result(0, [0.10, 0.06, 0.03], 0.02, True),    # reached, kept
         result(1, [0.10, 0.04, 0.09], 0.12, False),   # reached at a replan, then pushed out
         result(2, [0.10, 0.10, 0.10], 0.10, False)]   # never reached
    b = [result(0, [0.10, 0.08, 0.06], 0.049, True),   # inside only at the end: reached and kept
         result(1, [0.10, 0.10, 0.10], 0.10, False)]
    archive = tmp_path / "rows.json"
    archive.write_text(json.dumps({"tasks": {"a": a, "b": b}}))
    out = tmp_path / "counts.json"
    run = run_python([sys.executable, str(SCRIPT), "--row", f"reg/one={archive}:a", "--row", f"reg/two={archive}:b",
                          "--output", str(out)], timeout=120)
    assert run.returncode == 0, run.stderr
    data = json.loads(out.read_text())
    assert data["rows"]["reg/one"] == {"tasks": 3, "successes": 1, "reached": 2, "kept": 1, "reached_then_lost": [1],
                                       "successes_never_inside_at_a_replan": 0}
    assert data["rows"]["reg/two"]["reached"] == 1 and data["rows"]["reg/two"]["kept"] == 1
    assert data["pooled"]["reg"] == {"rows": ["reg/one", "reg/two"], "tasks": 5, "successes": 2, "reached": 3, "kept": 2}
    assert "| reg/one | 3 | 1 | 2 | 1 | 50 % | 1 [1] |" in run.stdout and "| reg (pooled) | 5 | 2 | 3 | 2 | 67 % | 1 |" in run.stdout
    # inside means strictly below the radius: at 2 cm no task of row a reached it (task 0 ended at exactly 0.02)
    tight = run_python([sys.executable, str(SCRIPT), "--row", f"x={archive}:a", "--radius", "0.02"], timeout=120)
    assert tight.returncode == 0 and "| x | 3 | 1 | 0 | 0 | – | 0 [] |" in tight.stdout


def test_bad_radius_and_rows_without_a_trace_are_named(tmp_path):
    archive = tmp_path / "rows.json"
    archive.write_text(json.dumps({"tasks": {"a": [{"task_index": 4, "success": False, "initial_distance": 0.1, "final_distance": 0.1}]}}))
    bad = run_python([sys.executable, str(SCRIPT), "--row", f"x={archive}:a", "--radius", "-1"], timeout=120)
    assert bad.returncode == 2 and "--radius must be a positive distance (m), got -1.0" in bad.stderr
    no_trace = run_python([sys.executable, str(SCRIPT), "--row", f"x={archive}:a"], timeout=120)
    assert no_trace.returncode == 2 and "task 4 has no 'trace'" in no_trace.stderr
    missing = run_python([sys.executable, str(SCRIPT), "--row", f"x={archive}:b"], timeout=120)
    assert missing.returncode == 2 and "has no row 'b'; it has ['a']" in missing.stderr
