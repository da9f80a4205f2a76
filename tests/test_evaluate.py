"""``python -m vf_lightning evaluate``: the CLI end to end, resume, shards + merge."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from vf_lightning.evaluation.benchmark import main

REPO = Path(__file__).resolve().parents[1]


def write_config(path: Path, output_dir: Path, rows: list[dict], checkpoint: Path | None = None, num_tasks: int = 4, max_steps: int = 2) -> Path:
    cfg = {
        "suite": {"name": "push", "families": [{"name": "push", "num_tasks": num_tasks}], "seed": 1000, "max_steps": max_steps},
        "env": {"cameras": ["front"]},
        "planner": {
            "horizon": 3,
            "optimizer": {"name": "cem", "num_samples": 4, "num_elites": 2, "num_iterations": 1, "initial_std": 0.03},
            "sampler": {"name": "gaussian", "std": [0.05, 0.05], "low": -0.05, "high": 0.05},
        },
        "rows": rows,
        "output_dir": str(output_dir),
        "num_gifs": 1,
        "num_threads": 1,
    }
    if checkpoint is not None:
        cfg["predictor"] = {"checkpoint": str(checkpoint)}
    path.write_text(yaml.safe_dump(cfg))
    return path


FAST_ROWS = [{"name": "random", "mode": "random"}, {"name": "oracle", "model": "simulator", "tracker": "ground_truth"}]


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
    import torch
    from evaluate_helpers import tiny_predictor_checkpoint

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return tiny_predictor_checkpoint(tmp_path_factory.mktemp("ckpt"))
    finally:
        torch.set_num_threads(threads)


def test_cli_runs_two_steps_of_a_real_task_with_a_tiny_model(tmp_path, tiny_checkpoint):
    out = tmp_path / "out"
    rows = [{"name": "predictor_propagation", "tracker": "predictor", "cost": {"name": "pixel_distance"}}]
    config = write_config(tmp_path / "tiny.yaml", out, rows, tiny_checkpoint)
    env = {**os.environ, "WANDB_MODE": "disabled", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    proc = subprocess.run(
        [sys.executable, "-m", "vf_lightning", "evaluate", "--config", str(config), "--tasks", "0:1"],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "| predictor_propagation | 1/4 |" in proc.stdout
    task = json.loads((out / "tasks" / "predictor_propagation" / "0000.json").read_text())
    assert task["steps"] == 2 and task["num_replans"] == 2 and task["seed"] == 1000
    assert task["planning_seconds"] > 0 and isinstance(task["success"], bool)
    summary = json.loads((out / "results.json").read_text())
    assert summary["rows"]["predictor_propagation"]["num_tasks"] == 1
    assert summary["missing_tasks"]["predictor_propagation"] == [1, 2, 3]
    assert (out / "results.md").read_text().startswith("## push")
    gif = out / "gifs" / "predictor_propagation_0000.gif"
    assert gif.is_file() and gif.stat().st_size > 0


def test_resume_skips_finished_tasks_and_redoes_torn_ones(tmp_path, capsys):
    out = tmp_path / "out"
    config = write_config(tmp_path / "c.yaml", out, FAST_ROWS)
    assert main(["--config", str(config), "--tasks", "0:1"]) == 0
    done = out / "tasks" / "random" / "0000.json"
    first = done.read_text()
    stamp = done.stat().st_mtime_ns
    (out / "tasks" / "oracle" / "0000.json").write_text('{"row": "oracle", "task_in')  # a killed writer
    capsys.readouterr()
    assert main(["--config", str(config), "--tasks", "0:2"]) == 0
    log = capsys.readouterr().out
    assert "row random: 1 of 2 tasks already done, 1 to run" in log
    assert "row oracle: 0 of 2 tasks already done, 2 to run" in log
    assert done.read_text() == first and done.stat().st_mtime_ns == stamp
    assert json.loads((out / "tasks" / "oracle" / "0000.json").read_text())["task_index"] == 0
    # another configuration must not silently reuse (or overwrite) these results
    changed = write_config(tmp_path / "c2.yaml", out, FAST_ROWS, max_steps=3)
    assert main(["--config", str(changed), "--tasks", "0:1"]) == 2
    assert "written by a different configuration" in capsys.readouterr().err


def test_shards_then_merge_equal_a_single_run(tmp_path, capsys):
    single = write_config(tmp_path / "single.yaml", tmp_path / "single", FAST_ROWS, num_tasks=3)
    assert main(["--config", str(single)]) == 0
    expected = json.loads((tmp_path / "single" / "results.json").read_text())
    shard_dirs = []
    for i in range(2):
        d = tmp_path / f"shard{i}"
        cfg = write_config(tmp_path / f"s{i}.yaml", d, FAST_ROWS, num_tasks=3)
        assert main(["--config", str(cfg), "--shard_index", str(i), "--num_shards", "2"]) == 0
        assert (d / f"results.shard{i}of2.json").is_file() and not (d / "results.json").exists()
        shard_dirs.append(d)
    assert sorted(p.name for p in (shard_dirs[0] / "tasks" / "random").iterdir()) == ["0000.json", "0002.json"]
    merged = write_config(tmp_path / "m.yaml", tmp_path / "merged", FAST_ROWS, num_tasks=3)
    capsys.readouterr()
    assert main(["--config", str(merged), "--merge", "true", "--merge_from", str(shard_dirs[0]), str(shard_dirs[1])]) == 0
    result = json.loads((tmp_path / "merged" / "results.json").read_text())
    assert result["missing_tasks"] == {}
    for row in ("random", "oracle"):
        for key in ("num_tasks", "success_rate", "final_distance", "improvement"):
            assert result["rows"][row][key] == pytest.approx(expected["rows"][row][key]), (row, key)
    assert "| oracle | 3 |" in capsys.readouterr().out
    assert len(list((tmp_path / "merged" / "tasks" / "oracle").glob("*.json"))) == 3


def test_bad_task_range_and_unknown_row_are_reported(tmp_path, capsys):
    config = write_config(tmp_path / "c.yaml", tmp_path / "out", FAST_ROWS)
    assert main(["--config", str(config), "--tasks", "3:9"]) == 2
    assert "outside the suite's 4 tasks" in capsys.readouterr().err
    assert main(["--config", str(config), "--only", "[registration]"]) == 2
    assert "--only ['registration']: no such rows" in capsys.readouterr().err
