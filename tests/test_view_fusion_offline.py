"""benchmarks/view_fusion_offline.py: the registration sources fused other ways, scored on real frames."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from config_worker import run_python
from evaluate_helpers import tiny_registration_checkpoint, write_config

import vf_lightning  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from vf_lightning.envs import cameras as cams
from vf_lightning.envs import make_env
from vf_lightning.evaluation.benchmark import main

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "view_fusion_offline.py"


def _module():
    spec = importlib.util.spec_from_file_location("view_fusion_offline", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def matrices():
    env = make_env(num_objects=1, cameras=("front", "side"), seed=4)
    env.reset()
    env.physics.forward()
    yield np.asarray(env.ground_truth().camera_matrices)
    env.close()


def test_the_fusions_on_a_plane_point_seen_by_the_two_real_cameras(matrices):
    vf = _module()
    point, height = np.array([0.02, -0.05, 0.02]), np.array([0.02])
    true = np.stack([cams.project(point, m)[0] for m in matrices])[:, None]  # [V=2, P=1, 2]
    goal = true + np.array([0.0, 10.0])  # the goal 10 px to the right in both views
    # two sources per view, source-major: view 0 has an exact source (lambda 3) and one 4 px off
    # toward the goal (lambda 1); view 1 has both exact
    sources = np.stack([true, true], axis=1)  # [V, R=2, P, 2]
    sources[0, 1, 0] += np.array([0.0, 4.0])
    weights = np.array([[3.0, 1.0], [1.0, 1.0]])[..., None]  # [V, R, P]
    pixels, lam = sources.reshape(2, 2, 2), weights.reshape(2, 2)
    s, w = vf.split_sources(pixels, lam, 1)
    np.testing.assert_array_equal(s, sources)
    view = vf.view_fused(s, w)
    np.testing.assert_allclose(view[0, 0], true[0, 0] + [0.0, 1.0])  # 3:1 -> 1 px off
    assert vf.error(view, true) == pytest.approx(0.5)
    assert vf.along_goal(view, true, goal) == pytest.approx(0.5)  # nearer the goal: positive
    assert vf.along_goal(view, true, true) == 0.0  # at the goal there is no direction
    np.testing.assert_allclose(vf.best_source(s, true), true)
    # exact in both views: every plane fusion is exact; the view-0 error is shared out by the plane
    np.testing.assert_allclose(vf.plane_fused(true, matrices, height), true, atol=1e-9)
    plane = vf.plane_fused(view, matrices, height)
    assert 0.0 < vf.error(plane, true) and np.linalg.norm(plane[1, 0] - true[1, 0]) > 1e-3
    trusted = vf.plane_fused(view, matrices, height, np.array([[1e-9], [1.0]]))
    assert vf.error(trusted, true) < 1e-3  # the exact side view carries it
    scores = vf.score_point(pixels, lam, true, goal, matrices, height)
    assert scores["view"] == pytest.approx(0.5) and scores["best_source"] == pytest.approx(0.0, abs=1e-9)
    assert scores["start_reference"] == pytest.approx(0.0, abs=1e-9) and scores["goal_reference"] == pytest.approx(2.0)
    with pytest.raises(ValueError, match=r"do not hold P=2 pixels per source"):
        vf.split_sources(np.zeros((2, 3, 2)), np.ones((2, 3)), 2)


def test_summary_bins_by_distance_and_pairs_episodes():
    vf = _module()

    def q(distance, view, plane_weighted):
        return {"distance": distance, "along_goal": 0.5, **dict.fromkeys(vf.VARIANTS, 1.0), "view": view, "plane_weighted": plane_weighted}

    tasks = [{"points": [q(0.02, 2.0, 1.0), q(0.10, 1.0, 1.0)]}, {"points": [q(0.03, 1.0, 1.5)]}, {"points": [q(0.12, 4.0, 1.0)]}]
    s = vf.summarize(tasks)
    assert s["all"]["replans"] == 4 and s["0-0.05 m"]["replans"] == 2 and s["0.09-inf m"]["replans"] == 2
    assert "0.05-0.09 m" not in s  # no replan there
    near = s["0-0.05 m"]["plane_weighted_minus_view"]
    assert (near["mean"], near["better"], near["worse"]) == (pytest.approx(-0.25), 1, 1)
    assert s["all"]["episodes"] == 3 and s["all"]["view"]["mean"] == pytest.approx(2.0)
    assert "| 0-0.05 m | 2 |" in vf.markdown(s)


def test_the_script_replays_a_two_view_row(tmp_path):
    reg = tiny_registration_checkpoint(tmp_path, cameras=("front", "side"))
    config = write_config(tmp_path / "c.yaml", tmp_path / "out", [{"name": "random", "mode": "random"}], num_tasks=1, max_steps=4)
    cfg = yaml.safe_load(config.read_text())
    cfg["env"]["cameras"] = ["front", "side"]
    cfg["num_gifs"] = 0
    config.write_text(yaml.safe_dump(cfg))
    assert main(["--config", str(config)]) == 0
    out = tmp_path / "fusion.json"
    cmd = [sys.executable, str(SCRIPT), "--config", str(config), "--row", f"{tmp_path / 'out'}:random",
           "--registration_checkpoint", str(reg), "--output", str(out)]
    run = run_python(cmd, timeout=300)
    assert run.returncode == 0, run.stderr
    assert "| all | 3 |" in run.stdout
    (task,) = json.loads(out.read_text())["tasks"]
    assert [p["step"] for p in task["points"]] == [1, 2, 3]  # replan_every 1, the first replan left out
    for p in task["points"]:
        assert all(np.isfinite(p[v]) and p[v] >= 0 for v in _module().VARIANTS)
        assert p["best_source"] <= min(p["start_reference"], p["goal_reference"]) + 1e-9
    bad = run_python([*cmd[:5], f"{tmp_path / 'out'}:registration", *cmd[6:]], timeout=120)
    assert bad.returncode == 2 and "no finished tasks of row 'registration'" in bad.stderr
