"""`python -m vf_lightning fit --config configs/registration.yaml` end to end, tiny budget."""

import os
import subprocess
import sys
from pathlib import Path

import torch

from vf_lightning.models.registration_module import RegistrationModule, load_registration_network

ROOT = Path(__file__).resolve().parents[1]


def test_fit_registration_config_collects_data_and_trains(tmp_path):
    """The shipped config runs: the play data is collected on first use, then 3 training steps."""
    data_dir = tmp_path / "push"
    run_dir = tmp_path / "run"
    cmd = [
        sys.executable, "-m", "vf_lightning", "fit",
        "--config", str(ROOT / "configs" / "registration.yaml"),
        "--model.init_args.network.init_args.down_channels", "[4, 8, 8]",
        "--model.init_args.network.init_args.up_channels", "[8, 4, 4]",
        "--model.init_args.h_max", "3",
        "--data.init_args.data_dir", str(data_dir),
        "--data.init_args.horizon", "3",
        "--data.init_args.batch_size", "2",
        "--data.init_args.val_fraction", "0.25",
        "--data.init_args.collection.num_trajectories", "4",
        "--data.init_args.collection.trajectory_length", "6",
        "--data.init_args.collection.trajectories_per_shard", "2",
        "--data.init_args.collection.env.image_height", "32",
        "--data.init_args.collection.env.image_width", "32",
        "--trainer.max_steps", "3",
        "--trainer.val_check_interval", "3",
        "--trainer.limit_val_batches", "1",
        "--trainer.enable_progress_bar", "false",
        "--trainer.default_root_dir", str(run_dir),
        "--trainer.logger.init_args.save_dir", str(run_dir),
        "--trainer.callbacks.init_args.every_n_train_steps", "3",
    ]  # fmt: skip
    env = dict(os.environ, OMP_NUM_THREADS="1", WANDB_MODE="disabled")
    proc = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert (data_dir / "manifest.json").exists()
    last = list(run_dir.rglob("last.ckpt"))
    assert last, f"no last.ckpt under {run_dir}: {sorted(p.name for p in run_dir.rglob('*'))}"
    network = load_registration_network(last[0])
    assert network.config["down_channels"] == [4, 8, 8]
    module = RegistrationModule.load_from_checkpoint(last[0], map_location="cpu", weights_only=True)
    assert module.network.config == network.config and module.loss.config["match_pixels"] == 128
    flow = network.register(torch.rand(1, 3, 32, 32), torch.rand(1, 3, 32, 32))
    assert flow.shape == (1, 2, 32, 32) and torch.isfinite(flow).all()
    # it trained: the configured 3 optimizer steps, and weights moved off their initial values
    blob = torch.load(last[0], map_location="cpu", weights_only=False)
    assert blob["global_step"] == 3
    adam = blob["optimizer_states"][0]["state"]
    assert adam and all(int(state["step"]) == 3 for state in adam.values())
    # the run's initial weights: seed_everything 0 (the config's), then the network is built
    from lightning.pytorch import seed_everything

    from vf_lightning.models.registration import RegistrationNetwork

    seed_everything(0, verbose=False)
    fresh = RegistrationNetwork(**network.config).state_dict()
    trained = network.state_dict()
    moved = {k: float((trained[k].float() - v.float()).abs().max()) for k, v in fresh.items() if v.is_floating_point()}
    assert moved and all(d > 0 for d in moved.values()), moved  # every parameter changed ...
    # ... by about what 3 Adam steps of lr 1e-3 move them (another initialisation differs by ~0.1)
    assert max(moved.values()) < 3 * 2e-3, moved
    events = list(run_dir.rglob("events.out.tfevents.*"))
    assert events, "no TensorBoard events written"


def test_turned_registration_config_layers_on_the_default():
    """configs/registration_turned.yaml on top of configs/registration.yaml: the same network and
    loss, half of the pairs turned by up to 30 degrees, its own run folder (the default's
    runs/registration, which the benchmarks read, is not overwritten)."""
    import yaml

    def resolved(*configs):
        from config_worker import run_cli

        argv = ["fit", *[a for c in configs for a in ("--config", str(ROOT / "configs" / c))], "--print_config"]
        proc = run_cli(argv, env=dict(os.environ, WANDB_MODE="disabled"), cwd=ROOT)
        assert proc.returncode == 0, proc.stderr[-4000:]
        return yaml.safe_load(proc.stdout)

    plain, turned = resolved("registration.yaml"), resolved("registration.yaml", "registration_turned.yaml")
    assert (plain["model"]["init_args"]["rotation_deg"], plain["model"]["init_args"]["rotation_probability"]) == (0.0, 0.0)
    assert (turned["model"]["init_args"]["rotation_deg"], turned["model"]["init_args"]["rotation_probability"]) == (30.0, 0.5)
    assert turned["trainer"]["default_root_dir"] == turned["trainer"]["logger"]["init_args"]["save_dir"] == "runs/registration_turned"
    assert plain["trainer"]["default_root_dir"] == "runs/registration"
    for key in ("network", "loss"):
        assert turned["model"]["init_args"][key] == plain["model"]["init_args"][key]
