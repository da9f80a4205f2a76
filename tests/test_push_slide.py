"""benchmarks/push_slide.py: how far a pushed block goes on after the last push action."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest
from config_worker import run_script

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "push_slide.py"


def _module():
    spec = importlib.util.spec_from_file_location("push_slide", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def push_scene():
    from vf_lightning.evaluation import benchmark as bm

    repo = SCRIPT.parents[1]
    cfg, _ = bm.parse_config(["--config", str(repo / "configs" / "benchmark" / "push_cpu.yaml")])
    family, _ = bm.family_of(cfg.suite, 0)
    return bm._env_config(cfg, family)


def test_a_fast_push_slides_on_and_friction_shortens_it(push_scene):
    probe = _module().probe
    slow = probe(push_scene, 0.6, 0.01, gap=0.06, travel=0.12, settle=30, seed=0)
    fast = probe(push_scene, 0.6, 0.05, gap=0.06, travel=0.12, settle=30, seed=0)
    grippy = probe(push_scene, 1.5, 0.05, gap=0.06, travel=0.12, settle=30, seed=0)
    for r in (slow, fast, grippy):
        assert r["travel_while_pushed_m"] > 0.03  # the gripper reached the block and pushed it
    assert fast["commanded_speed_m_s"] == pytest.approx(1.0) and fast["push_actions"] == 3
    assert slow["push_actions"] == 12
    # session 49's finding: at the play data's 1 m/s the block goes on well past the 5 cm radius
    assert fast["slide_after_stop_m"] > 0.05 > 0.02 > slow["slide_after_stop_m"]
    assert fast["slide_after_stop_m"] > fast["gripper_after_stop_m"]  # it leaves the gripper behind
    assert grippy["slide_after_stop_m"] < 0.8 * fast["slide_after_stop_m"]


def test_the_script_writes_its_rows_and_names_bad_values(tmp_path):
    out = tmp_path / "slide.json"
    run = run_script(SCRIPT, ["--friction", "0.6", "--step", "0.05", "0.02", "--settle", "5", "--repeats", "2", "--output", str(out)])
    assert run.returncode == 0, run.stderr
    assert "| 0.6 | 0.05 | 1.00 |" in run.stdout
    data = json.loads(out.read_text())
    assert [(r["step_m"], r["seed"]) for r in data["rows"]] == [(0.05, 0), (0.05, 1), (0.02, 0), (0.02, 1)]
    assert data["rows"][1]["yaw"] == pytest.approx(3.14159265 / 4)
    assert data["settle_steps"] == 5 and [q["pushes"] for q in data["summary"]] == [2, 2]
    first = data["summary"][0]
    assert first["slide_after_stop_max_m"] == max(r["slide_after_stop_m"] for r in data["rows"][:2])
    bad = run_script(SCRIPT, ["--step", "0.02", "-0.01"])
    assert bad.returncode == 2 and "--step values must be positive; got [-0.01]" in bad.stderr
