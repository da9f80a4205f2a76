"""benchmarks/push_sides.py: the gripper's side of the block in each replanning window of a row."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from config_worker import run_python
from evaluate_helpers import write_config

from vf_lightning.evaluation.benchmark import main

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "push_sides.py"


def _module():
    spec = importlib.util.spec_from_file_location("push_sides", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_windows_measure_the_change_and_the_grippers_side_along_the_goal_line():
    ps = _module()
    goal = np.array([0.2, 0.0])
    # the block at the origin, pushed 5 cm toward the goal in steps 0-1, then 3 cm back in steps 2-3
    blocks = np.array([[0.0, 0.0], [0.02, 0.0], [0.05, 0.0], [0.04, 0.0], [0.02, 0.0]])
    grippers = np.array([[-0.03, 0.1], [0.0, 0.0], [0.1, 0.3], [0.08, 0.0], [0.06, 0.0]])
    w = ps.window_moves(blocks, grippers, goal, every=2)
    assert [x["step"] for x in w] == [0, 2]
    assert w[0]["change"] == pytest.approx(-0.05) and w[0]["side"] == pytest.approx(-0.03)  # behind: 3 cm
    assert w[1]["change"] == pytest.approx(0.03) and w[1]["side"] == pytest.approx(0.05)  # 5 cm on the goal side
    # a last, shorter window; a block at its goal has no side
    tail = ps.window_moves(blocks, grippers, goal, every=3)
    assert [x["step"] for x in tail] == [0, 3] and tail[1]["change"] == pytest.approx(0.02)
    # the push point 5 cm behind the block on its goal line: (-0.05, 0) in window 0, (0, 0) in window 1
    assert w[0]["gap"] == pytest.approx(np.hypot(0.02, 0.1)) and w[0]["travel"] == pytest.approx(np.hypot(0.13, 0.2))
    assert w[0]["gain"] == pytest.approx(np.hypot(0.02, 0.1) - np.hypot(0.15, 0.3))  # it went away from it
    assert w[1]["gap"] == pytest.approx(np.hypot(0.1, 0.3)) and w[1]["gain"] == pytest.approx(np.hypot(0.1, 0.3) - 0.06)
    assert (w[0]["distance"], w[0]["moved"], w[1]["distance"], w[1]["moved"]) == pytest.approx((0.2, 0.05, 0.15, 0.03))
    assert ps.window_moves(blocks, grippers, goal, 2, push_offset=0.0)[1]["gap"] == pytest.approx(np.hypot(0.05, 0.3))
    assert ps.window_moves(np.array([goal, goal]), np.zeros((2, 2)), goal, 1)[0]["side"] == 0.0
    with pytest.raises(ValueError, match="every must be a whole number of steps >= 1, got 0"):
        ps.window_moves(blocks, grippers, goal, 0)
    def window(step, change, side, distance=0.1, moved=0.02, gap=0.1, travel=0.1, gain=0.0):
        return {"step": step, "change": change, "side": side, "distance": distance, "moved": moved, "gap": gap, "travel": travel, "gain": gain}

    tasks = [
        {"task_index": 3, "outcome": "wrong_way", "threshold": 0.05, "windows": w},
        {"task_index": 5, "outcome": "success", "threshold": 0.05, "windows": [
            window(0, -0.02, 0.01), window(2, 0.005, 0.1),
            window(4, 0.0, -0.1, moved=0.001, gap=0.2, travel=0.12, gain=0.03),  # still: the gripper drifting
            window(6, 0.0, -0.1, moved=0.002, gap=0.1, travel=0.08, gain=0.07),  # still, going straight in
            window(8, 0.0, -0.1, distance=0.04, moved=0.0),  # inside the success radius: not counted
        ]},
    ]
    s = ps.summarize(tasks, min_move=0.01)
    assert s["away"] == {"windows": 1, "goal_side": 1, "tasks": [3], "goal_side_tasks": [3]}
    assert s["toward"] == {"windows": 2, "goal_side": 1, "tasks": [3, 5], "goal_side_tasks": [5]}
    assert s["outcomes"]["wrong_way"] == 1 and s["outcomes"]["success"] == 1
    still = s["still"]
    assert (still["windows"], still["outside"]) == (2, 6)
    assert (still["mean_gap"], still["mean_travel"], still["mean_gain"], still["gain_per_travel"]) == pytest.approx((0.15, 0.1, 0.05, 0.5))
    text = ps.markdown(s)
    assert "| away from its goal (> 1 cm) | 1 | 1 | 1 | 1 |" in text and "| 2 | 6 (33 %) | 15.0 | 10.0 | 5.0 | 0.50 |" in text
    assert ps.summarize(tasks, min_move=0.01, still_move=0.0015)["still"]["windows"] == 1


def test_the_script_replays_a_row_in_the_simulator(tmp_path):
    config = write_config(tmp_path / "c.yaml", tmp_path / "out", [{"name": "random", "mode": "random"}], num_tasks=2, max_steps=4)
    assert main(["--config", str(config), "--num_gifs", "0"]) == 0
    out = tmp_path / "sides.json"
    cmd = [sys.executable, str(SCRIPT), "--config", str(config), "--row", f"{tmp_path / 'out'}:random", "--output", str(out)]
    run = run_python(cmd, timeout=300)
    assert run.returncode == 0, run.stderr
    assert "| away from its goal (> 1 cm) |" in run.stdout
    data = json.loads(out.read_text())
    recorded = {int(p.stem): json.loads(p.read_text()) for p in (tmp_path / "out" / "tasks" / "random").glob("*.json")}
    assert [t["task_index"] for t in data["tasks"]] == sorted(recorded)
    for t in data["tasks"]:
        r = recorded[t["task_index"]]
        assert t["initial_distance"] == pytest.approx(r["initial_distance"], abs=1e-9)
        # the windows' changes add up to the recorded final distance: the replay is the episode
        assert t["initial_distance"] + sum(w["change"] for w in t["windows"]) == pytest.approx(r["final_distance"], abs=1e-9)
    assert "| still windows" in run.stdout and data["summary"]["still"]["outside"] >= 1
    assert all(t["threshold"] > 0 for t in data["tasks"])
    written = out.read_text()
    bad = run_python([*cmd, "--min_move", "0"], timeout=120)  # with --output: the file already written stays as it was
    assert bad.returncode == 2 and "--min_move must be a positive distance (m), got 0.0" in bad.stderr and out.read_text() == written
    bad = run_python([*cmd[:-2], "--push_offset", "-0.01"], timeout=120)
    assert bad.returncode == 2 and "--push_offset must be a non-negative distance (m), got -0.01" in bad.stderr
