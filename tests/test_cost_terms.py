"""benchmarks/cost_terms.py: which cost term ranked the samples, per replan group, from a row's traces."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from config_worker import run_python

REPO = Path(__file__).resolve().parents[1]


def _task(i: int, distances: list[float], rho_pull: list[float], final: float) -> dict:
    trace = [{"step": 3 * k, "distance": d, "rho_base": 0.9, "rho_pull": r, "std_base": 40.0, "std_pull": 4.0 if r > 0 else 2.0}
             for k, (d, r) in enumerate(zip(distances, rho_pull))]
    return {"task_index": i, "success": final < 0.05, "initial_distance": distances[0], "final_distance": final, "trace": trace}


def test_replans_are_grouped_by_what_the_block_did_next_and_summarised(tmp_path):
    folder = tmp_path / "out" / "tasks" / "row"
    folder.mkdir(parents=True)
    tasks = [
        # still (0.10 -> 0.10), moving (-> 0.07), still (-> 0.068), moving (-> 0.04), then inside the radius
        _task(0, [0.10, 0.10, 0.07, 0.068, 0.04], [0.5, -0.2, 0.3, -0.4, 0.1], final=0.04),
        _task(1, [0.12], [-0.6], final=0.121),  # still up to the end
    ]
    for t in tasks:
        (folder / f"{t['task_index']:04d}.json").write_text(json.dumps(t))
    out = tmp_path / "terms.json"
    cmd = [sys.executable, "benchmarks/cost_terms.py", "--row", f"{tmp_path / 'out'}:row", "--output", str(out)]
    run = run_python(cmd, cwd=REPO, timeout=120)
    assert run.returncode == 0, run.stderr
    data = json.loads(out.read_text())
    groups = [(e["task_index"], e["step"], e["group"]) for e in data["replans"]]
    assert groups == [(0, 0, "still"), (0, 3, "moving"), (0, 6, "still"), (0, 9, "moving"), (0, 12, "inside"), (1, 0, "still")]
    still = data["summary"]["still"]
    assert still["replans"] == 3 and still["median_rho_pull"] == pytest.approx(0.3) and still["median_rho_base"] == pytest.approx(0.9)
    assert still["pull_against_total"] == pytest.approx(1 / 3) and still["median_std_base_over_pull"] == pytest.approx(10.0)
    assert data["summary"]["moving"]["pull_against_total"] == 1.0
    assert "| still | 3 | 0.90 | 0.30 | 33 % | 10.0 |" in run.stdout
    # a row without term statistics, and a bad threshold, are named; the file already written stays
    written = out.read_text()
    plain = tmp_path / "plain" / "tasks" / "row"
    plain.mkdir(parents=True)
    (plain / "0000.json").write_text(json.dumps({"task_index": 0, "success": False, "initial_distance": 0.1, "final_distance": 0.1,
                                                 "trace": [{"step": 0, "distance": 0.1}]}))
    none = run_python([*cmd[:3], f"{tmp_path / 'plain'}:row", *cmd[4:]], cwd=REPO, timeout=120)
    assert none.returncode == 2 and "no replan carries term statistics" in none.stderr and out.read_text() == written
    bad = run_python([*cmd, "--still_move", "0"], cwd=REPO, timeout=120)
    assert bad.returncode == 2 and "--still_move must be a positive distance (m), got 0.0" in bad.stderr and out.read_text() == written
