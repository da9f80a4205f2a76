"""``python -m vf_lightning evaluate``: the CLI end to end, resume, shards + merge."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from evaluate_helpers import write_config

from vf_lightning.evaluation.benchmark import main

REPO = Path(__file__).resolve().parents[1]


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


@pytest.fixture(scope="module")
def tiny_registration(tmp_path_factory):
    import torch
    from evaluate_helpers import tiny_registration_checkpoint

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return tiny_registration_checkpoint(tmp_path_factory.mktemp("reg"))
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
    assert task["planning_seconds"] > 0 and isinstance(task["success"], bool) and isinstance(task["success_pixels"], bool)
    assert task["planning_cpu_seconds"] > 0 and "s/replan (CPU " in proc.stdout
    # how much the first CEM iteration's costs separated the samples (finite for a planning row)
    assert task["cost_spread"] >= 0 and task["cost_spread_relative"] >= 0
    assert task["predicted_pixel_motion_max"] >= task["predicted_pixel_motion"] >= 0
    # one trace entry per replan: the distance before it, and the tracker's pixel error
    trace = task["trace"]
    assert [e["step"] for e in trace] == [0.0, 1.0]
    assert trace[0]["distance"] == pytest.approx(task["initial_distance"]) and trace[0]["tracker_error"] == 0.0
    assert 0.0 <= trace[1]["tracker_error"] == pytest.approx(task["tracker_error"]) == pytest.approx(task["tracker_error_max"])
    summary = json.loads((out / "results.json").read_text())
    assert summary["rows"]["predictor_propagation"]["num_tasks"] == 1
    assert summary["rows"]["predictor_propagation"]["tracker_error"] == pytest.approx(task["tracker_error"])
    assert summary["rows"]["predictor_propagation"]["planning_cpu_seconds_per_replan"] == pytest.approx(task["planning_cpu_seconds"] / 2)
    assert summary["missing_tasks"]["predictor_propagation"] == [1, 2, 3]
    assert (out / "results.md").read_text().startswith("## push")
    gif = out / "gifs" / "predictor_propagation_0000.gif"
    assert gif.is_file() and gif.stat().st_size > 0


def test_a_list_of_checkpoints_plans_with_their_ensemble(tmp_path, tiny_checkpoint):
    """``--predictor.checkpoint '[A, B]'`` on the command line plans with the ensemble of the
    two networks: on the same task and seeds it executes other actions than A alone and B
    alone (B is A with perturbed weights), an ensemble of two copies of A acts as A, and a bad
    list is refused before anything runs."""
    import torch

    from vf_lightning.evaluation.benchmark import ModelConfig, video_predictor
    from vf_lightning.planning.predictor import EnsemblePredictor

    other = tmp_path / "perturbed.ckpt"
    ckpt = torch.load(tiny_checkpoint, map_location="cpu", weights_only=False)
    gen = torch.Generator().manual_seed(0)
    ckpt["state_dict"] = {k: v + 0.05 * v.std().nan_to_num() * torch.randn(v.shape, generator=gen) if v.is_floating_point() and v.numel() > 1 else v
                          for k, v in ckpt["state_dict"].items()}
    torch.save(ckpt, other)
    # the goal-image cost reads the predicted frames, which the two networks predict differently
    rows = [{"name": "gt", "tracker": "ground_truth", "cost": {"name": "image_mse"}}]
    executed = {}

    def config_for(name: str, checkpoint) -> Path:  # 16 samples, 2 iterations: a pick among many
        path = write_config(tmp_path / f"{name}.yaml", tmp_path / name, rows, tiny_checkpoint)
        cfg = yaml.safe_load(path.read_text())
        cfg["planner"]["optimizer"].update(num_samples=16, num_elites=4, num_iterations=2)
        cfg["predictor"]["checkpoint"] = checkpoint if isinstance(checkpoint, list) else str(checkpoint)
        path.write_text(yaml.safe_dump(cfg))
        return path

    for name, checkpoint in (("a", tiny_checkpoint), ("b", other)):
        config = config_for(name, checkpoint)
        assert main(["--config", str(config), "--tasks", "0", "--num_gifs", "0"]) == 0
        executed[name] = json.loads((tmp_path / name / "tasks" / "gt" / "0000.json").read_text())["actions"]
    config = config_for("ens", tiny_checkpoint)
    env = {**os.environ, "WANDB_MODE": "disabled", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    proc = subprocess.run(
        [sys.executable, "-m", "vf_lightning", "evaluate", "--config", str(config), "--tasks", "0", "--num_gifs", "0",
         "--predictor.checkpoint", f"[{tiny_checkpoint}, {other}]"],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert f"row gt: plans with the ensemble of 2 predictors ['{tiny_checkpoint}', '{other}']" in proc.stdout
    task = json.loads((tmp_path / "ens" / "tasks" / "gt" / "0000.json").read_text())
    assert task["num_replans"] == 2
    assert executed["a"] != executed["b"] and task["actions"] not in (executed["a"], executed["b"])
    # two copies of A (the YAML list form): the mean of equal rollouts is A's, so are the actions
    copy = tmp_path / "copy.ckpt"
    copy.write_bytes(Path(tiny_checkpoint).read_bytes())
    config = config_for("twice", [str(tiny_checkpoint), str(copy)])
    assert main(["--config", str(config), "--tasks", "0", "--num_gifs", "0"]) == 0
    twice = json.loads((tmp_path / "twice" / "tasks" / "gt" / "0000.json").read_text())["actions"]
    assert torch.allclose(torch.tensor(twice), torch.tensor(executed["a"]), atol=1e-5)
    assert isinstance(video_predictor(ModelConfig(), [str(tiny_checkpoint), str(other)]), EnsemblePredictor)
    with pytest.raises(ValueError, match=r"row 'x': an ensemble checkpoint list needs at least 2 paths; got \[.*tiny_sna.ckpt'\]"):
        video_predictor(ModelConfig(), [str(tiny_checkpoint)], "row 'x'")
    with pytest.raises(ValueError, match="lists .*tiny_sna.ckpt.* more than once"):
        video_predictor(ModelConfig(), [str(tiny_checkpoint), str(other), str(tiny_checkpoint)])
    with pytest.raises(FileNotFoundError, match="nowhere.ckpt"):
        video_predictor(ModelConfig(), [str(tiny_checkpoint), str(tmp_path / "nowhere.ckpt")])
    bad = subprocess.run(
        [sys.executable, "-m", "vf_lightning", "evaluate", "--config", str(config), "--tasks", "0", "--output_dir", str(tmp_path / "bad"),
         "--predictor.checkpoint", f"[{tiny_checkpoint}, {tiny_checkpoint}]"],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=600,
    )
    assert bad.returncode == 2 and "more than once" in bad.stderr
    assert not (tmp_path / "bad" / "tasks").exists()


def test_predictor_adaptation_from_the_command_line_adapts_each_replan_and_keeps_old_fingerprints(tmp_path, tiny_checkpoint):
    """``--predictor.adaptation '{steps: 2, lr: 0.01}'`` wraps the checkpoint in an
    AdaptivePredictor: every replan after the first records its adaptation losses in the task's
    trace; results written without the option keep their fingerprint; an ensemble is refused."""
    from vf_lightning.evaluation import benchmark as bm
    from vf_lightning.evaluation.benchmark import ModelConfig, video_predictor
    from vf_lightning.planning.adaptation import AdaptivePredictor

    rows = [{"name": "gt", "tracker": "ground_truth", "cost": {"name": "pixel_distance"}}]
    config = write_config(tmp_path / "tiny.yaml", tmp_path / "out", rows, tiny_checkpoint, max_steps=4)
    assert main(["--config", str(config), "--tasks", "0", "--num_gifs", "0", "--predictor.adaptation", "{steps: 2, lr: 0.001}"]) == 0
    task = json.loads((tmp_path / "out" / "tasks" / "gt" / "0000.json").read_text())
    trace = task["trace"]
    assert [e["step"] for e in trace] == [0.0, 1.0, 2.0, 3.0]
    assert "adapt_loss" not in trace[0] and "adapt_loss" not in trace[1]  # fewer than 3 frames: nothing to learn from
    for entry in trace[2:]:
        assert entry["adapt_seconds"] > 0 and entry["adapt_loss"] > 0 and entry["adapt_loss_last"] > 0 and entry["adapt_track_px"] >= 0
    cfg, _ = bm.parse_config(["--config", str(config)])
    assert "adaptation" not in bm._predictor_fingerprint(cfg.predictor)
    adapted, _ = bm.parse_config(["--config", str(config), "--predictor.adaptation", "{steps: 2}"])
    assert bm._fingerprint(cfg, cfg.rows[0], 0) != bm._fingerprint(adapted, adapted.rows[0], 0)
    assert isinstance(video_predictor(ModelConfig(adaptation={"steps": 1}), str(tiny_checkpoint)), AdaptivePredictor)
    with pytest.raises(ValueError, match="predictor.adaptation adapts one checkpoint; got an ensemble of 2"):
        video_predictor(ModelConfig(adaptation={"steps": 1}), [str(tiny_checkpoint), str(config)])
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['stepz'\]"):
        video_predictor(ModelConfig(adaptation={"stepz": 1}), str(tiny_checkpoint))


def recording_trackers(monkeypatch) -> list:
    """Every tracker ``evaluate`` builds, in order (trackers.build_tracker wrapped)."""
    from vf_lightning.planning import trackers

    built = []
    build = trackers.build_tracker

    def recording(*args, **kwargs):
        built.append(build(*args, **kwargs))
        return built[-1]

    monkeypatch.setattr(trackers, "build_tracker", recording)
    return built


def registration_config(tmp_path, out, rows, checkpoint, registration, **kwargs) -> Path:
    config = write_config(tmp_path / "reg.yaml", out, rows, checkpoint, **kwargs)
    cfg = yaml.safe_load(config.read_text())
    cfg["registration"] = {"checkpoint": str(registration)}
    cfg["num_gifs"] = 0
    config.write_text(yaml.safe_dump(cfg))
    return config


def test_registration_row_plans_with_start_and_goal_registration(tmp_path, tiny_checkpoint, tiny_registration, monkeypatch):
    import math

    from vf_lightning.planning.trackers import RegistrationTracker

    built = recording_trackers(monkeypatch)
    out = tmp_path / "out"
    rows = [
        {"name": "registration", "tracker": "registration", "cost": {"name": "registration"}},
        # the simulator as the model with the registration tracker (push suites' simulator_registration)
        {"name": "sim_registration", "model": "simulator", "tracker": "registration", "cost": {"name": "registration"}},
    ]
    config = registration_config(tmp_path, out, rows, tiny_checkpoint, tiny_registration)
    assert main(["--config", str(config), "--tasks", "1"]) == 0
    # one tracker per row's task: registration to the start and to the goal image (R = 2 sources)
    assert len(built) == 2 and all(isinstance(t, RegistrationTracker) for t in built)
    for tracker in built:
        assert tracker.use_start and tracker.use_goal and tracker.num_sources == 2 and tracker.search_centre == "reference"
        assert tracker.references.shape[0] == 2  # [R = start + goal, V, C, H, W]
    for row in ("registration", "sim_registration"):
        task = json.loads((out / "tasks" / row / "0001.json").read_text())
        assert task["num_replans"] == 2 and task["seed"] == 1001 and task["planning_seconds"] > 0
        assert str(tiny_registration) in task["checkpoints"] and len(task["checkpoints"][str(tiny_registration)]) == 64
        if row == "registration":
            assert str(tiny_checkpoint) in task["checkpoints"]
        # the registration estimate is scored against the simulator's pixel after the first replan
        trace = task["trace"]
        assert trace[0]["tracker_error"] == 0.0 and math.isfinite(trace[1]["tracker_error"]) and trace[1]["tracker_error"] >= 0.0
        assert task["tracker_error"] == pytest.approx(trace[1]["tracker_error"])
    assert not (out / "gifs").exists()


def test_a_registration_row_on_multiobj_tasks_scores_both_designated_pixels(tmp_path, tiny_checkpoint, tiny_registration, monkeypatch):
    """multiobj: two designated pixels (P = 2), so the registration tracker returns R * P = 4
    estimates per view. The trace's tracker error used to subtract [V, 4, 2] from the
    simulator's [V, 2, 2] pixels and abort ``evaluate``; it is the mean over views, sources and
    pixels of each source's distance to its own pixel's true position."""
    import math

    import torch

    from vf_lightning.evaluation.benchmark import tracker_error

    built = recording_trackers(monkeypatch)
    out = tmp_path / "out"
    rows = [{"name": "registration", "tracker": "registration", "cost": {"name": "registration"}}]
    config = registration_config(tmp_path, out, rows, tiny_checkpoint, tiny_registration)
    cfg = yaml.safe_load(config.read_text())
    cfg["suite"]["families"] = [{"name": "multiobj", "num_tasks": 1}]
    cfg["env"]["num_objects"] = 2
    config.write_text(yaml.safe_dump(cfg))
    assert main(["--config", str(config), "--tasks", "0"]) == 0
    (tracker,) = built
    assert tracker.reference_points.shape[:3] == (2, 1, 2)  # [R, V, P = 2]
    task = json.loads((out / "tasks" / "registration" / "0000.json").read_text())
    assert task["family"] == "multiobj" and task["num_replans"] == 2 and task["steps"] == 2
    trace = task["trace"]
    assert trace[0]["tracker_error"] == 0.0 and math.isfinite(trace[1]["tracker_error"]) and trace[1]["tracker_error"] >= 0.0
    # the definition, by hand: R = 2 sources, source-major (entry s * P + p is source s of pixel p)
    estimated = torch.tensor([[[1.0, 1.0], [10.0, 10.0], [4.0, 5.0], [10.0, 13.0]]])  # [V=1, R*P=4, 2]
    true = torch.tensor([[[1.0, 1.0], [10.0, 10.0]]])  # [V=1, P=2, 2]
    assert tracker_error(estimated, true) == pytest.approx((0.0 + 0.0 + 5.0 + 3.0) / 4)
    # one source (P = 2), or one pixel shared by R sources (P = 1): bit for bit the broadcast
    # difference that the archived rows were scored with
    noisy = torch.rand(2, 6, 2, generator=torch.Generator().manual_seed(0)) * 40
    for est, truth in ((noisy[:, :2], noisy[:, 2:4]), (noisy, noisy[:, :1] + 1.5), (noisy[:, :1], noisy[:, 1:2])):
        assert tracker_error(est, truth) == float((est - truth).norm(dim=-1).mean())
    assert tracker_error(estimated[:, [0, 2]], true[:, :1]) == pytest.approx((0.0 + 5.0) / 2)
    with pytest.raises(ValueError, match=r"estimated pixels \(1, 3, 2\) do not match the true pixels \(1, 2, 2\)"):
        tracker_error(estimated[:, :3], true)


def test_relative_rows_plan_with_the_tasks_examples_and_the_simulator_renders_for_the_classifier(tmp_path, tiny_checkpoint, capsys):
    from evaluate_helpers import tiny_caml_checkpoint

    caml = tiny_caml_checkpoint(tmp_path)
    rows = [
        # the simulator as the model with an image-only cost: it must render its futures
        {"name": "simulator_classifier", "model": "simulator", "cost": {"name": "classifier", "checkpoint": str(caml), "mode": "neg_log"}},
        {"name": "pixel_error", "cost": {"name": "image_mse", "reference": "nearest_example"}},
    ]
    out = tmp_path / "out"
    config = write_config(tmp_path / "rel.yaml", out, rows, tiny_checkpoint)
    cfg = yaml.safe_load(config.read_text())
    cfg["suite"]["families"] = [{"name": "relative", "num_tasks": 2, "options": {"num_goal_examples": 3}}]
    cfg["env"]["num_objects"] = 2
    config.write_text(yaml.safe_dump(cfg))
    assert main(["--config", str(config), "--tasks", "0"]) == 0
    # the classifier's checkpoint is checked against the suite's scene (this one records none)
    assert f"warning: row simulator_classifier: cost: {caml} does not record the scene" in capsys.readouterr().out
    for row in ("simulator_classifier", "pixel_error"):
        task = json.loads((out / "tasks" / row / "0000.json").read_text())
        assert task["family"] == "relative" and task["num_replans"] == 2 and task["planning_seconds"] > 0
        # the arrangement asked for and reached, at the start and the end
        assert 0 <= task["direction"] < 8 and 0 <= task["final_direction_reached"] < 8
        assert task["success"] == (task["final_direction_reached"] == task["direction"] and 0.05 <= task["final_pair_distance"] <= 0.2)
        assert task["initial_success"] == (task["initial_direction_reached"] == task["direction"] and 0.05 <= task["initial_pair_distance"] <= 0.2)


def test_goal_examples_are_the_tasks_own_or_its_goal_image():
    import numpy as np
    import torch

    from vf_lightning.envs import make_env
    from vf_lightning.envs import tasks as env_tasks
    from vf_lightning.evaluation.benchmark import goal_examples_of

    env = make_env(num_objects=2, cameras=("front",), seed=0)
    rel = env_tasks.make_task("relative", env, seed=3000)
    ex = goal_examples_of(rel, None)
    assert ex.shape == (5, 1, 3, 48, 64) and ex.dtype == torch.float32
    np.testing.assert_allclose(ex[2, 0].permute(1, 2, 0).numpy() * 255.0, rel.goal_examples[2, 0], atol=1e-3)
    push = env_tasks.make_task("push", env, seed=1000)
    goal = torch.as_tensor(push.goal_images).permute(0, 3, 1, 2).float() / 255.0
    assert torch.equal(goal_examples_of(push, goal), goal.unsqueeze(0))
    assert goal_examples_of(push, None) is None


def test_goal_image_row_on_a_relative_task_needs_no_tracker(tmp_path, tiny_checkpoint, monkeypatch):
    built = recording_trackers(monkeypatch)
    out = tmp_path / "out"
    config = write_config(tmp_path / "rel.yaml", out, [{"name": "pixel_error", "cost": {"name": "image_mse"}}], tiny_checkpoint)
    cfg = yaml.safe_load(config.read_text())
    cfg["suite"]["families"] = [{"name": "relative", "num_tasks": 2}]
    cfg["env"]["num_objects"] = 2
    config.write_text(yaml.safe_dump(cfg))
    assert main(["--config", str(config), "--tasks", "0"]) == 0
    task = json.loads((out / "tasks" / "pixel_error" / "0000.json").read_text())
    assert task["family"] == "relative" and task["num_replans"] == 2
    assert "stationary_pixel_improvement" in task  # object 1 is the anchor that must stay
    assert built == []  # image_mse reads no designated pixels: no tracker was built or updated
    assert math.isnan(task["tracker_error"]) and all(math.isnan(e["tracker_error"]) for e in task["trace"][1:])


def test_the_multitask_suite_plans_push_lift_and_cloth_with_one_two_view_grasp_model(tmp_path):
    """configs/benchmark/multitask_cpu.yaml as shipped, cut to one task of each family and two
    steps: the scripted baseline, visual MPC with a (tiny) 5-d two-view model and the oracle
    all run the push, lift and cloth-fold tasks, each task records its family, and every
    family gets its rollout GIF."""
    import torch
    from evaluate_helpers import real_play_windows
    from lightning.pytorch import Trainer

    from vf_lightning.models.sna import SNAPredictor
    from vf_lightning.models.video_prediction import VideoPredictionModule

    torch.manual_seed(0)
    windows = real_play_windows(cameras=("front", "side"))
    for w in windows:  # xy pushes as (dx, dy, dz=0, dyaw=0, grasp=0): only the shapes matter here
        w["actions"] = torch.cat((w["actions"], torch.zeros(len(w["actions"]), 3)), dim=1)
    module = VideoPredictionModule(net=SNAPredictor(action_dim=5, variant="dna", ngf=4, lstm_kernel_size=3), tv_weight=0.0)
    trainer = Trainer(max_steps=1, logger=False, enable_checkpointing=False, enable_progress_bar=False,
                      enable_model_summary=False, accelerator="cpu", num_sanity_val_steps=0, limit_val_batches=0)
    trainer.fit(module, train_dataloaders=torch.utils.data.DataLoader(windows, batch_size=2))
    checkpoint = tmp_path / "tiny_multitask.ckpt"
    trainer.save_checkpoint(checkpoint)

    cfg = yaml.safe_load((REPO / "configs/benchmark/multitask_cpu.yaml").read_text())
    assert [f["name"] for f in cfg["suite"]["families"]] == ["push", "lift", "cloth_fold"]
    for family in cfg["suite"]["families"]:
        family["num_tasks"] = 1
    cfg["suite"]["max_steps"] = 2
    cfg["predictor"]["checkpoint"] = str(checkpoint)
    cfg["planner"].update(horizon=3, replan_every=1)
    cfg["planner"]["optimizer"].update(name="cem", num_samples=4, num_elites=2, num_iterations=1)
    cfg["planner"]["optimizer"].pop("population_decay")
    cfg["rows"] = [r for r in cfg["rows"] if r["name"] in ("calibrated_camera", "visual_mpc", "simulator_oracle")]
    cfg.update(output_dir=str(tmp_path / "out"), num_gifs=1, loggers=[])
    config = tmp_path / "multitask.yaml"
    config.write_text(yaml.safe_dump(cfg))
    assert main(["--config", str(config)]) == 0
    for row in ("calibrated_camera", "visual_mpc", "simulator_oracle"):
        tasks = [json.loads((tmp_path / "out" / "tasks" / row / f"{i:04d}.json").read_text()) for i in range(3)]
        assert [t["family"] for t in tasks] == ["push", "lift", "cloth_fold"], row
        assert all(t["steps"] == 2 for t in tasks), row
        if row != "calibrated_camera":
            assert all(t["num_replans"] == 2 and t["planning_seconds"] > 0 for t in tasks), row
    table = (tmp_path / "out" / "results.md").read_text()
    assert table.startswith("## multitask")
    # each skill on its own: successes per family, next to the pixel criterion and the distance
    assert "| row | push | lift | cloth_fold |" in table
    summary = json.loads((tmp_path / "out" / "results.json").read_text())["rows"]["calibrated_camera"]
    assert {name: f["num_tasks"] for name, f in summary["families"].items()} == {"push": 1, "lift": 1, "cloth_fold": 1}
    # num_gifs counts per family: one rollout of each skill per planning row
    gifs = sorted(p.name for p in (tmp_path / "out" / "gifs").iterdir())
    assert gifs == [f"{row}_{i:04d}.gif" for row in ("simulator_oracle", "visual_mpc") for i in range(3)]


def test_resume_and_merge_refuse_results_of_an_overwritten_checkpoint(tmp_path, tiny_checkpoint, capsys):
    """Each task result records the SHA-256 of the checkpoint its row loaded. A resume after
    the file was overwritten (``last.ckpt`` after more training) refuses to add tasks of the
    new model to the old ones; a merge refuses results of two versions; results written
    before the hash was recorded resume with a warning. The fingerprint does not change."""
    import shutil

    import torch

    from vf_lightning.checkpoints import sha256

    ckpt = tmp_path / "last.ckpt"
    shutil.copyfile(tiny_checkpoint, ckpt)
    out = tmp_path / "out"
    rows = [{"name": "gt", "tracker": "ground_truth", "cost": {"name": "pixel_distance"}}]
    config = write_config(tmp_path / "c.yaml", out, rows, ckpt, num_tasks=2, max_steps=1)
    base = ["--config", str(config), "--num_gifs", "0"]
    assert main([*base, "--tasks", "0"]) == 0
    first = out / "tasks" / "gt" / "0000.json"
    old_sha = sha256(ckpt)
    assert json.loads(first.read_text())["checkpoints"] == {str(ckpt): old_sha}

    blob = torch.load(ckpt, map_location="cpu", weights_only=False)  # "more training": other weights
    blob["state_dict"] = {k: v + 0.01 if v.is_floating_point() else v for k, v in blob["state_dict"].items()}
    torch.save(blob, ckpt)
    new_sha = sha256(ckpt)
    assert new_sha != old_sha
    capsys.readouterr()
    assert main(base) == 2
    err = capsys.readouterr().err
    assert f"{first} was made with checkpoint '{ckpt}' of sha256 {old_sha}, but the file {ckpt} now has sha256 {new_sha}" in err
    assert not (out / "tasks" / "gt" / "0001.json").exists()

    # a result from before the hash was recorded: accepted, with a warning
    data = json.loads(first.read_text())
    del data["checkpoints"]
    first.write_text(json.dumps(data))
    assert main(base) == 0
    log = capsys.readouterr().out
    assert f"warning: row gt: 1 finished task(s) do not record which checkpoint ['{ckpt}'] they were made with" in log
    assert "row gt: 1 of 2 tasks already done, 1 to run" in log
    assert json.loads((out / "tasks" / "gt" / "0001.json").read_text())["checkpoints"] == {str(ckpt): new_sha}

    # merge: a shard made elsewhere with another version of the checkpoint
    shard = tmp_path / "shard" / "tasks" / "gt"
    shard.mkdir(parents=True)
    other = json.loads((out / "tasks" / "gt" / "0001.json").read_text())
    other["checkpoints"] = {str(ckpt): "f" * 64}
    (shard / "0001.json").write_text(json.dumps(other))
    merge = [*base, "--merge", "true", "--output_dir", str(tmp_path / "merged")]
    assert main([*merge, "--merge_from", str(tmp_path / "shard")]) == 2
    assert f"{shard / '0001.json'} was made with checkpoint '{ckpt}' of sha256 {'f' * 64}, but the file {ckpt} now has sha256 {new_sha}" in capsys.readouterr().err
    ckpt.unlink()  # merged on a machine without the checkpoint: the results must agree among themselves
    assert main([*merge, "--merge_from", str(out), str(tmp_path / "shard")]) == 2
    err = capsys.readouterr().err
    assert f"{shard / '0001.json'} was made with checkpoint '{ckpt}' of sha256 {'f' * 64}, but {out / 'tasks' / 'gt' / '0001.json'} has sha256 {new_sha}" in err
    assert not (tmp_path / "merged").exists()  # a refused merge writes nothing
    assert main([*merge, "--merge_from", str(out)]) == 0
    assert json.loads((tmp_path / "merged" / "results.json").read_text())["rows"]["gt"]["num_tasks"] == 2
