"""DSAE latent-distance baseline of the relative-arrangement comparison."""

from __future__ import annotations

import pytest
import torch

from vf_lightning.base import Goal, Rollout
from vf_lightning.models.dsae import DeepSpatialAutoencoder, DSAEModule
from vf_lightning.planning.latent_cost import LatentDistanceCost


def _dots(n: int, size: int = 16, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    x = torch.full((n, 3, size, size), 0.2)
    for i in range(n):
        r, c = torch.randint(1, size - 1, (2,), generator=g)
        x[i, :, r - 1 : r + 2, c - 1 : c + 2] = 1.0
    return x


def test_shapes_and_reconstruction_training_reduces_loss():
    torch.manual_seed(0)
    module = DSAEModule(conv_channels=(8, 8, 4), kernel_sizes=(5, 3, 3), reconstruction_size=(8, 8), learning_rate=1e-2)
    images = _dots(16)
    points, recon = module.dsae(images)
    assert points.shape == (16, 8) and recon.shape == (16, 64)
    assert module.dsae.target(images).shape == (16, 64)
    opt = module.configure_optimizers()
    first = module._loss(images).item()
    for _ in range(30):
        loss = module._loss(images)
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert loss.item() < 0.5 * first
    batch = {"support": images[:8].view(2, 4, 3, 16, 16), "query": images[8:].view(2, 4, 3, 16, 16)}
    assert DSAEModule.images_of(batch).shape == (16, 3, 16, 16)


def test_latent_cost_is_zero_at_a_goal_example_and_ranks_it_first():
    torch.manual_seed(0)
    dsae = DeepSpatialAutoencoder(conv_channels=(8, 8, 4), kernel_sizes=(5, 3, 3), reconstruction_size=(8, 8))
    goal_examples = _dots(3, seed=1)
    other = _dots(1, seed=2)
    images = torch.rand(2, 2, 1, 3, 16, 16)
    images[0, -1, 0] = goal_examples[1]
    images[1, -1, 0] = other[0]
    cost = LatentDistanceCost(model=dsae, support_images=goal_examples)
    c = cost(Rollout(actions=torch.zeros(2, 2, 2), images=images), Goal())
    assert c[0].item() == pytest.approx(0.0, abs=1e-5) and c[1] > c[0]
    c_goal = LatentDistanceCost(model=dsae, reduction="mean")(
        Rollout(actions=torch.zeros(2, 2, 2), images=images), Goal(goal_examples=goal_examples[:, None])
    )
    assert c_goal.shape == (2,)
    with torch.no_grad():
        z = dsae.feature_points(images[:, -1, 0])
        z_goal = dsae.feature_points(goal_examples)
    torch.testing.assert_close(c_goal, torch.cdist(z, z_goal).mean(1))
    torch.testing.assert_close(c, torch.cdist(z, z_goal).min(1).values)
    assert c_goal[0] > c[0] + 1e-3  # mean over the examples, not the nearest one


def test_latent_cost_bad_input_is_named():
    dsae = DeepSpatialAutoencoder(conv_channels=(4, 4, 2), kernel_sizes=(3, 3, 3))
    with pytest.raises(ValueError, match="reduction must be 'min' or 'mean', got 'max'"):
        LatentDistanceCost(model=dsae, reduction="max")
    with pytest.raises(ValueError, match="goal_examples"):
        LatentDistanceCost(model=dsae)(Rollout(actions=torch.zeros(1, 1, 2), images=torch.rand(1, 1, 1, 3, 8, 8)), Goal())
    with pytest.raises(ValueError, match="kernel_sizes"):
        DeepSpatialAutoencoder(conv_channels=(4, 4), kernel_sizes=(3, 3, 3))


def test_latent_cost_checks_the_goal_examples_shape_and_view():
    dsae = DeepSpatialAutoencoder(conv_channels=(4, 4, 2), kernel_sizes=(3, 3, 3))
    rollout = Rollout(actions=torch.zeros(1, 1, 2), images=torch.rand(1, 1, 2, 3, 8, 8))
    with pytest.raises(ValueError, match=r"goal.goal_examples must be \[K, V, C, Hh, Ww\], got shape \(2, 3, 8, 8\)"):
        LatentDistanceCost(model=dsae)(rollout, Goal(goal_examples=torch.rand(2, 3, 8, 8)))
    with pytest.raises(ValueError, match=r"view=1 is out of range for goal.goal_examples with V=1"):
        LatentDistanceCost(model=dsae, view=1)(rollout, Goal(goal_examples=torch.rand(2, 1, 3, 8, 8)))
    # view 1 of the candidates and of the examples, not view 0
    torch.manual_seed(0)
    rollout = Rollout(actions=torch.zeros(2, 1, 2), images=torch.rand(2, 1, 2, 3, 8, 8))
    examples = torch.rand(3, 2, 3, 8, 8)
    one = LatentDistanceCost(model=dsae, view=1)(rollout, Goal(goal_examples=examples))
    zero = LatentDistanceCost(model=dsae, view=0)(rollout, Goal(goal_examples=examples))
    with torch.no_grad():
        expected = torch.cdist(dsae.feature_points(rollout.images[:, -1, 1]), dsae.feature_points(examples[:, 1])).min(1).values
    torch.testing.assert_close(one, expected)
    assert not torch.allclose(one, zero)


def test_dsae_module_checkpoint_round_trip(tmp_path):
    """A trained DSAEModule's checkpoint rebuilds the same autoencoder (the latent cost loads it so)."""
    import lightning as L
    from torch.utils.data import DataLoader

    torch.manual_seed(0)
    kwargs = dict(conv_channels=(8, 8, 4), kernel_sizes=(5, 3, 3), reconstruction_size=(8, 8), temperature=0.2)
    module = DSAEModule(**kwargs, learning_rate=1e-2)
    trainer = L.Trainer(max_steps=2, logger=False, enable_checkpointing=False, enable_progress_bar=False,
                        enable_model_summary=False, accelerator="cpu", default_root_dir=tmp_path)
    trainer.fit(module, DataLoader(list(_dots(8)), batch_size=4))
    path = tmp_path / "dsae.ckpt"
    trainer.save_checkpoint(path)
    loaded = DSAEModule.load_from_checkpoint(path, map_location="cpu", weights_only=True)
    assert loaded.dsae.reconstruction_size == (8, 8) and loaded.learning_rate == 1e-2
    for key, value in module.state_dict().items():
        assert torch.equal(loaded.state_dict()[key], value), key
    # the latent cost built from the checkpoint file scores as the trained autoencoder does
    images = torch.rand(3, 1, 1, 3, 16, 16, generator=torch.Generator().manual_seed(3))
    support = _dots(4, seed=5)
    rollout = Rollout(actions=torch.zeros(3, 1, 2), images=images)
    from_file = LatentDistanceCost(checkpoint=str(path), support_images=support)(rollout, Goal())
    torch.testing.assert_close(from_file, LatentDistanceCost(model=module.dsae, support_images=support)(rollout, Goal()))
    assert from_file.shape == (3,) and (from_file > 0).all()
    with pytest.raises(FileNotFoundError, match="DSAE checkpoint '.*missing.ckpt' does not exist"):
        LatentDistanceCost(checkpoint=str(tmp_path / "missing.ckpt"))
    images = _dots(3, seed=5)
    with torch.no_grad():
        for a, b in zip(module.dsae.eval()(images), loaded.dsae.eval()(images)):
            assert torch.equal(a, b)
