"""Planning-readiness probes (vf_lightning.evaluation.ranking, benchmarks/bench_cost_ranking.py)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from config_worker import run_python

import vf_lightning  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from vf_lightning.base import Rollout
from vf_lightning.evaluation.ranking import (
    auc,
    displacement_correlation,
    elite_quality,
    pick_quality,
    probe_task,
    rankdata,
    reference_scores,
    spearman,
    summarize_probes,
)
from vf_lightning.planning.predictor import Predictor

REPO = Path(__file__).resolve().parents[1]


def test_rank_statistics():
    np.testing.assert_allclose(rankdata(np.array([3.0, 1.0, 3.0, 2.0])), [3.5, 1.0, 3.5, 2.0])
    x = np.array([0.1, 0.5, 0.2, 0.9])
    assert spearman(x, x**3) == pytest.approx(1.0)
    assert spearman(x, -x) == pytest.approx(-1.0)
    assert np.isnan(spearman(x, np.ones(4)))
    with pytest.raises(ValueError, match=r"\(4,\) and \(3,\)"):
        spearman(x, x[:3])
    labels = np.array([True, False, True, False])
    assert auc(np.array([2.0, 0.0, 3.0, 1.0]), labels) == 1.0
    assert auc(np.array([0.0, 2.0, 1.0, 3.0]), labels) == 0.0
    assert auc(np.zeros(4), labels) == 0.5
    assert np.isnan(auc(np.arange(4.0), np.ones(4, bool)))
    true = np.array([5.0, 1.0, 3.0, 4.0, 2.0])  # median 3, best 1
    assert pick_quality(true, true) == 1.0
    assert pick_quality(np.array([0.0, 9, 9, 9, 9]), true) == pytest.approx(-1.0)  # picks cost 5
    assert pick_quality(np.array([9.0, 9, 0, 9, 9]), true) == 0.0  # picks the median
    assert np.isnan(pick_quality(true, np.ones(5)))
    assert np.isnan(pick_quality(np.ones(5), true))
    # elites: the true best two cost 1.5 on average, the median 3
    assert elite_quality(true, true, 2) == 1.0
    assert elite_quality(np.array([0.0, 9, 9, 9, 1]), true, 2) == pytest.approx((3 - 3.5) / 1.5)
    with pytest.raises(ValueError, match="num_elites must be in \\[1, 5\\]; got 6"):
        elite_quality(true, true, 6)


def test_displacement_correlation_removes_the_mean_push():
    import torch

    g = torch.Generator().manual_seed(0)
    true = torch.randn(6, 2, 1, 2, generator=g) * 4 + torch.tensor([3.0, -2.0])  # [M, V, P, 2]
    contact = np.ones(6, bool)
    assert displacement_correlation(true, true, contact) == pytest.approx(1.0)
    assert displacement_correlation(0.2 * true + 5.0, true, contact) == pytest.approx(1.0)  # scale and offset do not matter
    assert displacement_correlation(-true, true, contact) == pytest.approx(-1.0)
    # the same (correct on average) push for every sample: no per-sample knowledge, no variance -> NaN
    assert np.isnan(displacement_correlation(true.mean(0, keepdim=True).expand_as(true), true, contact))
    # only the contact samples count; fewer than 3 of them -> NaN
    model = true.clone()
    model[:3] = -true[:3]
    assert displacement_correlation(model, true, np.array([False] * 3 + [True] * 3)) == pytest.approx(1.0)
    assert np.isnan(displacement_correlation(true, true, np.array([True, True] + [False] * 4)))
    # one coordinate unrelated (sign flipped on half the samples), the other exact: mean of 1 and that
    flipped = true.clone()
    flipped[::2, ..., 1] *= -1
    t, f = true[..., 1].flatten(1), flipped[..., 1].flatten(1)
    per = [float(np.corrcoef(f[:, k], t[:, k])[0, 1]) for k in range(2)]
    assert displacement_correlation(flipped, true, contact) == pytest.approx((1.0 + 1.0 + per[0] + per[1]) / 4)


class StaticPredictor(Predictor):
    """A model that never predicts the designated object moving (no contact, ever)."""

    context_frames = 2

    def rollout(self, context, actions, pixel_distributions):
        m, h = actions.shape[:2]
        pd = pixel_distributions.unsqueeze(0).unsqueeze(0).expand(m, h, *pixel_distributions.shape)
        return Rollout(actions=actions, images=None, pixel_distributions=pd.clone())


def _task(seed: int = 1000):
    from vf_lightning.envs import make_env, tasks

    env = make_env(num_objects=1, action_space="xy", seed=seed)
    task = tasks.make_task("push", env, seed)
    oracle_env = make_env(num_objects=1, action_space="xy", seed=seed)
    return env, task, oracle_env


def _probe(model, env, task, oracle_env, **kw):
    from vf_lightning import registry

    cost = registry.build("costs", {"name": "pixel_distance", "final_step_weight": 10.0})
    sampler = registry.build("samplers", {"name": "gaussian", "std": [0.05, 0.05], "action_repeat": 3, "low": [-0.05, -0.05], "high": [0.05, 0.05]})
    return probe_task(model, cost, sampler, env, task, oracle_env, horizon=13, num_samples=24, max_steps=24, probe_every=8, seed=0, **kw)


@pytest.mark.render
def test_the_simulator_ranks_exactly_like_itself_and_a_static_model_at_chance():
    from vf_lightning.planning.predictor import SimulatorPredictor

    env, task, oracle_env = _task()
    from vf_lightning.envs import make_env

    model_env = make_env(num_objects=1, action_space="xy", seed=1000)
    exact = _probe(SimulatorPredictor(model_env), env, task, oracle_env)
    assert [r["step"] for r in exact] == [0, 8, 16]
    with_contact = [r for r in exact if 0 < r["contact_fraction"] < 1]
    assert with_contact, "no probe had samples both reaching and missing the block"
    assert any(np.isfinite(r["elite_quality"]) for r in with_contact)  # NaN is allowed per probe, not everywhere
    for r in with_contact:
        assert r["spearman"] == pytest.approx(1.0)
        assert r["elite_quality"] == pytest.approx(1.0) or np.isnan(r["elite_quality"])
        assert r["contact_auc"] == 1.0
        assert r["direction_cosine"] == pytest.approx(1.0, abs=1e-4)
        assert r["displacement_correlation"] == pytest.approx(1.0, abs=1e-4) or r["contact_fraction"] * 24 < 3
        assert r["model_motion_contact"] == pytest.approx(r["true_motion_contact"], abs=1e-4)
        assert r["model_motion_free"] < 1.0
        assert r["elite_progress_model"] == pytest.approx(r["elite_progress_true"], abs=1e-4)
    # the simulator's elites, picked by the simulator, make progress toward the goal somewhere
    assert max(r["elite_progress_true"] for r in exact) > 0.5

    env, task, oracle_env = _task()
    static = _probe(StaticPredictor(), env, task, oracle_env)
    summary = summarize_probes(static)
    assert summary["contact/contact_auc"] == 0.5
    assert summary["contact/model_motion_contact"] == 0.0
    assert summary["contact/direction_cosine_n"] == 0  # no predicted motion has no direction
    assert summary["contact/displacement_correlation_n"] == 0  # nor a per-sample correlation
    assert summary["all/spearman_n"] == 0  # a constant model cost has no rank correlation
    assert summary["contact/true_motion_contact"] > 1.0
    # a static model prefers no sample: no pick to score
    assert summary["all/elite_quality_n"] == 0 and summary["all/pick_quality_n"] == 0
    rows = [{"spearman": 1.0, "pick_quality": q, "elite_quality": q, "contact_fraction": 0.5, "contact_auc": 1.0,
             "direction_cosine": 1.0, "displacement_correlation": 1.0, "model_motion_contact": 1.0, "model_motion_free": 0.0, "true_motion_contact": 1.0} for q in (-9.0, 0.5, 1.0)]
    s = summarize_probes(rows)
    assert s["all/elite_quality"] == pytest.approx(-2.5) and s["all/elite_quality_median"] == 0.5
    assert s["all/elite_quality_better"] == pytest.approx(2 / 3)


@pytest.mark.render
def test_the_reverse_walk_pushes_the_block_away_from_the_real_goal_and_probes_it():
    from vf_lightning.envs import make_env
    from vf_lightning.evaluation.ranking import mirrored_goal_task
    from vf_lightning.planning.predictor import SimulatorPredictor

    env, task, oracle_env = _task()
    mirrored = mirrored_goal_task(task, env)
    # the mirror goes through the designated pixel, and is clipped to the image
    moved = np.abs(task.goal_pixels - task.designated_pixels).max(axis=-1) > 0
    assert moved.any()
    assert np.all(mirrored.goal_pixels >= 0) and np.all(mirrored.goal_pixels[..., 0] <= env.config.image_height - 1)
    inside = (np.abs(2 * task.designated_pixels - task.goal_pixels - mirrored.goal_pixels) < 1e-9).all(axis=-1)
    assert inside[0].all(), "the first view's mirrored goal should lie in the image for this task"
    obj = task.designated_objects[0]
    goal = task.goal_positions[0, :2]
    start = np.linalg.norm(env.ground_truth().object_positions[obj, :2] - goal)
    model_env = make_env(num_objects=1, action_space="xy", seed=1000)
    from vf_lightning.planning.costs import PixelDistanceCost

    median = PixelDistanceCost(quantile=0.5)
    results = _probe(SimulatorPredictor(model_env), env, task, oracle_env, walk="reverse", extra_costs={"q50": median}, keep_samples=True)
    end = np.linalg.norm(env.ground_truth().object_positions[obj, :2] - goal)
    assert end > start + 0.03, f"the reverse walk should push the block away from the goal: {start:.3f} -> {end:.3f} m"
    assert np.allclose(task.goal_pixels, _task()[1].goal_pixels)  # the probes scored the real goal, untouched
    with_contact = [r for r in results if 0 < r["contact_fraction"] < 1]
    assert with_contact, f"no reverse-walk probe had samples both reaching and missing the block: {[r['contact_fraction'] for r in results]}"
    for r in with_contact:
        assert r["spearman"] == pytest.approx(1.0)
        assert r["q50:spearman"] == pytest.approx(1.0)  # one-hot simulator maps: the median is the distance
    samples = results[0]["samples"]
    assert len(samples["model_cost"]) == len(samples["true_cost"]) == len(samples["actions"]) == 24
    assert np.asarray(samples["true_displacement"]).shape == (24, 2, 1, 2)  # [M, V, P, 2]
    assert np.allclose(np.linalg.norm(samples["goal_direction"], axis=-1), 1.0)
    summary = summarize_probes(results)
    assert "samples" not in summary and summary["all/q50:spearman_n"] >= 1 and "all/q50:elite_quality_better" in summary
    with pytest.raises(ValueError, match="'sideways'"):
        _probe(SimulatorPredictor(model_env), *_task(), walk="sideways")


@pytest.mark.render
def test_bench_cost_ranking_cli_with_the_simulator(tmp_path):
    out = tmp_path / "ranking.json"
    cmd = [sys.executable, "benchmarks/bench_cost_ranking.py", "--checkpoint", "simulator", "--tasks", "0:1", "--probe_every", "20", "--num_samples", "16", "--output", str(out)]
    proc = run_python(cmd, cwd=REPO, timeout=300)
    assert proc.returncode == 0, proc.stderr
    data = json.loads(out.read_text())
    assert data[0]["checkpoint"] == "simulator" and len(data[0]["probes"]) == 3  # steps 0, 20, 40 of 45
    assert data[0]["walk"] == "push"
    assert "spearman" in proc.stdout
    bad = run_python([*cmd[:-2], "--row", "nope"], cwd=REPO, timeout=300)
    assert bad.returncode == 2 and "'nope'" in bad.stderr and "predictor_propagation" in bad.stderr


def test_reference_scores_rank_sample_zero_among_the_others():
    samples = {
        "model_cost": [2.0, 1.0, 3.0, 5.0, 4.0],  # the model ranks the reference second of five
        "true_cost": [0.5, 1.0, 3.0, 5.0, 4.0],  # the simulator: better than every sample
        "model_displacement": [[[[0.0, 2.0]]], *[[[[0.0, 0.0]]]] * 4],  # [M, V=1, P=1, 2]
        "true_displacement": [[[[0.0, -1.0]]], *[[[[0.0, 0.0]]]] * 4],
        "goal_direction": [[[0.0, 1.0]]],
    }
    r = reference_scores(samples, num_elites=1)
    assert r["reference_model_rank"] == 0.25 and r["reference_true_rank"] == 0.0
    assert r["reference_model_elite"] == 0.0  # one sample beats it: not among 1 elite
    assert reference_scores(samples, num_elites=2)["reference_model_elite"] == 1.0
    # median of the others 3.5, best 1: (3.5 - 2) / 2.5 and (3.5 - 0.5) / 2.5
    assert r["reference_model_quality"] == pytest.approx(0.6) and r["reference_true_quality"] == pytest.approx(1.2)
    assert r["reference_progress_model"] == 2.0 and r["reference_progress_true"] == -1.0
    flat = {**samples, "model_cost": [1.0, 2.0, 2.0]}
    assert np.isnan(reference_scores(flat)["reference_model_quality"])
    with pytest.raises(ValueError, match="at least one sample; got 1"):
        reference_scores({"model_cost": [1.0], "true_cost": [1.0]})


@pytest.mark.render
def test_the_replay_walk_follows_the_recorded_episode_and_scores_its_next_actions():
    from vf_lightning.envs import make_env
    from vf_lightning.envs.tasks import scripted_plan
    from vf_lightning.planning.predictor import SimulatorPredictor

    env, task, oracle_env = _task()
    pushed = _probe(SimulatorPredictor(make_env(num_objects=1, action_space="xy", seed=1000)), env, task, oracle_env)
    after_push = env.ground_truth().object_positions.copy()

    env, task, oracle_env = _task()
    plan = scripted_plan(env, task, max_steps=24)  # the calibrated-camera push, as a recorded episode
    results = _probe(SimulatorPredictor(make_env(num_objects=1, action_space="xy", seed=1000)), env, task, oracle_env, walk="replay", replay_actions=plan)
    # the same states as the scripted walk: the block ends where the push left it
    assert np.allclose(env.ground_truth().object_positions, after_push)
    assert [r["step"] for r in results] == [r["step"] for r in pushed] == [0, 8, 16]
    assert "samples" not in results[0]
    for r in results:  # the model is the simulator: it ranks the reference as the simulator does
        assert r["reference_model_rank"] == r["reference_true_rank"]
        assert r["reference_progress_model"] == pytest.approx(r["reference_progress_true"], abs=1e-4)
    # the scripted push moves the block toward the goal: the reference beats most samples
    assert max(r["reference_progress_true"] for r in results) > 1.0
    assert min(r["reference_true_rank"] for r in results) < 0.1
    summary = summarize_probes(results)
    assert summary["all/reference_true_rank_n"] == 3 and "all/reference_model_quality_median" in summary
    pushes = sum(r["reference_progress_true"] > 1.0 for r in results)
    assert 1 <= summary["reference_push/probes"] == pushes
    assert summarize_probes(results, reference_push_px=1e6)["reference_push/probes"] == 0
    assert "reference_push/probes" not in summarize_probes(pushed)  # no reference: no such scope

    env, task, oracle_env = _task()
    model = SimulatorPredictor(make_env(num_objects=1, action_space="xy", seed=1000))
    with pytest.raises(ValueError, match=r"\[>= 24 steps, 2\].*\(10, 2\)"):
        _probe(model, env, task, oracle_env, walk="replay", replay_actions=plan[:10])
    with pytest.raises(ValueError, match="exactly when walk is 'replay'"):
        _probe(model, env, task, oracle_env, walk="replay")
    with pytest.raises(ValueError, match="exactly when walk is 'replay'"):
        _probe(model, env, task, oracle_env, replay_actions=plan)


@pytest.mark.render
def test_bench_cost_ranking_replays_a_rows_recorded_episodes(tmp_path):
    from vf_lightning.envs.tasks import scripted_plan

    env, task, _ = _task(1000)
    plan = scripted_plan(env, task, max_steps=45)
    rows = tmp_path / "bench" / "tasks" / "oracle"
    rows.mkdir(parents=True)
    (rows / "0000.json").write_text(json.dumps({"task_index": 0, "success": True, "actions": plan.tolist()}))
    (rows / "0001.json").write_text(json.dumps({"task_index": 1, "success": False, "actions": plan.tolist()}))
    out = tmp_path / "replay.json"
    cmd = [sys.executable, "benchmarks/bench_cost_ranking.py", "--checkpoint", "simulator", "--tasks", "0:2", "--probe_every", "20",
           "--num_samples", "8", "--replay", f"{tmp_path / 'bench'}:oracle", "--replay_successes", "--output", str(out)]
    proc = run_python(cmd, cwd=REPO, timeout=300)
    assert proc.returncode == 0, proc.stderr
    data = json.loads(out.read_text())[0]
    assert data["walk"] == "replay" and data["tasks"] == [0]  # task 1 failed: left out
    assert len(data["probes"]) == 3 and "reference_model_rank" in data["probes"][0]
    assert "reference (the replayed row's next actions)" in proc.stdout
    (rows / "0000.json").write_text(json.dumps({"task_index": 0, "success": True}))
    bad = run_python(cmd, cwd=REPO, timeout=300)
    assert bad.returncode == 2 and "has no 'actions'" in bad.stderr and "0000.json" in bad.stderr
    (rows / "0000.json").write_text(json.dumps({"task_index": 0, "success": True, "actions": plan.tolist()}))
    missing = run_python([*cmd[:-5], "--tasks", "0:3", "--replay", f"{tmp_path / 'bench'}:oracle"], cwd=REPO, timeout=300)
    assert missing.returncode == 2 and "no result for task 2" in missing.stderr


def test_replay_by_outcome_groups_the_probes_by_another_rows_outcome_classes(tmp_path):
    def probe(task, step, progress, rank):
        return {"task_index": task, "step": step, "reference_progress_true": progress, "reference_progress_model": progress / 2,
                "reference_model_rank": rank, "reference_true_rank": 0.0, "reference_model_elite": float(rank < 0.1)}

    probes = [probe(0, 0, 5.0, 0.8), probe(0, 6, 4.0, 0.4), probe(0, 12, 0.0, 0.0), probe(1, 0, 6.0, 0.0)]
    (tmp_path / "p.json").write_text(json.dumps([{"probes": probes}]))
    row = tmp_path / "bench" / "tasks" / "gt"
    row.mkdir(parents=True)
    (row / "0000.json").write_text(json.dumps({"task_index": 0, "success": False, "initial_distance": 0.1, "final_distance": 0.1}))
    (row / "0001.json").write_text(json.dumps({"task_index": 1, "success": True, "initial_distance": 0.1, "final_distance": 0.01}))
    cmd = [sys.executable, "benchmarks/replay_by_outcome.py", "--probes", str(tmp_path / "p.json"), "--row", f"{tmp_path / 'bench'}:gt",
           "--output", str(tmp_path / "g.json")]
    proc = run_python(cmd, cwd=REPO, timeout=120)
    assert proc.returncode == 0, proc.stderr
    groups = json.loads((tmp_path / "g.json").read_text())
    assert groups["pushing"]["probes"] == 3 and groups["still"]["probes"] == 1
    assert groups["pushing/untouched"]["model_rank"] == pytest.approx(0.6)  # task 0 never moved: untouched
    assert groups["first_push/untouched"]["model_rank"] == 0.8  # its first pushing probe, step 0
    assert groups["pushing/success"]["model_elite"] == 1.0 and groups["pushing/short"]["probes"] == 0
    assert "| pushing/untouched | 2 (1) | 0.60 (0.60) | 0 % | +2.25 / +4.50 |" in proc.stdout
    (row / "0001.json").unlink()
    bad = run_python(cmd, cwd=REPO, timeout=120)
    assert bad.returncode == 2 and "no result for the probed tasks [1]" in bad.stderr
