"""Test helpers for the evaluate tests: a tiny SNA checkpoint trained for one step on real play data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import yaml
from torch.utils.data import DataLoader

#: rows that need no trained model (fast): the sampler's actions and the simulator oracle
FAST_ROWS = [{"name": "random", "mode": "random"}, {"name": "oracle", "model": "simulator", "tracker": "ground_truth"}]


def real_play_windows(num: int = 2, length: int = 4, cameras=("front",)) -> list[dict[str, torch.Tensor]]:
    """``num`` short trajectories of the real tabletop under the collection sampler."""
    from vf_lightning.envs.tabletop import make_env
    from vf_lightning.sampling.gaussian import GaussianSampler

    env = make_env(seed=0, cameras=tuple(cameras))
    sampler = GaussianSampler(std=[0.05, 0.05], low=-0.05, high=0.05)
    out = []
    for n in range(num):
        ts = env.reset(seed=n)
        sampler.reset(n)
        images, states, actions = [ts.observation["images"]], [ts.observation["state"]], []
        for _ in range(length - 1):
            a = sampler.act(ts.observation["state"])
            ts = env.step(a)
            actions.append(a)
            images.append(ts.observation["images"])
            states.append(ts.observation["state"])
        out.append(
            {
                "images": torch.as_tensor(np.stack(images)).permute(0, 1, 4, 2, 3).float() / 255.0,
                "actions": torch.as_tensor(np.stack(actions), dtype=torch.float32),
                "states": torch.as_tensor(np.stack(states), dtype=torch.float32),
            }
        )
    env.close()
    return out


def tiny_predictor_checkpoint(directory: Path, cameras=("front",)) -> Path:
    """Train an ngf=4 SNA for one step on real play windows and save a Lightning checkpoint."""
    from lightning.pytorch import Trainer

    from vf_lightning.models.sna import SNAPredictor
    from vf_lightning.models.video_prediction import VideoPredictionModule

    torch.manual_seed(0)
    net = SNAPredictor(action_dim=2, ngf=4, num_transformed_images=1, lstm_kernel_size=3)
    module = VideoPredictionModule(net=net, tv_weight=0.0)
    loader = DataLoader(real_play_windows(cameras=cameras), batch_size=2)
    trainer = Trainer(
        max_steps=1, logger=False, enable_checkpointing=False, enable_progress_bar=False,
        enable_model_summary=False, accelerator="cpu", num_sanity_val_steps=0, limit_val_batches=0,
    )
    trainer.fit(module, train_dataloaders=loader)
    path = Path(directory) / "tiny_sna.ckpt"
    trainer.save_checkpoint(path)
    return path


def tiny_registration_checkpoint(directory: Path, cameras=("front",)) -> Path:
    """Train a 4-channel registration network for one step on real play windows; save its checkpoint.

    It has the shipped config's correlation head and matching term (the flow head is covered in test_mpc).
    """
    from lightning.pytorch import Trainer

    from vf_lightning.models.registration import RegistrationNetwork, UnFlowLoss
    from vf_lightning.models.registration_module import RegistrationModule

    torch.manual_seed(0)
    network = RegistrationNetwork(down_channels=(4, 4, 4), up_channels=(4, 4, 4), head="correlation", max_displacement=6, feature_channels=4)
    loss = UnFlowLoss(match_weight=1.0)
    module = RegistrationModule(network=network, loss=loss, h_max=2)
    loader = DataLoader(real_play_windows(cameras=cameras), batch_size=2)
    trainer = Trainer(
        max_steps=1, logger=False, enable_checkpointing=False, enable_progress_bar=False,
        enable_model_summary=False, accelerator="cpu", num_sanity_val_steps=0, limit_val_batches=0,
    )
    trainer.fit(module, train_dataloaders=loader)
    path = Path(directory) / "tiny_registration.ckpt"
    trainer.save_checkpoint(path)
    return path


def write_config(path: Path, output_dir: Path, rows: list[dict], checkpoint: Path | None = None, num_tasks: int = 4, max_steps: int = 2) -> Path:
    cfg = {
        "suite": {"name": "push", "families": [{"name": "push", "num_tasks": num_tasks}], "seed": 1000, "max_steps": max_steps},
        "env": {"cameras": ["front"]},
        "planner": {
            "horizon": 3,
            "optimizer": {"name": "cem", "num_samples": 4, "num_elites": 2, "num_iterations": 1, "initial_std": 0.03},
            "sampler": {"name": "gaussian", "std": [0.05, 0.05], "low": -0.05, "high": 0.05},
        },
        "rows": rows,
        "output_dir": str(output_dir),
        "num_gifs": 1,
        "num_threads": 1,
    }
    if checkpoint is not None:
        cfg["predictor"] = {"checkpoint": str(checkpoint)}
    path.write_text(yaml.safe_dump(cfg))
    return path


def tiny_caml_checkpoint(directory: Path, size: tuple[int, int] = (48, 64)) -> Path:
    """Meta-train a 4-channel CAML classifier for one step on random task batches; save its checkpoint."""
    from lightning.pytorch import Trainer

    from vf_lightning.models.caml_module import CAMLModule

    torch.manual_seed(0)
    module = CAMLModule(conv_channels=(4, 4, 4), fc_widths=(8,), test_inner_steps=1, learn_inner_lr=True)
    batch = {
        "support": torch.rand(2, 2, 3, *size),
        "query": torch.rand(2, 2, 3, *size),
        "query_labels": torch.tensor([[1.0, 0.0], [0.0, 1.0]]),
    }
    trainer = Trainer(
        max_steps=1, logger=False, enable_checkpointing=False, enable_progress_bar=False,
        enable_model_summary=False, accelerator="cpu", num_sanity_val_steps=0, limit_val_batches=0,
    )
    trainer.fit(module, train_dataloaders=DataLoader([batch], batch_size=None))
    path = Path(directory) / "tiny_caml.ckpt"
    trainer.save_checkpoint(path)
    return path
