"""``python -m vf_lightning fit`` meta-trains the CAML classifier end to end (tiny budget)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

# ~25 s on the 2-core CPU (process start-up, rendering, 2 meta-steps, validation; session 48),
# so it runs in the default suite: the only end-to-end CAML fit
pytestmark = [pytest.mark.render]

CONFIG = """
seed_everything: 0
model:
  class_path: vf_lightning.models.caml_module.CAMLModule
  init_args:
    conv_channels: [4, 4, 4]
    fc_widths: [8]
    test_inner_steps: 2
    learn_inner_lr: true
data:
  class_path: vf_lightning.data.relative.RelativeTasksDataModule
  init_args:
    data_dir: {data_dir}
    train_pairs: 1
    val_pairs: 1
    images_per_direction: 3
    image_height: 24
    image_width: 24
    meta_batch_size: 4
    support_size: 2
    query_positives: 1
    query_negatives: 2
    tasks_per_epoch: 8
trainer:
  accelerator: cpu
  max_steps: 2
  limit_val_batches: 1
  inference_mode: false
  enable_progress_bar: false
  default_root_dir: {root}
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: {root}
      name: caml
"""


def test_fit_through_the_cli_writes_a_checkpoint_the_cost_loads(tmp_path: Path):
    config = tmp_path / "caml.yaml"
    config.write_text(CONFIG.format(data_dir=tmp_path / "data", root=tmp_path / "runs"))
    env = {**os.environ, "WANDB_MODE": "disabled", "OMP_NUM_THREADS": "1"}
    env.setdefault("MUJOCO_GL", "egl")
    proc = subprocess.run(
        [sys.executable, "-m", "vf_lightning", "fit", "--config", str(config)],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (tmp_path / "data" / "train.h5").exists() and (tmp_path / "data" / "val.h5").exists()
    ckpts = sorted((tmp_path / "runs").rglob("*.ckpt"))
    assert ckpts, f"no checkpoint under {tmp_path / 'runs'}"
    metrics = next((tmp_path / "runs").rglob("metrics.csv")).read_text()
    for key in ("val/acc_before", "val/acc_after", "val/acc_after_test_steps", "train/loss_epoch"):
        assert key in metrics

    # the scene of the rendered images, which evaluate checks a classifier cost's suite against
    saved = torch.load(ckpts[-1], map_location="cpu", weights_only=False)["RelativeTasksDataModule"]
    assert saved == {"data_env": {"cameras": ["front"], "view": "front", "image_height": 24, "image_width": 24, "object_scale": 1.5, "object_two_tone": True}}

    from vf_lightning.base import Goal, Rollout
    from vf_lightning.planning.classifier_cost import ClassifierCost

    cost = ClassifierCost(checkpoint=str(ckpts[-1]), support_images=torch.rand(2, 3, 24, 24), mode="neg_log")
    c = cost(Rollout(actions=torch.zeros(3, 2, 2), images=torch.rand(3, 2, 1, 3, 24, 24)), Goal())
    assert c.shape == (3,) and torch.isfinite(c).all() and (c > 0).all()
