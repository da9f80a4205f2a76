"""The command line, run as a user runs it: ``python -m vf_lightning ...`` in a subprocess."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def run_cli(*args: str, cwd: Path | None = None, env_extra: dict[str, str] | None = None, timeout: float = 300) -> subprocess.CompletedProcess:
    env = dict(os.environ, WANDB_MODE="disabled", PYTHONWARNINGS="ignore")
    env.update(env_extra or {})
    return subprocess.run(
        [sys.executable, "-m", "vf_lightning", *args],
        cwd=cwd or ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_help_lists_every_command():
    result = run_cli("--help")
    assert result.returncode == 0, result.stderr
    for command in ("fit", "validate", "test", "predict", "collect", "evaluate", "plugins"):
        assert f"  {command} " in result.stdout


def test_console_script_is_installed():
    script = Path(sys.executable).with_name("vf-lightning")
    assert script.exists(), f"console script missing at {script}"
    result = subprocess.run([str(script), "--help"], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0 and "collect" in result.stdout


def test_unknown_command_is_named_with_a_suggestion():
    result = run_cli("fitt")
    assert result.returncode == 2
    assert "'fitt'" in result.stderr and "Did you mean 'fit'?" in result.stderr


def test_plugins_table_lists_builtins():
    result = run_cli("plugins")
    assert result.returncode == 0, result.stderr
    header = result.stdout.splitlines()[0].split()
    assert header == ["group", "name", "target", "distribution", "version", "status"]
    for name in ("pixel_distance", "registration", "image_mse", "gaussian", "grasp_reflex", "cloth", "object_push", "cem", "icem", "mppi"):
        assert f" {name} " in result.stdout


def test_plugins_group_filter_and_bad_group():
    result = run_cli("plugins", "--group", "optimizers")
    assert result.returncode == 0, result.stderr
    assert "cem" in result.stdout and "pixel_distance" not in result.stdout
    result = run_cli("plugins", "--group", "bogus")
    assert result.returncode != 0
    assert "'bogus'" in result.stderr


BORING = "lightning.pytorch.demos.boring_classes"


def test_fit_runs_lightning_with_omegaconf_interpolation(tmp_path):
    config = tmp_path / "boring.yaml"
    config.write_text(
        f"""
model:
  class_path: {BORING}.BoringModel
data:
  class_path: {BORING}.BoringDataModule
trainer:
  max_steps: 2
  max_epochs: ${{trainer.max_steps}}
  limit_val_batches: 1
  logger: false
  enable_progress_bar: false
  enable_checkpointing: false
  default_root_dir: {tmp_path}
"""
    )
    result = run_cli("fit", "--config", str(config), "--print_config")
    assert result.returncode == 0, result.stderr
    assert "max_epochs: 2" in result.stdout and "seed_everything: 0" in result.stdout
    result = run_cli("fit", "--config", str(config), cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "config.yaml").exists()  # the config LightningCLI saves beside the run
    result = run_cli("fit", "--config", str(config), cwd=tmp_path)
    assert result.returncode == 0, "a second run must overwrite the saved config:\n" + result.stderr


def test_fit_config_error_names_the_bad_key(tmp_path):
    config = tmp_path / "bad.yaml"
    config.write_text(
        f"""
model:
  class_path: {BORING}.BoringModel
data:
  class_path: {BORING}.BoringDataModule
trainer:
  max_stepz: 3
"""
    )
    result = run_cli("fit", "--config", str(config))
    assert result.returncode != 0
    assert "max_stepz" in result.stderr


def test_fit_bad_value_is_named(tmp_path):
    result = run_cli("fit", "--model", f"{BORING}.BoringModel", "--data", f"{BORING}.BoringDataModule", "--trainer.max_steps", "many")
    assert result.returncode != 0
    assert "many" in result.stderr


@pytest.mark.parametrize("command", ["collect", "evaluate"])
def test_other_commands_have_help(command):
    result = run_cli(command, "--help")
    assert result.returncode == 0, result.stderr
    assert "--config" in result.stdout


def test_pip_installed_plugin_appears_without_touching_project_code(tmp_path):
    target = tmp_path / "site"
    install = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation", "--target", str(target), str(ROOT / "plugins" / "vf-cost-example")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert install.returncode == 0, install.stderr
    result = run_cli("plugins", "--group", "costs", env_extra={"PYTHONPATH": str(target)})
    assert result.returncode == 0, result.stderr
    row = [line for line in result.stdout.splitlines() if " pixel_l1 " in line]
    assert row and "vf_cost_example:ExpectedL1PixelCost" in row[0] and "vf-cost-example" in row[0]
    check = subprocess.run(
        [
            sys.executable,
            "-c",
            "import torch; from vf_lightning import registry; from vf_lightning.base import Rollout, Goal;"
            "c = registry.build('costs', {'name': 'pixel_l1', 'final_step_weight': 1.0});"
            "d = torch.zeros(2, 1, 1, 1, 4, 4); d[0, 0, 0, 0, 1, 1] = 1; d[1, 0, 0, 0, 3, 3] = 1;"
            "print(c(Rollout(actions=torch.zeros(2, 1, 2), pixel_distributions=d), Goal(goal_pixels=torch.tensor([[[1.0, 1.0]]]))).tolist())",
        ],
        env=dict(os.environ, PYTHONPATH=str(target)),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert check.returncode == 0, check.stderr
    assert check.stdout.strip() == "[0.0, 4.0]"
