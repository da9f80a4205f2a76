"""Benchmark bookkeeping: task selection, shards, statistics, tables (pure functions)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from vf_lightning.evaluation.benchmark import markdown_table, parse_task_range, shard, summarize


def test_parse_task_range():
    assert parse_task_range(None, 5) == [0, 1, 2, 3, 4]
    assert parse_task_range("0:3", 50) == [0, 1, 2]
    assert parse_task_range("7", 50) == [7]
    assert parse_task_range("0:2,10:12,1", 50) == [0, 1, 10, 11]
    assert parse_task_range(":2", 5) == [0, 1] and parse_task_range("3:", 5) == [3, 4]
    with pytest.raises(ValueError, match=r"selects \[50\] outside the suite's 50 tasks"):
        parse_task_range("49:51", 50)
    with pytest.raises(ValueError, match="'a:b'"):
        parse_task_range("a:b", 50)


@pytest.mark.parametrize(
    "spec, message",
    [
        ("5:3", r"--tasks '5:3': the range '5:3' is empty \(start 5 >= stop 3\); expected start < stop"),
        ("4:4", r"--tasks '4:4': the range '4:4' is empty \(start 4 >= stop 4\)"),
        ("0:-1", r"--tasks '0:-1': '0:-1' has a negative index; expected indices 0..9"),
        ("-2", r"--tasks '-2': '-2' has a negative index"),
        ("0:2,7:6", r"--tasks '0:2,7:6': the range '7:6' is empty"),
        (",", r"--tasks ',': expected 'start:stop', an index"),
    ],
)
def test_parse_task_range_refuses_empty_reversed_and_negative_ranges(spec, message):
    """A range that selects nothing is a typo, not a run of zero tasks that exits 0."""
    with pytest.raises(ValueError, match=message):
        parse_task_range(spec, 10)


def test_suite_settings_are_checked_naming_the_family_and_the_value():
    from vf_lightning.evaluation.benchmark import FamilyConfig, SuiteConfig, validate_suite

    validate_suite(SuiteConfig())  # the defaults are fine
    with pytest.raises(ValueError, match=r"suite 'push' has no families \(suite.families: \[\]\); expected at least one"):
        validate_suite(SuiteConfig(families=[]))
    families = [FamilyConfig("push", 2), FamilyConfig("lift", -3)]
    with pytest.raises(ValueError, match=r"suite.families\[1\] \('lift'\): num_tasks must be a whole number >= 1, got -3"):
        validate_suite(SuiteConfig(families=families))
    with pytest.raises(ValueError, match=r"suite.families\[0\] \('push'\): num_tasks must be a whole number >= 1, got 0"):
        validate_suite(SuiteConfig(families=[FamilyConfig("push", 0)]))
    with pytest.raises(ValueError, match=r"suite.max_steps must be a whole number >= 1 \(actions per episode\), got 0"):
        validate_suite(SuiteConfig(max_steps=0))
    with pytest.raises(ValueError, match=r"suite.outcome_tolerance must be a positive distance \(m\), got -0.01"):
        validate_suite(SuiteConfig(outcome_tolerance=-0.01))


def test_costs_say_whether_they_read_designated_pixels():
    """The evaluate rows build a tracker only for costs that read designated pixels: a cost
    says so with its ``uses_designated_pixels`` attribute; one without it is taken to read them."""
    from vf_lightning.base import Cost
    from vf_lightning.evaluation.benchmark import _uses_designated_pixels

    class ImageOnly(Cost):
        uses_designated_pixels = False

        def __call__(self, rollout, goal):
            raise NotImplementedError

    class Plain(Cost):
        def __call__(self, rollout, goal):
            raise NotImplementedError

    assert _uses_designated_pixels(ImageOnly()) is False
    assert _uses_designated_pixels(Plain()) is True


def test_strict_json_writes_null_for_non_finite_floats(tmp_path):
    """results.json is standard JSON: NaN (a row without replans has no seconds per replan)
    and infinities become null; the write is atomic (no temporary file left)."""
    import json

    import numpy as np

    from vf_lightning.evaluation.benchmark import _write_json

    data = {"a": float("nan"), "b": [1.5, float("inf"), np.float32("nan"), np.float64(2.0)], "c": {"d": -float("inf"), "e": "x"}}
    path = tmp_path / "results.json"
    _write_json(path, data, strict=True)

    def refuse(name):
        raise AssertionError(f"non-standard JSON constant {name}")

    assert json.loads(path.read_text(), parse_constant=refuse) == {"a": None, "b": [1.5, None, None, 2.0], "c": {"d": None, "e": "x"}}
    assert [p.name for p in tmp_path.iterdir()] == ["results.json"]


def test_shards_partition_the_selection():
    tasks = list(range(10))
    parts = [shard(tasks, i, 3) for i in range(3)]
    assert sorted(sum(parts, [])) == tasks and all(len(p) in (3, 4) for p in parts)
    with pytest.raises(ValueError, match="shard_index=3, num_shards=3"):
        shard(tasks, 3, 3)


def test_summarize_success_rate_standard_error_and_means():
    results = [
        {"success": True, "final_distance": 0.02, "improvement": 0.18, "initial_distance": 0.2, "num_replans": 10, "planning_seconds": 5.0},
        {"success": False, "final_distance": 0.10, "improvement": 0.10, "initial_distance": 0.2, "num_replans": 10, "planning_seconds": 15.0},
        {"success": True, "final_distance": 0.03, "improvement": 0.17, "initial_distance": 0.2, "num_replans": 0, "planning_seconds": 0.0},
        {"success": True, "final_distance": 0.01, "improvement": 0.19, "initial_distance": 0.2, "num_replans": 0, "planning_seconds": 0.0},
    ]
    s = summarize(results)
    assert s["num_tasks"] == 4 and s["success_rate"] == 0.75
    assert s["success_rate_se"] == pytest.approx(math.sqrt(0.75 * 0.25 / 4))
    assert s["final_distance"] == pytest.approx(0.04)
    assert s["final_distance_se"] == pytest.approx(0.040 / 2, rel=0.2)
    assert s["planning_seconds_per_replan"] == pytest.approx(1.0)
    assert math.isnan(s["planning_cpu_seconds_per_replan"])  # results that do not record it (before session 48)
    results[0]["planning_cpu_seconds"], results[1]["planning_cpu_seconds"] = 4.0, 12.0
    s = summarize(results)
    assert s["planning_cpu_seconds_per_replan"] == pytest.approx(0.8) and s["planning_seconds_per_replan"] == pytest.approx(1.0)
    del results[1]["planning_cpu_seconds"]  # a row resumed across the change: over the tasks that record it
    assert summarize(results)["planning_cpu_seconds_per_replan"] == pytest.approx(0.4)
    results[1]["planning_cpu_seconds"] = 12.0
    table = markdown_table("push", {"registration": s, "empty": summarize([])}, expected=4)
    assert "| plan s / replan | plan CPU s / replan | tracker error (px) |" in table
    assert "| 1.00 | 0.80 | – |" in table
    assert "| registration | 4 | 75.0 ± 21.7 | – | 4.0 ± 2.0 |" in table
    assert "| empty | 0 |" in table
    for r, px in zip(results, (True, False, False, True)):
        r["success_pixels"] = px
    s = summarize(results)
    assert s["success_rate_pixels"] == 0.5 and s["success_rate_pixels_se"] == pytest.approx(0.25)


def test_task_outcomes_classify_failures_from_the_trace():
    from vf_lightning.evaluation.benchmark import task_outcome

    def task(success, start, final, trace=None):
        out = {"success": success, "initial_distance": start, "final_distance": final}
        if trace is not None:
            out["trace"] = [{"distance": d} for d in trace]
        return out

    assert task_outcome(task(True, 0.10, 0.03)) == "success"
    assert task_outcome(task(False, 0.10, 0.104, [0.10, 0.101, 0.097])) == "untouched"
    # pushed 3 cm towards the goal and back again: touched, so not "untouched"
    assert task_outcome(task(False, 0.10, 0.104, [0.10, 0.07, 0.09])) == "short"
    assert task_outcome(task(False, 0.10, 0.25, [0.10, 0.12])) == "wrong_way"
    assert task_outcome(task(False, 0.10, 0.08)) == "short"  # no trace: the final distance decides
    assert task_outcome(task(False, 0.10, 0.104), tolerance=0.002) == "wrong_way"
    with pytest.raises(ValueError, match="got -0.01"):
        task_outcome(task(False, 0.1, 0.1), tolerance=-0.01)

    results = [task(True, 0.1, 0.02, [0.1]), task(False, 0.1, 0.1, [0.1, 0.1]), task(False, 0.1, 0.3, [0.1, 0.2])]
    s = summarize(results)
    assert s["outcomes"] == {"success": 1, "untouched": 1, "wrong_way": 1, "short": 0}
    assert summarize(results, outcome_tolerance=0.5)["outcomes"]["untouched"] == 2
    table = markdown_table("push", {"registration": s})
    assert "| row | success | untouched | wrong way | short |" in table
    assert "| registration | 1 | 1 | 1 | 0 |" in table


def test_cost_spread_summary_flags_flat_costs():
    from vf_lightning.evaluation.benchmark import _cost_spread_summary

    ranked = _cost_spread_summary([(2.0, 4.0), (1.0, 4.0), (3.0, 4.0)])  # (best, median) per replan
    assert ranked == {"cost_spread": 2.0, "cost_spread_relative": 0.5}
    flat = _cost_spread_summary([(5.0, 5.0), (5.0, 5.0)])
    assert flat == {"cost_spread": 0.0, "cost_spread_relative": 0.0}
    none = _cost_spread_summary([])
    assert math.isnan(none["cost_spread"]) and math.isnan(none["cost_spread_relative"])
    # the row summary: median over the tasks that planned; rows that never plan give NaN
    tasks = [{"success": False, "final_distance": 0.1, "improvement": 0.0, "cost_spread_relative": v} for v in (0.0, 0.2, 0.4)]
    assert summarize(tasks)["cost_spread_relative"] == pytest.approx(0.2)
    assert math.isnan(summarize([{"success": True, "final_distance": 0.0, "improvement": 0.1}])["cost_spread_relative"])


def test_motion_summary_median_and_max_over_replans():
    from vf_lightning.evaluation.benchmark import _motion_summary

    assert _motion_summary([0.1, 3.0, 0.2]) == {"predicted_pixel_motion": 0.2, "predicted_pixel_motion_max": 3.0}
    assert all(math.isnan(v) for v in _motion_summary([]).values())
    tasks = [{"success": False, "final_distance": 0.1, "improvement": 0.0, "predicted_pixel_motion": v} for v in (0.1, 0.5, 9.0)]
    assert summarize(tasks)["predicted_pixel_motion"] == pytest.approx(0.5)


def test_multiobjective_rows_report_moved_and_stationary_improvement():
    results = [
        {"success": False, "final_distance": 0.1, "improvement": 0.0, "moved_pixel_improvement": 10.0, "stationary_pixel_improvement": -1.0},
        {"success": False, "final_distance": 0.1, "improvement": 0.0, "moved_pixel_improvement": 12.0, "stationary_pixel_improvement": -2.0},
    ]
    s = summarize(results)
    assert s["moved_pixel_improvement"] == pytest.approx(11.0) and s["stationary_pixel_improvement"] == pytest.approx(-1.5)
    table = markdown_table("multiobj", {"sna": s})
    assert "| sna | 11.0 ± 1.0 | -1.5 ± 0.5 |" in table


BENCHMARK_CONFIGS = Path(__file__).resolve().parents[1] / "configs" / "benchmark"


@pytest.mark.parametrize("config", sorted(p.name for p in BENCHMARK_CONFIGS.glob("*.yaml")))
def test_every_shipped_benchmark_config_parses(config):
    """Each configs/benchmark/*.yaml parses into the evaluate CLI's types, rows named uniquely."""
    from vf_lightning.evaluation.benchmark import _parser, num_tasks

    parser = _parser()
    args = parser.parse_args(["--config", str(BENCHMARK_CONFIGS / config)])
    init = parser.instantiate(args) if hasattr(parser, "instantiate") else parser.instantiate_classes(args)
    names = [row.name for row in init["rows"]]
    assert names and len(names) == len(set(names)), names
    assert num_tasks(init["suite"]) > 0 and init["suite"].max_steps > 0
    assert init["planner"].replan_every >= 1 and init["planner"].optimizer["num_samples"] >= 1
    # the optimizer each row plans with builds (a key the plugin does not take is an error)
    from vf_lightning import registry

    for row in init["rows"]:
        assert registry.build("optimizers", {**init["planner"].optimizer, **row.optimizer}) is not None


def test_cem_overlay_restores_the_papers_optimizer_on_push_cpu():
    """push_cpu.yaml plans with iCEM (population decay 2); overlays/cem.yaml puts plain CEM back
    with the same samples, elites, bounds and warm start."""
    from vf_lightning import registry
    from vf_lightning.evaluation.benchmark import _parser
    from vf_lightning.planning.optimizers import CEM, ICEM

    parser = _parser()
    base = parser.parse_args(["--config", str(BENCHMARK_CONFIGS / "push_cpu.yaml")])
    icem = registry.build("optimizers", base.planner.optimizer)
    assert isinstance(icem, ICEM) and [icem._population(i) for i in range(3)] == [50, 25, 12]
    args = parser.parse_args(["--config", str(BENCHMARK_CONFIGS / "push_cpu.yaml"), "--config", str(BENCHMARK_CONFIGS / "overlays" / "cem.yaml")])
    cem = registry.build("optimizers", args.planner.optimizer)
    assert type(cem) is CEM and cem.num_samples == 50 and cem.num_elites == 5 and cem.num_iterations == 3
    assert cem.warm_start_std_factor == icem.warm_start_std_factor and cem.action_repeat == icem.action_repeat


def test_slow_overlay_bounds_the_planned_actions_and_changes_nothing_else():
    """overlays/slow.yaml: push_cpu.yaml's iCEM and Gaussian sampler with actions bounded to
    0.03 m per step and the stds at 0.03; the planner's plans stay inside the bound."""
    import torch

    from vf_lightning import registry
    from vf_lightning.evaluation.benchmark import parse_config

    base, _ = parse_config(["--config", str(BENCHMARK_CONFIGS / "push_cpu.yaml")])
    cfg, _ = parse_config(["--config", str(BENCHMARK_CONFIGS / "push_cpu.yaml"), "--config", str(BENCHMARK_CONFIGS / "overlays" / "slow.yaml")])
    changed = {"initial_std", "action_low", "action_high"}
    assert {k: v for k, v in cfg.planner.optimizer.items() if k not in changed} == {
        k: v for k, v in base.planner.optimizer.items() if k not in changed}
    assert (cfg.planner.optimizer["action_low"], cfg.planner.optimizer["action_high"]) == ([-0.03, -0.03], [0.03, 0.03])
    assert {k: v for k, v in cfg.planner.sampler.items() if k not in {"std", "low", "high"}} == {
        k: v for k, v in base.planner.sampler.items() if k not in {"std", "low", "high"}}
    assert cfg.rows == base.rows and cfg.suite == base.suite and cfg.planner.horizon == base.planner.horizon
    optimizer = registry.build("optimizers", cfg.planner.optimizer)
    sampler = registry.build("samplers", cfg.planner.sampler)
    seen = []

    def objective(actions):  # the optimum, 0.05 everywhere, lies outside the bound
        seen.append(actions.abs().max().item())
        return (actions - 0.05).pow(2).sum((1, 2))

    plan = optimizer.optimize(objective, horizon=13, action_dim=2, sampler=sampler, generator=torch.Generator().manual_seed(0))
    assert max(seen) <= 0.03 + 1e-6  # every evaluated sample inside, none clipped to it
    assert plan.best_actions.abs().max() <= 0.03 + 1e-6 and plan.best_actions.mean() > 0.015


def test_yaw_overlay_gives_the_registration_tracker_its_hypotheses_on_top_of_search_both():
    """overlays/search_both_yaw.yaml, layered after search_both.yaml: the registration tracker
    built for a push_cpu row gets the yaw hypotheses and the prior; everything else is search_both's."""
    from vf_lightning.evaluation.benchmark import parse_config, tracker_options
    from vf_lightning.models.registration import RegistrationNetwork
    from vf_lightning.planning.predictor import RegistrationModel
    from vf_lightning.planning.trackers import build_tracker

    overlays = BENCHMARK_CONFIGS / "overlays"
    both, _ = parse_config(["--config", str(BENCHMARK_CONFIGS / "push_cpu.yaml"), "--config", str(overlays / "search_both.yaml")])
    cfg, _ = parse_config(["--config", str(BENCHMARK_CONFIGS / "push_cpu.yaml"), "--config", str(overlays / "search_both.yaml"),
                           "--config", str(overlays / "search_both_yaw.yaml")])
    (row,) = [r for r in cfg.rows if r.name == "registration"]
    options = tracker_options(cfg, row)
    assert options["yaw_hypotheses"] == [float(a) for a in range(-60, 61, 10)] and options["yaw_prior_px"] == 0.2
    assert {k: v for k, v in options.items() if not k.startswith("yaw")} == {k: v for k, v in tracker_options(both, row).items() if not k.startswith("yaw")}
    assert tracker_options(both, row)["yaw_hypotheses"] is None
    tracker = build_tracker("registration", registration=RegistrationModel(RegistrationNetwork(down_channels=(4, 4, 4), up_channels=(4, 4, 4))), **options)
    assert tracker.yaw_hypotheses == options["yaw_hypotheses"] and tracker.search_centre == "both" and tracker.num_sources == 4
    assert options["yaw_window_deg"] is None
    windowed, _ = parse_config(["--config", str(BENCHMARK_CONFIGS / "push_cpu.yaml"), "--config", str(overlays / "search_both.yaml"),
                                "--config", str(overlays / "search_both_yaw.yaml"), "--config", str(overlays / "search_both_yaw_window.yaml")])
    assert tracker_options(windowed, row) == {**options, "yaw_window_deg": 20.0}


def test_uniform_step_weight_overlay_changes_only_the_registration_cost_weight():
    """overlays/uniform_step_weights.yaml: the push_cpu registration row with final_step_weight 1,
    its tracker and cost otherwise as in push_cpu.yaml, and a cost that weights every step alike."""
    import torch

    from vf_lightning import registry
    from vf_lightning.evaluation.benchmark import parse_config
    from vf_lightning.planning.costs import step_weights

    base, _ = parse_config(["--config", str(BENCHMARK_CONFIGS / "push_cpu.yaml")])
    cfg, _ = parse_config(["--config", str(BENCHMARK_CONFIGS / "push_cpu.yaml"), "--config", str(BENCHMARK_CONFIGS / "overlays" / "uniform_step_weights.yaml")])
    (row,) = cfg.rows
    (ref,) = [r for r in base.rows if r.name == "registration"]
    assert row.name == "registration" and row.tracker == ref.tracker == "registration"
    assert row.cost == {**ref.cost, "final_step_weight": 1.0} and ref.cost["final_step_weight"] == 10.0
    assert cfg.planner == base.planner and cfg.suite == base.suite
    cost = registry.build("costs", row.cost)
    assert cost.final_step_weight == 1.0
    assert torch.equal(step_weights(13, cost.final_step_weight), torch.ones(13))


def test_training_scene_warnings_name_the_fields_that_differ(tmp_path):
    """`evaluate` warns when a checkpoint's play data came from another scene than the suite's."""
    import torch

    from vf_lightning.evaluation.benchmark import (
        BenchmarkConfig,
        FamilyConfig,
        SuiteConfig,
        training_scene_warnings,
    )

    cfg = BenchmarkConfig(suite=SuiteConfig(families=[FamilyConfig(name="push", num_tasks=1)]), env={"num_objects": 1})
    same = tmp_path / "same.ckpt"
    torch.save({"PlayDataModule": {"data_env": {"num_objects": 2, "object_scale": 1.5, "object_two_tone": True}}}, same)
    assert training_scene_warnings(same, cfg) == []  # object counts are a task choice
    old = tmp_path / "old.ckpt"  # data collected before object_scale existed: the 1.0 scene
    torch.save({"PlayDataModule": {"data_env": {"num_objects": 2, "image_height": 48}}}, old)
    (line,) = training_scene_warnings(old, cfg)
    assert "'push'" in line and "object_scale: trained=1.0 used=1.5" in line
    assert "object_two_tone: trained=False used=True" in line
    bare = tmp_path / "bare.ckpt"
    torch.save({"state_dict": {}}, bare)
    (line,) = training_scene_warnings(bare, cfg)
    assert "does not record the scene" in line


def test_a_cost_model_is_checked_against_the_scene_its_images_were_rendered_in(tmp_path):
    """A classifier's or DSAE's checkpoint records the relative data's scene (its data module's
    state), and ``images_only`` compares what a still image shows: a moved camera or another
    light is a difference, friction is not."""
    import torch

    from vf_lightning.data.relative import RelativeTasksDataModule
    from vf_lightning.evaluation.benchmark import (
        BenchmarkConfig,
        FamilyConfig,
        SuiteConfig,
        training_scene_warnings,
    )

    moved = {"front": {"position": [0.1, -0.45, 0.5], "target": [0.0, 0.05, 0.0], "fovy": 45.0}}
    suite = SuiteConfig(families=[FamilyConfig(name="relative", num_tasks=1)])
    default, turned = tmp_path / "default.ckpt", tmp_path / "turned.ckpt"
    for path, scene in ((default, None), (turned, {"camera_placements": moved, "light_diffuse": 0.2})):
        dm = RelativeTasksDataModule(data_dir="unused", cameras=["front"], scene=scene)
        torch.save({"RelativeTasksDataModule": dm.state_dict()}, path)
    cfg = BenchmarkConfig(suite=suite, env={"num_objects": 2, "cameras": ["front"]})
    assert training_scene_warnings(default, cfg, images_only=True) == []
    (line,) = training_scene_warnings(turned, cfg, images_only=True)
    assert "camera_placements: trained={'front': {'position': [0.1, -0.45, 0.5]" in line
    assert "light_diffuse: trained=0.2 used=0.35" in line
    same = BenchmarkConfig(suite=suite, env={"num_objects": 2, "cameras": ["front"], "camera_placements": moved, "light_diffuse": 0.2})
    assert training_scene_warnings(turned, same, images_only=True) == []
    slippery = BenchmarkConfig(suite=suite, env={"num_objects": 2, "cameras": ["front"], "table_friction": [0.1, 0.005, 0.0001]})
    assert training_scene_warnings(default, slippery, images_only=True) == []  # a still image shows no friction
    (line,) = training_scene_warnings(default, slippery)
    assert "table_friction" in line
    # only the camera the model saw counts: a moved side camera is no difference, unless the
    # cost judges that camera (its view index), which it was never trained on
    two = BenchmarkConfig(suite=suite, env={"num_objects": 2, "cameras": ["front", "side"], "camera_placements": {"side": moved["front"]}})
    assert training_scene_warnings(default, two, images_only=True) == []
    assert training_scene_warnings(default, two, images_only=True, view=0) == []
    (line,) = training_scene_warnings(default, two, images_only=True, view=1)
    assert "camera: trained='front' used='side' (view 1 of ['front', 'side'])" in line
    other = tmp_path / "weights.npz"  # a third-party cost's checkpoint of another format
    other.write_bytes(b"not a torch file")
    (line,) = training_scene_warnings(other, cfg, images_only=True)
    assert line.startswith(f"cannot read the scene of {other} (") and "cannot check it" in line


def test_training_scene_warnings_compare_cameras_lights_and_friction(tmp_path):
    """A suite whose YAML env moves a camera or changes a friction or a light is another scene
    than play data collected at the defaults (whose spec does not name those fields), and the
    same settings recorded in the data's spec are no difference."""
    import torch

    from vf_lightning.evaluation.benchmark import (
        BenchmarkConfig,
        FamilyConfig,
        SuiteConfig,
        training_scene_warnings,
    )

    placement = {"position": [0.0, -0.45, 0.6], "target": [0.0, 0.0, 0.0], "fovy": 45.0}
    env = {"num_objects": 1, "table_friction": [0.3, 0.005, 0.0001], "light_diffuse": 0.2, "camera_placements": {"front": placement}}
    cfg = BenchmarkConfig(suite=SuiteConfig(families=[FamilyConfig(name="push", num_tasks=1)]), env=env)
    default = tmp_path / "default.ckpt"
    torch.save({"PlayDataModule": {"data_env": {"num_objects": 1, "object_scale": 1.5, "object_two_tone": True}}}, default)
    (line,) = training_scene_warnings(default, cfg)
    assert "table_friction: trained=(0.6, 0.005, 0.0001) used=(0.3, 0.005, 0.0001)" in line
    assert "light_diffuse: trained=0.35 used=0.2" in line
    assert "camera_placements: trained={'front'" in line and "'side'" not in line
    same = tmp_path / "same.ckpt"
    torch.save({"PlayDataModule": {"data_env": {"object_scale": 1.5, "object_two_tone": True, **env}}}, same)
    assert training_scene_warnings(same, cfg) == []


def test_tracker_summary_skips_the_first_replan_and_rows_without_ground_truth():
    from vf_lightning.evaluation.benchmark import _tracker_summary

    trace = [{"tracker_error": 0.0}, {"tracker_error": 1.0}, {"tracker_error": 3.0}, {"tracker_error": float("nan")}]
    assert _tracker_summary(trace) == {"tracker_error": 2.0, "tracker_error_max": 3.0}
    assert all(math.isnan(v) for v in _tracker_summary([{"tracker_error": 0.0}]).values())
    tasks = [{"success": False, "final_distance": 0.1, "improvement": 0.0, "tracker_error": v} for v in (0.5, 1.5, 4.0)]
    summary = summarize(tasks)
    assert summary["tracker_error"] == pytest.approx(1.5)
    table = markdown_table("push", {"registration": summary})
    line = next(x for x in table.splitlines() if x.startswith("| registration |"))
    assert "tracker error (px)" in table.splitlines()[2] and line.endswith("| 1.50 |")


def test_training_scene_warnings_compare_each_family_with_the_closest_training_scene(tmp_path):
    """A model trained on several data sets (PlayDataModule with a list of data_dir) records
    every scene; a family warns only if none of them matches it."""
    import torch

    from vf_lightning.evaluation.benchmark import (
        BenchmarkConfig,
        FamilyConfig,
        SuiteConfig,
        training_scene_warnings,
    )

    families = [FamilyConfig(name="lift", num_tasks=1), FamilyConfig(name="cloth_fold", num_tasks=1, env={"cloth": True, "num_objects": 0})]
    cfg = BenchmarkConfig(suite=SuiteConfig(families=families), env={"num_objects": 1, "action_space": "xyz_yaw_grasp"})
    base = {"object_scale": 1.5, "object_two_tone": True, "action_space": "xyz_yaw_grasp"}
    grasp, cloth = dict(base, num_objects=4, cloth=False), dict(base, num_objects=0, cloth=True)
    both = tmp_path / "both.ckpt"
    torch.save({"PlayDataModule": {"data_env": grasp, "data_envs": [grasp, cloth]}}, both)
    assert training_scene_warnings(both, cfg) == []
    grasp_only = tmp_path / "grasp.ckpt"
    torch.save({"PlayDataModule": {"data_env": grasp}}, grasp_only)
    (line,) = training_scene_warnings(grasp_only, cfg)
    assert "'cloth_fold'" in line and "cloth: trained=False used=True" in line


def test_planner_reflex_needs_a_sampler_with_a_grasp_reflex(tmp_path, capsys):
    """planner.reflex applies the sampler's reflex to every candidate: a Gaussian sampler has
    none, and the row says so before any task runs."""
    from evaluate_helpers import write_config

    from vf_lightning.evaluation.benchmark import main

    config = write_config(tmp_path / "c.yaml", tmp_path / "out", [{"name": "oracle", "model": "simulator", "tracker": "ground_truth"}])
    text = config.read_text().replace("planner:\n", "planner:\n  reflex: true\n", 1)
    config.write_text(text)
    assert main(["--config", str(config), "--tasks", "0"]) == 2
    err = capsys.readouterr().err
    assert "row 'oracle': planner.reflex needs a sampler with a grasp reflex (grasp_reflex, cloth); got {" in err
    assert "'name': 'gaussian'" in err
    assert not list((tmp_path / "out").glob("tasks/oracle/*.json"))


def test_summary_counts_each_family_of_a_multitask_row():
    from vf_lightning.evaluation.benchmark import markdown_table, summarize

    def task(family, success, final):
        return {"family": family, "success": success, "success_pixels": True, "final_distance": final,
                "initial_distance": 0.2, "improvement": 0.2 - final}

    results = [task("push", True, 0.01), task("push", False, 0.09), task("lift", False, 0.07)]
    summary = summarize(results)
    assert summary["families"] == {
        "push": {"num_tasks": 2, "successes": 1, "successes_pixels": 2, "final_distance": pytest.approx(0.05)},
        "lift": {"num_tasks": 1, "successes": 0, "successes_pixels": 1, "final_distance": pytest.approx(0.07)},
    }
    table = markdown_table("multitask", {"mpc": summary})
    assert "| mpc | 1/2 (px 2; 5.0 cm) | 0/1 (px 1; 7.0 cm) |" in table
    # one family: no per-family table
    assert "| row | push |" not in markdown_table("push", {"mpc": summarize(results[:2])})


def test_hold_and_search_both_overlays_set_only_their_own_fields():
    from vf_lightning.evaluation.benchmark import parse_config, tracker_options

    base, _ = parse_config(["--config", str(BENCHMARK_CONFIGS / "push_cpu.yaml")])
    cfg, _ = parse_config(["--config", str(BENCHMARK_CONFIGS / "push_cpu.yaml"), "--config", str(BENCHMARK_CONFIGS / "overlays" / "hold.yaml")])
    assert base.planner.hold_within_px is None and cfg.planner.hold_within_px == 2.0
    assert cfg.planner.rest_action is None  # zeros: the tabletop's position deltas
    cfg.planner.hold_within_px = None
    assert cfg.planner == base.planner and cfg.rows == base.rows and cfg.suite == base.suite
    both, _ = parse_config(["--config", str(BENCHMARK_CONFIGS / "push_cpu.yaml"), "--config", str(BENCHMARK_CONFIGS / "overlays" / "search_both.yaml")])
    assert base.registration.search_centre == "reference" and (both.registration.search_centre, both.registration.centre_step) == ("both", 8)
    both.registration.search_centre = "reference"
    assert both.registration == base.registration and both.planner == base.planner and both.rows == base.rows
    noisy, _ = parse_config(["--config", str(BENCHMARK_CONFIGS / "push_cpu.yaml"), "--config", str(BENCHMARK_CONFIGS / "overlays" / "ground_truth_noise.yaml")])
    (gt,) = [r for r in base.rows if r.name == "ground_truth_registration"]
    assert [r.tracker_options for r in noisy.rows] == [{"noise_px": 1.0}, {"noise_px": 2.0}]
    for row in noisy.rows:  # the ground-truth row but for the noise
        assert (row.tracker, row.cost, row.mode, row.model) == (gt.tracker, gt.cost, gt.mode, gt.model)
    assert noisy.planner == base.planner and noisy.registration == base.registration
    fused, _ = parse_config(["--config", str(BENCHMARK_CONFIGS / "push_cpu.yaml"), "--config", str(BENCHMARK_CONFIGS / "overlays" / "registration_fused.yaml")])
    assert [(r.name, r.model, r.tracker, r.tracker_options) for r in fused.rows] == [
        ("registration_fused", "predictor", "registration", {"fuse": True}),
        ("simulator_registration_fused", "simulator", "registration", {"fuse": True}),
    ]
    for row in fused.rows:  # scored as the ground-truth row is
        assert row.cost == gt.cost and tracker_options(fused, row)["fuse"] is True
    assert fused.planner == base.planner and fused.registration == base.registration


def test_planner_seed_overlay_changes_only_the_planner_seed_of_the_ground_truth_row():
    from vf_lightning.evaluation.benchmark import _fingerprint, parse_config

    base, _ = parse_config(["--config", str(BENCHMARK_CONFIGS / "push_cpu.yaml")])
    seeds, _ = parse_config(["--config", str(BENCHMARK_CONFIGS / "push_cpu.yaml"), "--config", str(BENCHMARK_CONFIGS / "overlays" / "planner_seed.yaml")])
    (gt,) = [r for r in base.rows if r.name == "ground_truth_registration"]
    assert [(r.name, r.planner) for r in seeds.rows] == [
        ("ground_truth_registration", {}), ("ground_truth_seed1", {"seed_offset": 1}), ("ground_truth_seed2", {"seed_offset": 2}),
    ]
    assert seeds.rows[0] == gt and _fingerprint(seeds, seeds.rows[0], 3) == _fingerprint(base, gt, 3)  # resumes the suite's row
    for row in seeds.rows[1:]:
        assert (row.tracker, row.cost, row.mode, row.model, row.tracker_options) == (gt.tracker, gt.cost, gt.mode, gt.model, gt.tracker_options)
    assert seeds.planner == base.planner and seeds.registration == base.registration


def test_adaptation_overlay_sets_only_the_predictors_adaptation():
    from vf_lightning.evaluation.benchmark import _fingerprint, parse_config

    base, _ = parse_config(["--config", str(BENCHMARK_CONFIGS / "push_cpu.yaml")])
    cfg, _ = parse_config(["--config", str(BENCHMARK_CONFIGS / "push_cpu.yaml"), "--config", str(BENCHMARK_CONFIGS / "overlays" / "adaptation.yaml")])
    assert base.predictor.adaptation is None and cfg.predictor.adaptation == {"steps": 3, "lr": 0.0001}
    assert cfg.predictor.checkpoint == base.predictor.checkpoint and cfg.planner == base.planner and cfg.rows == base.rows
    (gt,) = [r for r in cfg.rows if r.name == "ground_truth_registration"]
    # the same fingerprint as the command-line form the session-34 rows were run with
    cli, _ = parse_config(["--config", str(BENCHMARK_CONFIGS / "push_cpu.yaml"), "--predictor.adaptation", "{steps: 3, lr: 0.0001}"])
    assert _fingerprint(cfg, gt, 0) == _fingerprint(cli, gt, 0) != _fingerprint(base, gt, 0)
