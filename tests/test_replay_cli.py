"""vf_lightning.evaluation.replay_cli: the command line the replay scripts in benchmarks/ share."""

from __future__ import annotations

import json

import pytest
import torch
from evaluate_helpers import write_config

from vf_lightning.evaluation import replay_cli
from vf_lightning.evaluation.benchmark import main


@pytest.fixture(scope="module")
def finished_row(tmp_path_factory):
    """A real ``evaluate`` output folder: the random row on 3 tasks of 3 steps."""
    tmp = tmp_path_factory.mktemp("replay_cli")
    config = write_config(tmp / "c.yaml", tmp / "out", [{"name": "random", "mode": "random"}], num_tasks=3, max_steps=3)
    assert main(["--config", str(config), "--num_gifs", "0"]) == 0
    return config, tmp / "out"


def test_the_parser_has_the_shared_arguments_and_the_scripts_own():
    p = replay_cli.replay_parser("probe", num_threads=True, default_config=("a.yaml", "b.yaml"))
    p.add_argument("--min_move", type=float, default=0.01)
    args = p.parse_args(["--row", "out:random", "--tasks", "0:2", "--min_move", "0.02"])
    assert (args.config, args.row, args.tasks, args.num_threads, args.output, args.min_move) == (
        ["a.yaml", "b.yaml"], "out:random", "0:2", 1, None, 0.02)
    assert not hasattr(replay_cli.replay_parser("probe").parse_args(["--row", "x:y"]), "num_threads")
    with pytest.raises(SystemExit):  # --row is required
        replay_cli.replay_parser("probe").parse_args([])


def test_load_row_reads_the_layered_config_and_the_selected_tasks(finished_row, tmp_path):
    config, out = finished_row
    # a second layer changes a value: load_row's config has it, as evaluate --config A --config B would
    overlay = tmp_path / "overlay.yaml"
    overlay.write_text("planner:\n  replan_every: 2\n")
    p = replay_cli.replay_parser("probe", num_threads=True)
    args = p.parse_args(["--config", str(config), str(overlay), "--row", f"{out}:random", "--tasks", "0,2", "--num_threads", "2"])
    threads = torch.get_num_threads()
    try:
        cfg, results = replay_cli.load_row(args)
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(threads)
    assert cfg.planner.replan_every == 2 and replay_cli.config_from([str(config)]).planner.replan_every != 2
    assert sorted(results) == [0, 2]
    recorded = json.loads((out / "tasks" / "random" / "0002.json").read_text())
    assert results[2]["actions"] == recorded["actions"]


def test_load_row_names_a_bad_row_tasks_or_thread_count(finished_row):
    config, out = finished_row
    p = replay_cli.replay_parser("probe", num_threads=True)

    def load(*extra):
        return replay_cli.load_row(p.parse_args(["--config", str(config), *extra]))

    with pytest.raises(ValueError, match="--tasks '7:9'"):
        load("--row", f"{out}:random", "--tasks", "7:9")
    with pytest.raises((ValueError, FileNotFoundError), match="no_such_row"):
        load("--row", f"{out}:no_such_row")
    with pytest.raises(ValueError, match="--num_threads must be >= 1, got 0"):
        load("--row", f"{out}:random", "--num_threads", "0")


def test_write_output_writes_the_command_extra_fields_summary_and_tasks(tmp_path):
    p = replay_cli.replay_parser("probe")
    target = tmp_path / "deep" / "r.json"
    args = p.parse_args(["--row", "x:y", "--output", str(target)])
    replay_cli.write_output(args, ["--row", "x:y"], {"n": 1}, [{"task_index": 0}], angles=[0.0, 10.0])
    assert json.loads(target.read_text()) == {"argv": ["--row", "x:y"], "angles": [0.0, 10.0], "summary": {"n": 1}, "tasks": [{"task_index": 0}]}
    # without --output nothing is written
    replay_cli.write_output(p.parse_args(["--row", "x:y"]), None, {}, [])
    assert sorted(x.name for x in tmp_path.rglob("*")) == ["deep", "r.json"]
