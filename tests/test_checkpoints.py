"""Released checkpoints (:mod:`vf_lightning.checkpoints`): smaller, and they plan exactly as the originals."""

from __future__ import annotations

import subprocess
import sys

import pytest
import torch
from evaluate_helpers import (
    real_play_windows,
    tiny_predictor_checkpoint,
    tiny_registration_checkpoint,
)

from vf_lightning.checkpoints import TRAINING_STATE, release_checkpoint, sha256
from vf_lightning.models.registration_module import load_registration_network
from vf_lightning.models.video_prediction import load_predictor


def test_released_predictor_drops_the_training_state_and_predicts_the_same(tmp_path):
    source = tiny_predictor_checkpoint(tmp_path)
    original = torch.load(source, map_location="cpu", weights_only=False)
    assert set(TRAINING_STATE) & set(original)  # what the release must drop is there
    released_path = tmp_path / "released" / "sna.ckpt"
    released = release_checkpoint(source, released_path)
    assert not set(TRAINING_STATE) & set(released)
    assert released["released_from"] == {"path": str(source), "sha256": sha256(source), "global_step": original["global_step"]}
    assert released_path.stat().st_size < source.stat().st_size
    window = real_play_windows(num=1, length=4)[0]
    images, actions, states = window["images"][None], window["actions"][None], window["states"][None]
    with torch.no_grad():
        a = load_predictor(source)(images, actions, states).images
        b = load_predictor(released_path)(images, actions, states).images
    assert torch.equal(a, b)


def test_release_keeps_the_training_scene_and_the_hyper_parameters(tmp_path):
    """A checkpoint of ``fit`` with the PlayDataModule records the data set's scene
    (``"PlayDataModule": {"data_env": ...}``, which ``evaluate`` checks the suite against) and
    the hyper-parameters that rebuild the network: both survive the release unchanged."""
    from lightning.pytorch import Trainer
    from test_data_store import write_dataset

    from vf_lightning.data.datamodule import PlayDataModule
    from vf_lightning.models.sna import SNAPredictor
    from vf_lightning.models.video_prediction import VideoPredictionModule

    spec = write_dataset(tmp_path / "data", num_trajectories=2, per_shard=2, length=5, views=1, size=32)
    dm = PlayDataModule(data_dir=str(tmp_path / "data"), context_frames=2, horizon=2, batch_size=1, num_workers=0, val_fraction=0.5)
    torch.manual_seed(0)
    module = VideoPredictionModule(net=SNAPredictor(action_dim=4, ngf=4, num_transformed_images=1, lstm_kernel_size=3), tv_weight=0.0)
    trainer = Trainer(
        max_steps=1, logger=False, enable_checkpointing=False, enable_progress_bar=False,
        enable_model_summary=False, accelerator="cpu", num_sanity_val_steps=0, limit_val_batches=0,
    )
    trainer.fit(module, datamodule=dm)
    source = tmp_path / "fit.ckpt"
    trainer.save_checkpoint(source)
    original = torch.load(source, map_location="cpu", weights_only=False)
    assert original["PlayDataModule"] == {"data_env": spec["env"]}  # what the release must keep is there
    assert original["hyper_parameters"]
    released = release_checkpoint(source, tmp_path / "released.ckpt")
    on_disk = torch.load(tmp_path / "released.ckpt", map_location="cpu", weights_only=False)
    for blob in (released, on_disk):
        assert blob["PlayDataModule"] == original["PlayDataModule"]
        assert blob["hyper_parameters"] == original["hyper_parameters"]
        assert blob["global_step"] == original["global_step"] == 1
    net = load_predictor(tmp_path / "released.ckpt")
    assert net.action_dim == 4 and all(torch.equal(v, on_disk["state_dict"][f"net.{k}"]) for k, v in net.state_dict().items())


def test_a_fine_tuned_predictor_loads_where_its_init_checkpoint_does_not_exist(tmp_path):
    """A fine-tune saves ``init_checkpoint`` (the run it started from) as a hyper-parameter; a
    released or copied checkpoint must load without that file."""
    source = tiny_predictor_checkpoint(tmp_path)
    blob = torch.load(source, map_location="cpu", weights_only=False)
    blob["hyper_parameters"]["init_checkpoint"] = str(tmp_path / "gone" / "last.ckpt")
    moved = tmp_path / "fine_tuned.ckpt"
    torch.save(blob, moved)
    net = load_predictor(moved)
    assert all(torch.equal(v, blob["state_dict"][f"net.{k}"]) for k, v in net.state_dict().items())


def test_released_registration_network_loads_and_bad_paths_are_named(tmp_path):
    source = tiny_registration_checkpoint(tmp_path)
    released = tmp_path / "registration.ckpt"
    release_checkpoint(source, released)
    a, b = load_registration_network(source), load_registration_network(released)
    assert all(torch.equal(v, b.state_dict()[k]) for k, v in a.state_dict().items())
    with pytest.raises(FileNotFoundError, match="checkpoint '.*missing.ckpt' does not exist"):
        release_checkpoint(tmp_path / "missing.ckpt", tmp_path / "out.ckpt")
    plain = tmp_path / "plain.pt"
    torch.save({"weights": torch.zeros(2)}, plain)
    with pytest.raises(ValueError, match="is not a Lightning checkpoint"):
        release_checkpoint(plain, tmp_path / "out.ckpt")
    before = released.read_bytes()
    with pytest.raises(ValueError, match="is the source checkpoint"):
        release_checkpoint(released, released)
    assert released.read_bytes() == before and not (tmp_path / "out.ckpt").exists()
    run = subprocess.run([sys.executable, "-m", "vf_lightning.checkpoints", str(source), str(tmp_path / "cli.ckpt")],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0 and f"sha256 {sha256(tmp_path / 'cli.ckpt')}" in run.stdout, run.stderr
    bad = subprocess.run([sys.executable, "-m", "vf_lightning.checkpoints", str(plain), str(tmp_path / "x.ckpt")],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "is not a Lightning checkpoint" in bad.stderr


def test_rebuild_script_names_an_unknown_stage_before_training_anything():
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "rebuild_push_stack.sh"
    run = subprocess.run(["bash", str(script), "collect", "registration_net"], capture_output=True, text=True, timeout=60)
    assert run.returncode == 2
    assert "unknown stage 'registration_net'; expected collect, dna, finetune, finetune2, finetune_more_data, finetune_push_data, finetune_open_loop, finetune_floor05 or registration" in run.stderr
