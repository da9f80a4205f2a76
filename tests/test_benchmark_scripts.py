"""The benchmark scripts' own documentation: what ``--help`` prints is the command as written."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest
from config_worker import run_python

SCRIPTS = sorted((Path(__file__).resolve().parents[1] / "benchmarks").glob("*.py"))


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.name)
def test_docstring_keeps_its_line_continuations(script):
    """A ``\\`` at the end of a line in a plain (non-raw) docstring joins the lines, so the
    multi-line example commands that ``--help`` prints would collapse into one run-on line."""
    tree = ast.parse(script.read_text())
    doc = ast.get_docstring(tree, clean=False)
    assert doc is not None, f"{script.name} has no module docstring"
    node = tree.body[0].value
    source = ast.get_source_segment(script.read_text(), node)
    literal = source[source.index('"""') + 3:source.rindex('"""')]
    assert doc == literal or not source.startswith('"""'), (
        f"{script.name}: its docstring reads differently from its source (an escape such as a trailing "
        "backslash is interpreted); make it a raw string (r\"\"\")")


def test_help_prints_the_archive_example_one_option_a_line():
    script = next(s for s in SCRIPTS if s.name == "archive_rows.py")
    run = subprocess.run([sys.executable, str(script), "--help"], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert "    python benchmarks/archive_rows.py \\\n        --row gt_seed2=" in run.stdout


SEED_ROWS = Path(__file__).resolve().parents[1] / "benchmarks" / "seed_rows.sh"


def _seed_rows(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", str(SEED_ROWS), *args], capture_output=True, text=True, timeout=60)


def test_seed_rows_runs_the_sets_chunk_by_chunk_with_the_seed_rows_settings():
    """``seed_rows.sh --dry_run``: per chunk of tasks, the main rows then the yaw row, each an
    ``evaluate`` of push_cpu.yaml that parses, with planner stream 2, the seed's fine-tune, the
    registration search of its set; then the archive of the four rows."""
    from vf_lightning.evaluation import benchmark as bm

    run = _seed_rows("--seed", "3", "--tasks", "0:12", "--archive", "rows.json", "--dry_run")
    assert run.returncode == 0, run.stderr
    commands = [line.split()[1:] for line in run.stdout.splitlines() if line.startswith("[dry_run] ")]
    evaluates, (archive,) = commands[:-1], commands[-1:]
    value = lambda cmd, key: cmd[cmd.index(key) + 1]  # noqa: E731
    assert [(value(c, "--tasks"), value(c, "--only")) for c in evaluates] == [
        (r, rows) for r in ("0:5", "5:10", "10:12")
        for rows in ("[ground_truth_registration,registration,predictor_propagation]", "[registration]")
    ]
    skip = {"--only", "--tasks", "--jobs"}  # evaluate's own options, not the config's

    def config(cmd):
        assert cmd[:4] == ["python", "-m", "vf_lightning", "evaluate"]
        return bm.parse_config([a for i, a in enumerate(cmd[4:], 4) if a not in skip and cmd[i - 1] not in skip])[0]

    main_cfg, yaw_cfg = config(evaluates[0]), config(evaluates[1])
    for cfg in (main_cfg, yaw_cfg):
        assert cfg.planner.seed_offset == 2 and cfg.num_threads == 1 and cfg.num_gifs == 0
        assert cfg.predictor.checkpoint == "outputs/seed3/dna_finetune/checkpoints/last.ckpt"
        assert cfg.registration.search_centre == "both"
    assert main_cfg.output_dir == "outputs/benchmark/push_cpu_seed3" and main_cfg.registration.yaw_hypotheses is None
    assert yaw_cfg.output_dir == "outputs/benchmark/push_cpu_seed3_yaw" and yaw_cfg.registration.yaw_window_deg == 20
    assert archive[:2] == ["python", "benchmarks/archive_rows.py"]
    labels = [value(archive[i:], "--row").split("=")[0] for i, a in enumerate(archive) if a == "--row"]
    assert labels == ["gt_seed3", "registration_seed3", "propagation_seed3", "registration_yaw_seed3"]
    assert value(archive, "--output") == "rows.json"


@pytest.mark.parametrize(
    "args, message",
    [
        ([], "--seed needs a non-negative integer"),
        (["--seed", "3", "--tasks", "9:3"], "--tasks needs A:B with A < B"),
        (["--seed", "3", "--chunk", "0"], "--chunk needs a whole number of tasks >= 1, got '0'"),
        (["--seed", "3", "--jobs", "x"], "--jobs needs a whole number of workers >= 1, got 'x'"),
        (["--seed", "3", "--tasks", "40:55"], "--tasks 40:55 reaches past push_cpu.yaml's 50 tasks"),
        (["--seed", "3", "main", "main"], "set 'main' is given twice"),
        (["--seed", "3", "--archive", "benchmarks/results/rows_push_seed1_s39.json"], "exists (archives are not replaced)"),
        (["--seed", "3", "sideways"], "unknown set 'sideways'; expected main or yaw"),
        (["--seed", "3", "--archive", "rows.txt"], "--archive needs a .json file"),
        (["--seed", "3", "--bogus"], "unknown option '--bogus'"),
        (["--seed", "0987"], "no predictor at outputs/seed987/dna_finetune/checkpoints/last.ckpt: train it first"),
    ],
)
def test_seed_rows_refuses_bad_arguments_naming_them(args, message):
    run = _seed_rows(*args)
    assert run.returncode == 2 and message in run.stderr, run.stderr
    assert "[dry_run]" not in run.stdout and "evaluate" not in run.stdout


def test_issue7_targets_reproduces_the_archived_trainings_pooled_gaps():
    """The three archived stream-2 trainings give the figures the notes report (session 40:
    registration - propagation pooled -1.3 +- 4.8, registration - ground truth -10.0 +- 5.2,
    150 episodes), and a malformed training is refused by name."""
    results = Path(__file__).resolve().parents[1] / "benchmarks" / "results"
    r, s1, p1, s2 = (results / f for f in ("rows_push_rebuilt_seed2_s38.json", "rows_push_seed1_s39.json",
                                             "rows_push_seed1_propagation_s39.json", "rows_push_seed2_0-49_s40.json"))
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "issue7_targets.py"
    args = ["--training", f"retrain={r}:ground_truth_seed2,{r}:registration_seed2,{r}:propagation_seed2",
            "--training", f"seed1={s1}:gt_seed1,{s1}:registration_seed1,{p1}:propagation_seed1",
            "--training", f"seed2={s2}:gt_train_seed2,{s2}:registration_train_seed2,{s2}:propagation_train_seed2",
            "--random", f"{r}:random_seed2"]
    run = run_python([sys.executable, str(script), *args], timeout=120)
    assert run.returncode == 0, run.stderr
    lines = run.stdout.splitlines()
    assert "| registration success ≥ 66 % | 12 % | 32 % | 28 % | 24.0 % | no |" in lines
    assert "| registration − propagation ≥ +20 (points) | -6.0 ± 6.6 | +0.0 ± 9.0 | +2.0 ± 8.3 | -1.3 ± 4.8 | no |" in lines
    assert "| registration − ground truth ≥ −15 (points) | -8.0 ± 7.5 | -2.0 ± 8.8 | -20.0 ± 9.0 | -10.0 ± 5.2 | yes |" in lines
    assert lines[-1].endswith("| 2 of 3 trainings |")
    bad = run_python([sys.executable, str(script), "--training", f"x={r}:registration_seed2", "--random", f"{r}:random_seed2"],
                         timeout=120)
    assert bad.returncode == 2 and "expected NAME=GT,REG,PROP" in bad.stderr
