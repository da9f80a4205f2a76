"""benchmarks/task_geometry.py: outcomes of finished tasks against the gripper's start side."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from config_worker import run_python

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.render
def test_task_geometry_counts_outcomes_by_start_side(tmp_path):
    out_dir = tmp_path / "run"
    folder = out_dir / "tasks" / "registration"
    folder.mkdir(parents=True)
    finished = {
        0: {"success": True, "initial_distance": 0.11, "final_distance": 0.02, "trace": [{"distance": 0.11}]},
        1: {
            "success": False, "initial_distance": 0.10, "final_distance": 0.30,
            # 5 mm at the first replan is below the 1 cm tolerance; the jump follows step 3's replan
            "trace": [{"distance": 0.10, "step": 0, "best_cost": 99.0, "median_cost": 100.0},
                      {"distance": 0.105, "step": 3, "best_cost": 60.0, "median_cost": 100.0}],
        },
    }
    for i, result in finished.items():
        (folder / f"{i:04d}.json").write_text(json.dumps({"task_index": i, "row": "registration", **result}))
    output = tmp_path / "geometry.json"
    cmd = [
        sys.executable, "benchmarks/task_geometry.py", "--config", "configs/benchmark/push_cpu.yaml",
        "--output_dir", str(out_dir), "--rows", "registration", "--tasks", "0:3", "--output", str(output),
    ]
    proc = run_python(cmd, cwd=REPO, timeout=300)
    assert proc.returncode == 0, proc.stderr
    records = json.loads(output.read_text())
    assert [r["task_index"] for r in records] == [0, 1, 2]
    assert [r["registration"] for r in records] == ["success", "wrong_way", None]  # task 2 not run
    for r in records:
        assert -1.0 <= r["goal_side_cosine"] <= 1.0 and r["gripper_gap"] >= 0.0
        assert 0.09 < r["goal_distance"] < 0.14  # push: 0.2-0.25 of the 0.5 m arena
    assert records[1]["registration_wrong_way_onset"] == pytest.approx({"step": 3.0, "promised": 0.4})
    assert "registration_wrong_way_onset" not in records[0]
    assert "registration: 1 wrong-way onsets; promised improvement median 0.40" in proc.stdout
    lines = [line for line in proc.stdout.splitlines() if line.startswith("| registration |")]
    assert len(lines) == 2
    counted = [line.split("|")[3:8] for line in lines]  # tasks, success, untouched, wrong_way, short
    assert sum(int(c[0]) for c in counted) == 2
    assert sum(int(c[1]) for c in counted) == 1 and sum(int(c[3]) for c in counted) == 1
    # each task is counted on the side its start geometry puts it: line 0 goal side, line 1 behind
    for line, goal_side in zip(lines, (True, False)):
        tasks, success, _untouched, wrong_way, _short = (int(c) for c in line.split("|")[3:8])
        mine = [r for r in records[:2] if (r["goal_side_cosine"] > 0) == goal_side]
        assert (tasks, success, wrong_way) == (
            len(mine), sum(r["registration"] == "success" for r in mine), sum(r["registration"] == "wrong_way" for r in mine)), line
    missing = run_python([*cmd[:-6], "--rows", "nope"], cwd=REPO, timeout=300)
    assert missing.returncode == 2 and "'nope'" in missing.stderr and "Traceback" not in missing.stderr
