"""``evaluate`` bookkeeping on real tasks: resume, shards + merge, bad arguments (fast rows only)."""

from __future__ import annotations

import json
import math

import pytest
from config_worker import run_python
from evaluate_helpers import FAST_ROWS, write_config

from vf_lightning.evaluation.benchmark import OUTCOMES, main
from vf_lightning.logging.video import tensorboard_video_supported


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
    oracle = json.loads((out / "tasks" / "oracle" / "0000.json").read_text())
    assert oracle["task_index"] == 0
    # the ground-truth tracker is the simulator's pixel: no tracker error at any replan
    assert len(oracle["trace"]) == oracle["num_replans"] > 1 and oracle["tracker_error_max"] == 0.0
    # a bigger suite (same tasks, more of them) reuses what is done
    bigger = write_config(tmp_path / "c3.yaml", out, FAST_ROWS, num_tasks=6)
    capsys.readouterr()
    assert main(["--config", str(bigger), "--tasks", "0:2"]) == 0
    assert "row random: 2 of 2 tasks already done, 0 to run" in capsys.readouterr().out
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


def test_results_go_to_the_configured_loggers(tmp_path):
    import yaml

    config = write_config(tmp_path / "c.yaml", tmp_path / "out", FAST_ROWS[:1])
    cfg = yaml.safe_load(config.read_text())
    cfg["loggers"] = [{"class_path": "lightning.pytorch.loggers.CSVLogger", "init_args": {"save_dir": str(tmp_path / "logs"), "name": "bench"}}]
    config.write_text(yaml.safe_dump(cfg))
    assert main(["--config", str(config), "--tasks", "0:2"]) == 0
    (metrics,) = (tmp_path / "logs" / "bench").rglob("metrics.csv")
    text = metrics.read_text()
    assert "random/final_distance" in text and "summary/random/success_rate" in text
    # a resume (tasks 0-1 done, 2 to run) logs the finished tasks too: its run shows all three
    assert main(["--config", str(config), "--tasks", "0:3"]) == 0
    import csv

    with open(tmp_path / "logs" / "bench" / "version_1" / "metrics.csv") as fh:
        logged = {int(r["step"]) for r in csv.DictReader(fh) if r.get("random/final_distance")}
    assert logged == {0, 1, 2}
    assert main(["--config", str(config), "--tasks", "0:4", "--jobs", "2"]) == 0  # and with workers
    with open(tmp_path / "logs" / "bench" / "version_2" / "metrics.csv") as fh:
        logged = {int(r["step"]) for r in csv.DictReader(fh) if r.get("random/final_distance")}
    assert logged == {0, 1, 2, 3}


@pytest.fixture
def fresh_wandb_run():
    """No W&B run left over from another test in this process (the logger would reuse it)."""
    import wandb

    wandb.finish()
    yield
    wandb.finish()


@pytest.mark.parametrize("jobs", [1, 2])
def test_rollout_videos_go_to_tensorboard_and_wandb(tmp_path, capsys, jobs, fresh_wandb_run):

    import yaml
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    config = write_config(tmp_path / "c.yaml", tmp_path / "out", FAST_ROWS, num_tasks=2)
    cfg = yaml.safe_load(config.read_text())
    cfg["num_gifs"] = 1
    cfg["gif_fps"] = 10
    cfg["loggers"] = [
        {"class_path": "lightning.pytorch.loggers.TensorBoardLogger", "init_args": {"save_dir": str(tmp_path / "tb"), "name": "bench"}},
        {"class_path": "lightning.pytorch.loggers.WandbLogger", "init_args": {"save_dir": str(tmp_path / "wb"), "offline": True}},
    ]
    config.write_text(yaml.safe_dump(cfg))
    assert main(["--config", str(config), "--jobs", str(jobs)]) == 0
    gif = tmp_path / "out" / "gifs" / "oracle_0000.gif"
    assert gif.is_file() and not (tmp_path / "out" / "gifs" / "oracle_0001.gif").exists()
    from PIL import Image

    with Image.open(gif) as im:  # gif_fps: 10 frames a second
        im.seek(1)
        assert im.info["duration"] == 100
    (run,) = (tmp_path / "tb" / "bench").iterdir()
    events = EventAccumulator(str(run), size_guidance={"images": 0, "scalars": 0}).Reload()
    moviepy = tensorboard_video_supported()  # add_video (a GIF image summary), else a film strip
    tag = "oracle/rollout" if moviepy else "oracle/rollout_filmstrip"
    assert events.Tags()["images"] == [tag]  # the first task of the MPC row only
    (image,) = events.Images(tag)
    assert image.step == 0
    if not moviepy:
        assert image.width > image.height  # the frames side by side
    scalars = set(events.Tags()["scalars"])
    assert {"oracle/success", "random/success", "summary/oracle/success_rate"} <= scalars
    # the planning diagnostics and the standard errors reach the loggers too, not only the JSON
    assert {"oracle/num_replans", "oracle/planning_seconds", "oracle/tracker_error", "oracle/cost_spread_relative",
            "summary/oracle/success_rate_se", "summary/random/num_tasks"} <= scalars
    assert events.Scalars("random/num_replans")[0].value == 0
    assert "random/tracker_error" not in scalars  # a random row tracks nothing: no figure, not a NaN
    assert events.Scalars("oracle/num_replans")[0].value >= 1
    assert "summary/results/text_summary" in events.Tags()["tensors"]  # the Markdown table as text
    (text,) = events.Tensors("summary/results/text_summary")
    assert b"| oracle |" in text.tensor_proto.string_val[0]
    media = list((tmp_path / "wb").rglob("media/videos/oracle/rollout_*.gif"))
    assert len(media) == 1
    (table,) = list((tmp_path / "wb").rglob("media/table/summary/results_*.table.json"))
    assert {"oracle", "random"} <= {r[0] for r in json.loads(table.read_text())["data"]}


def test_each_task_result_records_the_executed_actions_and_they_replay_the_episode(tmp_path):
    import numpy as np

    from vf_lightning.envs import tasks as env_tasks
    from vf_lightning.envs.tabletop import TabletopEnv
    from vf_lightning.evaluation import benchmark as bm

    out = tmp_path / "out"
    rows = [*FAST_ROWS, {"name": "calibrated_camera", "mode": "scripted"}]
    config = write_config(tmp_path / "c.yaml", out, rows, num_tasks=2, max_steps=6)
    assert main(["--config", str(config), "--tasks", "1:2"]) == 0
    cfg, _ = bm.parse_config(["--config", str(config)])
    family, _ = bm.family_of(cfg.suite, 1)
    for row in ("random", "oracle", "calibrated_camera"):
        result = json.loads((out / "tasks" / row / "0001.json").read_text())
        actions = np.asarray(result["actions"])
        assert actions.shape == (6, 2), row
        # the seed and the recorded actions give the same episode again
        env = TabletopEnv(bm._env_config(cfg, family), seed=result["seed"])
        task = env_tasks.make_task(family.name, env, result["seed"], **family.options)
        for a in actions:
            env.step(a)
        # unrounded actions: the replay is exact, not merely close
        assert task.evaluate(env)["distance"] == pytest.approx(result["final_distance"], abs=1e-12), row
        env.close()
    assert np.abs(actions).max() > 0  # the scripted push moved


def test_planner_hold_within_px_holds_at_the_goal_and_the_counterfactual_replay_agrees(tmp_path):
    import sys

    import numpy as np

    from vf_lightning.evaluation import benchmark as bm

    # results written before the hold existed keep their fingerprints
    assert {"hold_within_px", "rest_action", "hold_release_ratio"}.isdisjoint(bm._planner_fingerprint(bm.PlannerConfig()))
    assert bm._planner_fingerprint(bm.PlannerConfig(hold_within_px=2.0))["hold_within_px"] == 2.0

    config = write_config(tmp_path / "c.yaml", tmp_path / "plain", [FAST_ROWS[1]], num_tasks=2, max_steps=6)
    # a tolerance wider than the image: the tracker is "at the goal" from the first step
    assert main(["--config", str(config), "--tasks", "1:2", "--planner.hold_within_px", "1000", "--output_dir", str(tmp_path / "held")]) == 0
    held = json.loads((tmp_path / "held" / "tasks" / "oracle" / "0001.json").read_text())
    assert held["held_steps"] == 6 and held["num_replans"] == 0 and held["planning_seconds"] == 0.0
    assert np.array_equal(np.asarray(held["actions"]), np.zeros((6, 2)))
    assert abs(held["improvement"]) < 1e-3  # the block was left where it was

    assert main(["--config", str(config), "--tasks", "1:2"]) == 0
    plain = json.loads((tmp_path / "plain" / "tasks" / "oracle" / "0001.json").read_text())
    assert plain["held_steps"] == 0 and plain["num_replans"] > 0 and abs(plain["improvement"]) > 1e-3
    out = tmp_path / "cf.json"
    cmd = [sys.executable, "benchmarks/hold_counterfactual.py", "--config", str(config), "--row", f"{tmp_path / 'plain'}:oracle",
           "--tracker", "ground_truth", "--hold_px", "0.001", "1000", "--output", str(out)]
    run = run_python(cmd, timeout=300)
    assert run.returncode == 0, run.stderr
    assert "| 1000.0 |" in run.stdout
    data = json.loads(out.read_text())
    (task,) = data["tasks"]
    assert task["final_replay_divergence_m"] == 0.0  # unrounded actions replay exactly
    assert task["hold"]["0.001"]["step"] is None and task["hold"]["0.001"]["final_distance"] == plain["final_distance"]
    # held at step 0, the counterfactual outcome is the start, as the real held run ended
    assert task["hold"]["1000.0"]["step"] == 0
    assert task["hold"]["1000.0"]["final_distance"] == pytest.approx(held["final_distance"], abs=1e-3)
    # at the start the ground-truth estimate is the designated pixel: the task's pixel distance
    assert task["points"][0]["tracked_px"] == pytest.approx(plain["initial_pixel_distance"], abs=1e-3)
    bad = run_python([*cmd[:-5], "--hold_px", "0", "--output", str(out)], timeout=120)
    assert bad.returncode == 2 and "--hold_px must all be > 0; got [0.0]" in bad.stderr


def test_hold_counterfactual_replays_predictor_propagation_and_registration_exactly(tmp_path):
    """The replayed trackers reproduce what the row's own trackers recorded, to the last bit."""
    import sys

    from evaluate_helpers import tiny_predictor_checkpoint, tiny_registration_checkpoint

    ckpt, reg = tiny_predictor_checkpoint(tmp_path), tiny_registration_checkpoint(tmp_path)
    rows = [
        {"name": "predictor_propagation", "tracker": "predictor", "cost": {"name": "pixel_distance"}},
        {"name": "registration", "tracker": "registration", "cost": {"name": "registration"}},
    ]
    config = write_config(tmp_path / "c.yaml", tmp_path / "out", rows, checkpoint=ckpt, num_tasks=1, max_steps=4)
    assert main(["--config", str(config), "--registration.checkpoint", str(reg)]) == 0
    for row, extra in (("predictor_propagation", ["--tracker", "predictor", "--checkpoint", str(ckpt)]),
                       ("registration", ["--tracker", "registration", "--registration_checkpoint", str(reg)])):
        out = tmp_path / f"{row}.json"
        cmd = [sys.executable, "benchmarks/hold_counterfactual.py", "--config", str(config), "--row", f"{tmp_path / 'out'}:{row}", *extra,
               "--hold_px", "2", "--output", str(out)]
        run = run_python(cmd, timeout=300)
        assert run.returncode == 0, run.stderr
        (task,) = json.loads(out.read_text())["tasks"]
        assert len(task["points"]) == 4  # replan_every 1: every step
        # the mismatch is taken over the replans after the first (0 by definition there) whose
        # recorded error is finite, and skips NaN (defaulting to 0): all 3 must be compared, finite
        compared = [q for q in task["points"][1:] if math.isfinite(q["recorded_tracker_error"])]
        assert len(compared) == 3, (row, task["points"])
        assert all(math.isfinite(q["tracker_error"]) and q["tracker_error"] >= 0.0 for q in compared), (row, task["points"])
        assert max(abs(q["tracker_error"] - q["recorded_tracker_error"]) for q in compared) == task["max_tracker_error_mismatch_px"]
        assert task["max_tracker_error_mismatch_px"] < 1e-5, (row, task["points"])
        assert task["final_replay_divergence_m"] == 0.0
    missing = run_python([*cmd[:6], "--tracker", "registration"], timeout=120)
    assert missing.returncode == 2 and "--tracker registration needs --registration_checkpoint" in missing.stderr
    # the search-centre replay: its paper variant reproduces the row's recorded tracker errors
    out = tmp_path / "trackers.json"
    cmd = [sys.executable, "benchmarks/replay_trackers.py", "--config", str(config), "--row", f"{tmp_path / 'out'}:registration",
           "--registration_checkpoint", str(reg), "--variants", "reference", "tracked/1", "--output", str(out)]
    run = run_python(cmd, timeout=300)
    assert run.returncode == 0, run.stderr
    assert "| reference |" in run.stdout and "| tracked/1 |" in run.stdout
    (task,) = json.loads(out.read_text())["tasks"]
    summary = json.loads(out.read_text())["summary"]
    assert task["outcome"] in OUTCOMES and summary["reference"]["by_outcome"][task["outcome"]]["tasks"] == 1
    recorded = json.loads((tmp_path / "out" / "tasks" / "registration" / "0000.json").read_text())["trace"]
    assert [q["step"] for q in task["points"]] == [e["step"] for e in recorded] == [0, 1, 2, 3]
    for q, e in zip(task["points"][1:], recorded[1:]):  # the trace records 0 at step 0 by definition
        assert abs(q["reference"]["mean"] - e["tracker_error"]) < 1e-5, (q, e)
        assert q["tracked/1"]["fused"] >= 0.0 and q["reference"]["fused"] <= q["reference"]["mean"] + 1e-6
    bad = run_python([*cmd[:-5], "--variants", "previous"], timeout=120)
    assert bad.returncode == 2 and "--variants 'previous': expected one of ('reference', 'tracked', 'both')" in bad.stderr
    bad = run_python([*cmd[:-5], "--variants", "both+roll"], timeout=120)
    assert bad.returncode == 2 and "--variants 'both+roll'" in bad.stderr and "optionally with +yaw" in bad.stderr
    one_view = run_python([*cmd[:-5], "--variants", "reference+yaw"], timeout=120)
    assert one_view.returncode == 2 and "need the calibrated cameras of two or more views; the observation has 1 view(s)" in one_view.stderr
    # a fresh machine has only the row archives: the replay reads one and gives the same errors
    archive = tmp_path / "rows.json"
    made = run_python([sys.executable, "benchmarks/archive_rows.py", "--row", f"reg={tmp_path / 'out'}:registration",
                           "--output", str(archive)], timeout=120)
    assert made.returncode == 0, made.stderr
    from_archive = tmp_path / "trackers_archive.json"
    run = run_python([*cmd[:5], f"{archive}:reg", *cmd[6:-1], str(from_archive)], timeout=300)
    assert run.returncode == 0, run.stderr
    def untimed(path):  # the replay itself, without the wall-clock update times (which differ run to run)
        tasks = json.loads(path.read_text())["tasks"]
        assert all(set(t["update_seconds"]) == {"reference", "tracked/1"} for t in tasks)
        return [{k: v for k, v in t.items() if k != "update_seconds"} for t in tasks]

    assert untimed(from_archive) == untimed(out)
    wrong = run_python([*cmd[:5], f"{archive}:registration", *cmd[6:]], timeout=120)
    assert wrong.returncode == 2 and "has no row 'registration'; it has ['reg']" in wrong.stderr


def test_replay_trackers_splits_the_error_by_outcome_and_finds_the_turn():
    """The wrong-way diagnostic: the largest fused error before the replan at which the object
    first ended up a tolerance further from the goal than at the start (that replan excluded)."""
    import importlib.util
    from pathlib import Path

    import numpy as np

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "replay_trackers.py"
    spec = importlib.util.spec_from_file_location("replay_trackers", path)
    rt = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(rt)

    def point(distance, fused, rotation=0.0):
        return {"distance": distance, "rotation_deg": rotation, "v": {"fused": fused, "weighted": fused, "mean": fused}}

    wrong = [point(0.100, 0.0), point(0.105, 0.5), point(0.108, 4.0, 20.0), point(0.125, 9.0, 40.0), point(0.15, 2.0, 40.0)]
    assert rt.first_turn(wrong, 0.01) == 3 and rt.first_turn(wrong, 0.1) is None
    assert rt.parse_variant("both+plane") == ("both", None, False, True)
    assert rt.parse_variant("tracked/4+yaw+plane") == ("tracked", 4, True, True)
    for bad in ("both+plane+plane", "both+roll", "both+"):
        with pytest.raises(ValueError, match=r"optionally with \+yaw and/or \+plane"):
            rt.parse_variant(bad)
    tasks = [{"task_index": 3, "outcome": "wrong_way", "turn": 3, "points": wrong},
             {"task_index": 4, "outcome": "success", "turn": None, "points": [point(0.1, 0.0), point(0.05, 1.0)]}]
    s = rt.summarize(tasks, ["v"])["v"]
    assert s["wrong_way_max_before_turn"] == {3: 4.0}  # 9 px is at the turn, after the push went wrong
    assert s["by_outcome"]["wrong_way"] == {"tasks": 1, "replans": 4, "mean": 3.875, "p90": s["by_outcome"]["wrong_way"]["p90"], "above_3px": 0.5}
    assert s["by_outcome"]["success"]["mean"] == 1.0 and set(s["by_outcome"]) == {"wrong_way", "success"}
    assert s["lost_tasks"] == [3] and "task 3: 4.00" in rt.markdown({"v": s})
    # the error by the object's rotation since the start (replans after the first; bins of ROTATION_BINS)
    assert {k: v["replans"] for k, v in s["by_rotation_deg"].items()} == {"0-5": 2, "15-30": 1, "30-180": 2}
    assert s["by_rotation_deg"]["30-180"]["mean"] == 5.5 and s["by_rotation_deg"]["15-30"]["above_3px"] == 1.0
    assert "| v | 30-180 | 2 | 5.50 / 5.50 | 50.0 % |" in rt.markdown({"v": s})
    # each tracker's own update time per update; a replay file without times gives none
    assert s["seconds_per_update"] is None and "| 0 [] | - |" in rt.markdown({"v": {**s, "lost_tasks": []}})
    timed = [{**t, "updates": 4, "update_seconds": {"v": seconds}} for t, seconds in zip(tasks, (1.0, 3.0))]
    assert rt.summarize(timed, ["v"])["v"]["seconds_per_update"] == 0.5 and "| 0.500 |" in rt.markdown(rt.summarize(timed, ["v"]))
    from vf_lightning.evaluation import benchmark as bm

    assert bm.rotation_since([3.0, -3.0], [0, 1], [-3.0, 3.0]) == pytest.approx(np.degrees(2 * np.pi - 6.0))
    assert bm.rotation_since([0.1, 2.0], [0], [0.0]) == pytest.approx(np.degrees(0.1))  # only the named objects
    assert [bm.rotation_bin(d) for d in (0.0, 4.9, 5.0, 29.9, 30.0, 180.0)] == ["0-5", "0-5", "5-15", "15-30", "30-180", "30-180"]


def test_registration_use_start_and_use_goal_reach_the_tracker(tmp_path):
    from vf_lightning.evaluation import benchmark as bm

    rows = [{"name": "registration", "tracker": "registration", "cost": {"name": "registration"}, "tracker_options": {}},
            {"name": "opencv", "tracker": "opencv", "tracker_options": {"box_size": 8}}]
    config = write_config(tmp_path / "c.yaml", tmp_path / "out", rows)
    cfg, _ = bm.parse_config(["--config", str(config), "--registration.use_goal", "false", "--registration.search_centre", "tracked"])
    reg, cv = cfg.rows
    assert bm.tracker_options(cfg, reg) == {"use_start": True, "use_goal": False, "search_centre": "tracked", "centre_step": 8,
                                            "yaw_hypotheses": None, "yaw_prior_px": 0.2, "yaw_window_deg": None}
    # results written before search_centre or the yaw hypotheses existed keep their fingerprints; other values change them
    assert {"search_centre", "centre_step", "yaw_hypotheses", "yaw_prior_px", "yaw_window_deg"}.isdisjoint(bm._registration_fingerprint(bm.RegistrationConfig()))
    paper, _ = bm.parse_config(["--config", str(config)])
    assert bm._fingerprint(paper, reg, 0) != bm._fingerprint(cfg, reg, 0) != bm._fingerprint(cfg, reg, 1)
    turned, _ = bm.parse_config(["--config", str(config), "--registration.yaw_hypotheses", "[-20, 0, 20]", "--registration.yaw_prior_px", "0.5"])
    assert bm.tracker_options(turned, reg)["yaw_hypotheses"] == [-20.0, 0.0, 20.0] and bm.tracker_options(turned, reg)["yaw_prior_px"] == 0.5
    assert bm._fingerprint(turned, reg, 0) != bm._fingerprint(paper, reg, 0)
    # a yaw row written before yaw_window_deg existed resumes; a window is another fingerprint
    assert "yaw_window_deg" not in bm._registration_fingerprint(turned.registration)
    windowed, _ = bm.parse_config(["--config", str(config), "--registration.yaw_hypotheses", "[-20, 0, 20]", "--registration.yaw_prior_px", "0.5",
                                   "--registration.yaw_window_deg", "20"])
    assert bm.tracker_options(windowed, reg)["yaw_window_deg"] == 20.0 and bm._fingerprint(windowed, reg, 0) != bm._fingerprint(turned, reg, 0)
    assert bm.tracker_options(cfg, cv) == {"box_size": 8}  # other trackers get only their own options


def test_planner_seed_offset_reseeds_only_the_planner_and_its_own_results(tmp_path, capsys):
    """``planner.seed_offset`` gives the MPC rows another planner random stream on the same
    tasks: the oracle plans other actions from the same start scene, the random row is
    untouched, offset 0 is today's fingerprint, and results of one offset never resume another."""
    from vf_lightning.evaluation import benchmark as bm

    config = write_config(tmp_path / "c.yaml", tmp_path / "out", FAST_ROWS, num_tasks=2, max_steps=3)
    runs = {}
    for offset in (0, 1):
        out = tmp_path / f"offset{offset}"
        assert main(["--config", str(config), "--tasks", "0:1", "--planner.seed_offset", str(offset), "--output_dir", str(out)]) == 0
        runs[offset] = {row: json.loads((out / "tasks" / row / "0000.json").read_text()) for row in ("random", "oracle")}
    assert runs[0]["oracle"]["seed"] == runs[1]["oracle"]["seed"] == 1000
    assert runs[0]["oracle"]["initial_distance"] == runs[1]["oracle"]["initial_distance"]  # the same task
    assert runs[0]["oracle"]["actions"] != runs[1]["oracle"]["actions"]  # another planner stream
    assert runs[0]["random"]["actions"] == runs[1]["random"]["actions"]
    base, _ = bm.parse_config(["--config", str(config)])
    shifted, _ = bm.parse_config(["--config", str(config), "--planner.seed_offset", "1"])
    oracle = base.rows[1]
    assert "seed_offset" not in bm._planner_fingerprint(base.planner)  # results from before the option resume
    assert bm._fingerprint(base, oracle, 0) != bm._fingerprint(shifted, oracle, 0)
    capsys.readouterr()
    assert main(["--config", str(config), "--tasks", "0:1", "--planner.seed_offset", "1", "--output_dir", str(tmp_path / "offset0")]) == 2
    assert "written by a different configuration" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # the parser names the key and the value
        main(["--config", str(config), "--planner.seed_offset", "1.5"])
    assert 'Parser key "planner.seed_offset"' in capsys.readouterr().err
    bad = write_config(tmp_path / "bad.yaml", tmp_path / "bad", [{**FAST_ROWS[1], "planner": {"seed_offset": 1.5}}])
    assert main(["--config", str(bad)]) == 2
    assert "row 'oracle': planner.seed_offset must be a whole number, got 1.5" in capsys.readouterr().err


def test_rotated_reference_probe_on_a_recorded_two_view_episode(tmp_path):
    """benchmarks/rotated_reference_probe.py replays a real episode and registers to the rotated start image."""
    import importlib.util
    import sys
    from pathlib import Path

    import numpy as np
    import torch
    import yaml
    from evaluate_helpers import tiny_registration_checkpoint

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "rotated_reference_probe.py"
    spec = importlib.util.spec_from_file_location("rotated_reference_probe", script)
    probe = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(probe)
    # the rotation itself: 0 degrees is the identity; 90 degrees about (2, 2) takes (2, 4) to (0, 2)
    img = torch.zeros(1, 1, 5, 7)
    img[0, 0, 2, 4] = 1.0
    assert torch.allclose(probe.rotate_about(img, torch.tensor([[2.0, 2.0]]), 0.0), img)
    turned = probe.rotate_about(img, torch.tensor([[2.0, 2.0]]), 90.0)[0, 0]
    assert torch.nonzero(turned > 0.5).tolist() in ([[0, 2]], [[4, 2]]) and float(turned.sum()) == pytest.approx(1.0, abs=1e-5)

    config = write_config(tmp_path / "c.yaml", tmp_path / "out", [FAST_ROWS[0]], num_tasks=1, max_steps=4)
    data = yaml.safe_load(config.read_text())
    data["env"]["cameras"] = ["front", "side"]
    config.write_text(yaml.safe_dump(data))
    assert main(["--config", str(config)]) == 0
    reg = tiny_registration_checkpoint(tmp_path)
    out = tmp_path / "probe.json"
    cmd = [sys.executable, str(script), "--config", str(config), "--row", f"{tmp_path / 'out'}:random", "--registration_checkpoint", str(reg),
           "--tasks", "0:1", "--steps", "0", "3", "--angles", "-20", "0", "20", "--output", str(out)]
    run = run_python(cmd, timeout=300)
    assert run.returncode == 0, run.stderr
    data = json.loads(out.read_text())
    (task,) = data["tasks"]
    steps = task["steps"]
    assert [s["step"] for s in steps] == [0, 3] and steps[0]["rotation_deg"] == 0.0
    for s in steps:
        by_angle = np.array(s["error_by_angle"])  # [V, A]
        assert by_angle.shape == (2, 3)
        assert s["unrotated"] == pytest.approx(by_angle[:, 1].mean()) and s["best"] == pytest.approx(by_angle.min(axis=1).mean())
        assert s["best"] <= min(s["unrotated"], s["photometric_pick_error"], s["two_view_pick_error"]) + 1e-6
        assert all(a in (-20.0, 0.0, 20.0) for a in s["photometric_pick"] + s["two_view_pick"]) and s["two_view_gap_m"] <= s["unrotated_two_view_gap_m"] + 1e-9
    (span,) = data["summary"]  # the probes after step 0, in the bin of their rotation
    assert data["summary"][span]["probes"] == 1 and data["summary"][span]["unrotated"] == pytest.approx(steps[1]["unrotated"])
    assert "view 1: error by angle -20:" in run.stdout and "| probes |" in run.stdout
    every = run_python([*cmd[:cmd.index("--steps")], "--angles", "0", "10", "--quiet", "--output", str(out)], timeout=300)
    assert every.returncode == 0, every.stderr
    assert [s["step"] for s in json.loads(out.read_text())["tasks"][0]["steps"]] == [0, 1, 2, 3] and "error by angle" not in every.stdout
    no_zero = run_python([*cmd[:cmd.index("--angles")], "--angles", "10", "20"], timeout=120)
    assert no_zero.returncode == 2 and "--angles must include 0" in no_zero.stderr
    late = run_python([*cmd[:cmd.index("--steps")], "--steps", "9"], timeout=120)
    assert late.returncode == 2 and "--steps [9]: the episodes have steps 0..3" in late.stderr
    # --turn yaw: one turn of the table plane for both views; at 0 it is the unrotated reference
    yaw = run_python([*cmd, "--turn", "yaw", "--quiet"], timeout=300)
    assert yaw.returncode == 0, yaw.stderr
    turned = json.loads(out.read_text())
    for s, plain in zip(turned["tasks"][0]["steps"], steps):
        assert s["error_by_angle"][0][1] == pytest.approx(plain["error_by_angle"][0][1], abs=1e-4)  # 0 degrees: no warp
        assert s["same_angle_pick"] in (-20.0, 0.0, 20.0) and len(s["same_angle_gaps_m"]) == 3
    assert len(turned["tasks"][0]["camera_matrices"]) == 2 and turned["tasks"][0]["steps"][0]["signed_rotation_deg"] == 0.0
    # yaw_pick_offline.py scores pick rules on that --turn yaw probe (the replan after the first)
    picks_out = tmp_path / "picks.json"
    offline = run_python([sys.executable, "benchmarks/yaw_pick_offline.py", "--probe", str(out), "--output", str(picks_out)],
                             timeout=120)
    assert offline.returncode == 0, offline.stderr
    rules = json.loads(picks_out.read_text())["rules"]
    later = turned["tasks"][0]["steps"][1]
    by_angle = np.array(later["error_by_angle"])  # [V, A]
    assert rules["unrotated"]["replans"] == 1 and rules["unrotated"]["mean"] == pytest.approx(by_angle[:, 1].mean(), abs=1e-4)
    assert rules["oracle"]["mean"] == pytest.approx(by_angle.mean(axis=0).min(), abs=1e-4)
    photometric_pick = int(np.argmin(np.array(later["photometric_errors"]).mean(axis=1)))
    assert rules["photometric"]["mean"] == pytest.approx(by_angle[:, photometric_pick].mean(), abs=1e-4)
    for name, s in rules.items():  # every rule that returns one angle's pixels is at or above the oracle
        if not name.startswith("soft"):
            assert s["mean"] >= rules["oracle"]["mean"] - 1e-6, name
    assert "| greedy prior 0.2 window 20 | 1 |" in offline.stdout
    unprobed = run_python([sys.executable, "benchmarks/yaw_pick_offline.py", "--probe", str(out), "--angles", "0", "5"],
                              timeout=120)
    assert unprobed.returncode == 2 and "--angles [0.0, 5.0]" in unprobed.stderr and "probed [-20.0, 0.0, 20.0]" in unprobed.stderr
    plain = tmp_path / "plain_probe.json"
    plain.write_text(json.dumps({**turned, "argv": [a for a in turned["argv"] if a not in ("--turn", "yaw")]}))
    not_yaw = run_python([sys.executable, "benchmarks/yaw_pick_offline.py", "--probe", str(plain)], timeout=120)
    assert not_yaw.returncode == 2 and "not a rotated_reference_probe.py --turn yaw output" in not_yaw.stderr
    # the replay of trackers with yaw hypotheses on the same two-view episode records each pick
    replay = tmp_path / "replay.json"
    run = run_python([sys.executable, "benchmarks/replay_trackers.py", "--config", str(config), "--row", f"{tmp_path / 'out'}:random",
                          "--registration_checkpoint", str(reg), "--variants", "both", "both+yaw", "--yaw_hypotheses", "-20", "-10", "0", "10", "20",
                          "--yaw_window_deg", "10", "--output", str(replay)], timeout=300)
    assert run.returncode == 0, run.stderr
    points = json.loads(replay.read_text())["tasks"][0]["points"]
    assert all(q["both+yaw"]["yaw_deg"] in (-20.0, -10.0, 0.0, 10.0, 20.0) and "yaw_deg" not in q["both"] for q in points)
    picks = [0.0] + [q["both+yaw"]["yaw_deg"] for q in points]  # the window: at most 10 degrees from the last pick
    assert all(abs(b - a) <= 10.0 for a, b in zip(picks, picks[1:])), picks
    assert "| both+yaw |" in run.stdout
    (replayed,) = json.loads(replay.read_text())["tasks"]
    assert replayed["updates"] == 4 and all(replayed["update_seconds"][v] > 0 for v in ("both", "both+yaw"))
    timing = json.loads(replay.read_text())["summary"]
    assert timing["both+yaw"]["seconds_per_update"] > timing["both"]["seconds_per_update"] > 0  # 3 hypotheses' registrations, not 1
    # compare_replays.py pairs the two variants replan by replan on these frames
    paired_out = tmp_path / "paired.json"
    cmp = run_python([sys.executable, "benchmarks/compare_replays.py", "--a", f"{replay}:both", "--b", f"{replay}:both+yaw",
                          "--output", str(paired_out)], timeout=120)
    assert cmp.returncode == 0, cmp.stderr
    paired = json.loads(paired_out.read_text())
    diffs = [q["both+yaw"]["fused"] - q["both"]["fused"] for q in points[1:]]
    assert paired["replans"]["all"]["replans"] == len(points) - 1 and paired["episodes"]["all"]["episodes"] == 1
    assert paired["episodes"]["all"]["mean_difference"] == pytest.approx(float(np.mean(diffs)))
    assert paired["replans"]["all"]["b_mean"] == pytest.approx(float(np.mean([q["both+yaw"]["fused"] for q in points[1:]])))
    assert "| all | " in cmp.stdout and "Wilcoxon p" in cmp.stdout
    wrong = run_python([sys.executable, "benchmarks/compare_replays.py", "--a", f"{replay}:both", "--b", f"{replay}:tracked"],
                           timeout=120)
    assert wrong.returncode == 2 and "has variants ['both', 'both+yaw'], not 'tracked'" in wrong.stderr
    other = json.loads(replay.read_text())
    other["tasks"][0]["task_index"] += 1
    (tmp_path / "other.json").write_text(json.dumps(other))
    mismatch = run_python([sys.executable, "benchmarks/compare_replays.py", "--a", f"{replay}:both", "--b", f"{tmp_path / 'other.json'}:both"],
                              timeout=120)
    assert mismatch.returncode == 2 and "replay different tasks" in mismatch.stderr


def _edited(config, edit):
    import yaml

    cfg = yaml.safe_load(config.read_text())
    edit(cfg)
    config.write_text(yaml.safe_dump(cfg))
    return config


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda c: c["suite"].update(families=[]), "suite 'push' has no families (suite.families: []); expected at least one"),
        (lambda c: c["suite"]["families"].append({"name": "push", "num_tasks": -3}),
         "suite.families[1] ('push'): num_tasks must be a whole number >= 1, got -3"),
        (lambda c: c["suite"].update(max_steps=0), "suite.max_steps must be a whole number >= 1 (actions per episode), got 0"),
        (lambda c: c.update(gif_fps=0), "gif_fps must be a whole number of frames per second >= 1, got 0"),
        (lambda c: c["suite"]["families"][0].update(name="psuh"), "suite.families[0] ('psuh'): unknown task family 'psuh'; expected one of"),
        (lambda c: c["suite"]["families"][0].update(options={"displacment": [0.1, 0.2]}),
         "suite.families[0] ('push'): the task builder does not take the option(s) ['displacment']; its options are ["),
        (lambda c: c["suite"]["families"][0].update(env={"num_objcts": 2}), "suite.families[0] ('push'): unknown env settings ['num_objcts']"),
        (lambda c: c["suite"]["families"][0].update(env={"table_friction": [0.6, 0.005]}),
         "suite.families[0] ('push'): table_friction=(0.6, 0.005) must be (sliding, torsional, rolling)"),
        (lambda c: c.update(env={**c.get("env", {}), "camera_placements": {"front": {"position": [0, -0.5, 0.5], "target": [0, 0, 0], "fovy": 0}}}),
         "suite.families[0] ('push'): camera_placements.front.fovy=0.0 must be in (0, 180) degrees"),
        (lambda c: c["suite"]["families"][0].update(options={"relative_distance": 0.1}),
         "suite.families[0] ('push'): the option(s) ['relative_distance'] do not apply to 'push' tasks; its options are ['threshold', 'displacement']"),
        (lambda c: c["rows"].append({"name": "typo", "cost": {"name": "pixel_distanse"}}),
         "error: row 'typo': cost: no cost plugin named 'pixel_distanse' in group 'vf_lightning.costs'; installed: "),
        (lambda c: c["rows"].append({"name": "typo", "cost": {"name": "pixel_distance", "wieght": 1.0}}),
         "error: row 'typo': cost: cost 'pixel_distance' does not take ['wieght']"),
        (lambda c: c["rows"].append({"name": "typo", "cost": {"class_path": "no_such_module.Cost"}}),
         "error: row 'typo': cost {'class_path': 'no_such_module.Cost'}: ModuleNotFoundError: No module named 'no_such_module'"),
        (lambda c: c["rows"].append({"name": "typo", "optimizer": {"name": "cem", "num_samplez": 8}}),
         "error: row 'typo': optimizer: optimizer 'cem' does not take ['num_samplez']"),
        (lambda c: c["rows"].append({"name": "learned", "tracker": "ground_truth", "checkpoint": "nowhere.ckpt"}),
         "error: row 'learned': checkpoint file(s) ['nowhere.ckpt'] not found"),
        (lambda c: c["rows"].append({"name": "reg", "tracker": "registration", "model": "simulator", "cost": {"name": "registration"}}),
         "error: row 'reg' uses the registration tracker but registration.checkpoint is not set"),
        (lambda c: c["rows"].append({"name": "repeat", "optimizer": {"name": "cem", "action_repeat": 1}}),
         "error: row 'repeat': planner.sampler.action_repeat=3 differs from the optimizer's action_repeat=1"),
        (lambda c: c["rows"].append({"name": "gt", "model": "simulator", "tracker": "ground_truth", "tracker_options": {"noise_pxx": 1.0}}),
         "error: row 'gt': tracker_options ['noise_pxx'] are not options of the 'ground_truth' tracker; expected some of ['noise_px', 'noise_seed']"),
        (lambda c: c["rows"].append({"name": "cam", "mode": "scripted", "tracker_options": {"hover_heigth": 0.1}}),
         "error: row 'cam': tracker_options ['hover_heigth'] are not options of the calibrated-camera baseline"),
        (lambda c: (c.update(registration={"checkpoint": __file__, "search_centre": "bothh"}),
                    c["rows"].append({"name": "reg", "tracker": "registration", "model": "simulator", "cost": {"name": "registration"}})),
         "error: row 'reg': registration.search_centre must be one of ('reference', 'tracked', 'both'), got 'bothh'"),
    ],
    ids=["no_families", "negative_num_tasks", "zero_max_steps", "gif_fps", "unknown_family", "family_option", "family_env", "family_env_value", "camera_placement", "family_option_unused",
         "cost_name", "cost_argument", "cost_class_path", "optimizer_argument", "missing_checkpoint", "registration_checkpoint",
         "action_repeat_mismatch", "tracker_option", "scripted_option", "search_centre"],
)
def test_bad_suites_and_rows_fail_before_any_task_runs(tmp_path, capsys, edit, message):
    """Every cheap part of the config is checked before the first task: a bad family or a
    misspelled plugin in the last row fails at once (rc 2, one error line) instead of hours
    in, and the good rows before it have not run."""
    out = tmp_path / "out"
    config = _edited(write_config(tmp_path / "c.yaml", out, FAST_ROWS[:1], num_tasks=2, max_steps=1), edit)
    assert main(["--config", str(config)]) == 2
    err = capsys.readouterr().err
    assert message in err, err
    assert "Traceback" not in err and not (out / "tasks").exists()


def test_a_plugin_that_does_not_import_is_reported_not_raised(tmp_path, capsys, monkeypatch):
    from vf_lightning import registry

    def broken(group, name):
        raise registry.PluginLoadError(f"could not load {group[:-1]} plugin {name!r}: ModuleNotFoundError: No module named 'gone'")

    monkeypatch.setattr(registry, "load", broken)
    config = write_config(tmp_path / "c.yaml", tmp_path / "out", FAST_ROWS[:1], num_tasks=1, max_steps=1)
    assert main(["--config", str(config)]) == 2
    err = capsys.readouterr().err
    assert "error: row 'random': planner.sampler: could not load sampler plugin 'gaussian': ModuleNotFoundError" in err


def test_merge_refuses_a_missing_source_folder_or_one_without_tasks(tmp_path, capsys):
    shard = tmp_path / "shard0"
    config = write_config(tmp_path / "c.yaml", shard, FAST_ROWS[:1], num_tasks=2, max_steps=1)
    assert main(["--config", str(config), "--shard_index", "0", "--num_shards", "2"]) == 0
    merged = ["--config", str(config), "--output_dir", str(tmp_path / "merged"), "--merge", "true", "--merge_from", str(shard)]
    capsys.readouterr()
    missing = tmp_path / "shard1"  # misspelled, or not copied back
    assert main([*merged, str(missing)]) == 2
    assert f"merge source (--merge_from) '{missing}' does not exist" in capsys.readouterr().err
    missing.mkdir()
    (missing / "results.json").write_text("{}")  # a folder, but not an evaluate output_dir
    assert main([*merged, str(missing)]) == 2
    assert f"merge source (--merge_from) '{missing}' has no tasks folder" in capsys.readouterr().err
    assert not (tmp_path / "merged").exists()
    assert main(merged) == 0  # the shard alone: merged, with the missing task reported
    assert "incomplete rows (missing tasks): {'random': [1]}" in capsys.readouterr().out


def test_results_json_is_standard_json_with_null_for_undefined_figures(tmp_path):
    """A row without replans has no planning seconds per replan: results.json says null, not
    NaN (which strict JSON readers refuse); results.md is written whole (no temporary file)."""
    out = tmp_path / "out"
    config = write_config(tmp_path / "c.yaml", out, FAST_ROWS[:1], num_tasks=1, max_steps=1)
    assert main(["--config", str(config)]) == 0

    def refuse(name):
        raise AssertionError(f"results.json holds the non-standard constant {name}")

    summary = json.loads((out / "results.json").read_text(), parse_constant=refuse)
    row = summary["rows"]["random"]
    assert row["num_tasks"] == 1 and row["num_replans"] == 0
    assert row["planning_seconds_per_replan"] is None and row["cost_spread_relative"] is None
    assert (out / "results.md").read_text().startswith("## push")
    assert sorted(p.name for p in out.iterdir()) == ["results.json", "results.md", "tasks"]


def test_the_simulator_oracle_gets_the_planners_pixel_sigma(tmp_path, monkeypatch):
    from vf_lightning.planning import predictor as predictor_module

    made = []

    class Recording(predictor_module.SimulatorPredictor):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            made.append(self.pixel_sigma)

    monkeypatch.setattr(predictor_module, "SimulatorPredictor", Recording)
    config = write_config(tmp_path / "c.yaml", tmp_path / "out", FAST_ROWS[1:], num_tasks=1, max_steps=1)
    assert main(["--config", str(config), "--planner.pixel_sigma", "1.5", "--num_gifs", "0"]) == 0
    assert made == [1.5]


def test_the_random_row_gives_an_object_directed_sampler_the_scene_before_each_action():
    """run_random_actions calls observe(ground truth) before every act, as data collection
    does: the object_push sampler needs the block positions (without them it raises)."""
    import numpy as np

    from vf_lightning.envs.tabletop import make_env
    from vf_lightning.evaluation.baselines import run_random_actions
    from vf_lightning.sampling.gaussian import GaussianSampler
    from vf_lightning.sampling.object_push import ObjectPushSampler

    calls = []

    class Recording(ObjectPushSampler):
        def observe(self, ground_truth):
            calls.append(("observe", np.asarray(ground_truth["object_positions"]).copy()))
            super().observe(ground_truth)

        def act(self, state):
            calls.append(("act", None))
            return super().act(state)

    env = make_env(seed=0, cameras=("front",))
    timestep = env.reset(seed=3)
    sampler = Recording(push_probability=1.0)
    last = run_random_actions(env, timestep, sampler, max_steps=4, seed=3)
    assert [name for name, _ in calls] == ["observe", "act"] * 4
    assert np.allclose(calls[-2][1], env.ground_truth().object_positions, atol=0.05)  # the scene of that step
    assert last.observation["state"].shape == timestep.observation["state"].shape
    # a sampler with the base class's no-op observe is not given the scene (nothing reads it)
    truths = []
    ground_truth = env.ground_truth
    env.ground_truth = lambda: truths.append(1) or ground_truth()
    run_random_actions(env, env.reset(seed=3), GaussianSampler(std=[0.05, 0.05]), max_steps=2, seed=3)
    assert truths == []
    env.close()


def test_results_record_their_task_identity_and_a_resume_or_pairing_on_another_task_is_refused(tmp_path, capsys):
    """Each task result records the identity of the task it was made on (a hash of the start
    and goal as built). A resume finds a result whose recorded identity is not the task as built
    now (what a code change that moves a seed's scene leaves) and refuses it, naming the file; a
    paired comparison refuses it too, and so does a merge of sources that saw two versions.
    Results from before the identity existed are accepted with a warning."""
    from vf_lightning.evaluation import benchmark as bm
    from vf_lightning.evaluation import paired

    out = tmp_path / "out"
    config = write_config(tmp_path / "c.yaml", out, FAST_ROWS[:1], num_tasks=3)
    assert main(["--config", str(config), "--tasks", "0:2"]) == 0
    path = out / "tasks" / "random" / "0000.json"
    result = json.loads(path.read_text())
    cfg, _ = bm.parse_config(["--config", str(config)])
    assert len(result["task_identity"]) == 16
    assert bm.task_identity(cfg, 0) == result["task_identity"] != bm.task_identity(cfg, 1)
    other = dict(result, task_identity="0" * 16)  # made on another build of task 0
    path.write_text(json.dumps(other))
    capsys.readouterr()
    assert main(["--config", str(config), "--tasks", "0:3"]) == 2
    err = capsys.readouterr().err
    assert f"{path} was made on another task 0: its task identity is {'0' * 16}" in err
    assert not (out / "tasks" / "random" / "0002.json").exists()  # refused before any task ran
    with pytest.raises(ValueError, match="task 0 is another task in row 'b' than in row 'a': 'a' has task_identity"):
        paired.check_same_tasks({"a": {0: result}, "b": {0: other}}, [0])
    paired.check_same_tasks({"a": {0: result}, "b": {0: dict(result)}}, [0])
    del other["task_identity"]  # a result from before identities were recorded
    path.write_text(json.dumps(other))
    assert main(["--config", str(config), "--tasks", "0:3"]) == 0
    assert "row random: 1 finished task(s) do not record their task identity" in capsys.readouterr().out
    # merging sources that saw two versions of one task is refused, and writes nothing
    path.write_text(json.dumps(result))
    elsewhere = tmp_path / "elsewhere" / "tasks" / "random"
    elsewhere.mkdir(parents=True)
    (elsewhere / "0000.json").write_text(json.dumps(dict(result, task_identity="1" * 16)))
    merged = write_config(tmp_path / "m.yaml", tmp_path / "merged", FAST_ROWS[:1], num_tasks=3)
    assert main(["--config", str(merged), "--merge", "true", "--merge_from", str(out), str(tmp_path / "elsewhere")]) == 2
    assert "were made on different versions of task 0" in capsys.readouterr().err
    assert not (tmp_path / "merged" / "results.json").exists()


def test_the_task_identity_tells_a_moved_scene_from_the_same_one():
    """The relative suite's task 9 has intersecting blocks under the old placement
    (placement_gap null), so the scene and its identity change with the gap; task 0's do not."""
    from dataclasses import replace
    from pathlib import Path

    from vf_lightning.evaluation import benchmark as bm

    config = Path(__file__).resolve().parents[1] / "configs" / "benchmark" / "relative_cpu.yaml"
    cfg, _ = bm.parse_config(["--config", str(config)])
    old = replace(cfg, env={**cfg.env, "placement_gap": None})
    assert bm.task_identity(cfg, 0) == bm.task_identity(old, 0)
    assert bm.task_identity(cfg, 9) != bm.task_identity(old, 9)
