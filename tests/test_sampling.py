"""Samplers: shapes, bounds, per-dimension std, action repeat, the grasp reflex rule, cloth."""

import math

import numpy as np
import pytest
import torch

from vf_lightning import registry
from vf_lightning.base import Sampler
from vf_lightning.sampling.cloth import ClothSampler
from vf_lightning.sampling.gaussian import DEFAULT_STD, GaussianSampler
from vf_lightning.sampling.grasp_reflex import GraspReflexSampler

STATE = np.array([0.0, 0.0, 0.12, 0.0, 0.04], dtype=np.float32)


@pytest.mark.parametrize("name, cls, dim", [("gaussian", GaussianSampler, 4), ("grasp_reflex", GraspReflexSampler, 5), ("cloth", ClothSampler, 5)])
def test_registered_and_shapes(name, cls, dim):
    sampler = registry.build("samplers", {"name": name})
    assert isinstance(sampler, cls) and isinstance(sampler, Sampler)
    assert sampler.action_dim == dim
    sampler.reset(0)
    action = sampler.act(STATE)
    assert action.shape == (dim,) and action.dtype == np.float32
    batch = sampler.sample(7, 5, torch.from_numpy(STATE), torch.Generator().manual_seed(0))
    assert batch.shape == (7, 5, dim) and batch.dtype == torch.float32


def test_gaussian_defaults_are_the_original_std():
    assert GaussianSampler().std.tolist() == pytest.approx([0.05, 0.05, 0.15, math.pi / 18])
    assert DEFAULT_STD[3] == pytest.approx(math.pi / 18)


def test_gaussian_std_repeat_and_bounds():
    sampler = GaussianSampler(std=[0.05, 0.2], action_repeat=3)
    x = sampler.sample(20000, 6, generator=torch.Generator().manual_seed(1))
    # each drawn action is held for 3 steps
    assert torch.equal(x[:, 0], x[:, 1]) and torch.equal(x[:, 0], x[:, 2])
    assert not torch.equal(x[:, 2], x[:, 3])
    assert x[:, 0].std(0).tolist() == pytest.approx([0.05, 0.2], rel=0.05)
    bounded = GaussianSampler(std=[1.0, 1.0], low=-0.1, high=[0.1, 0.3], action_repeat=1)
    y = bounded.sample(2000, 4, generator=torch.Generator().manual_seed(2))
    assert y.min() >= -0.1 and y[..., 0].max() <= 0.1 and y[..., 1].max() <= 0.3
    assert (y[..., 1] == 0.3).any()  # clipping, not rejection
    bounded.reset(3)
    acts = np.stack([bounded.act(STATE) for _ in range(500)])
    assert acts.min() >= -0.1 and acts[:, 1].max() <= 0.3


def test_collection_stream_is_seeded_and_repeats():
    a, b = GaussianSampler(action_repeat=2), GaussianSampler(action_repeat=2)
    a.reset(5)
    b.reset(5)
    run_a = np.stack([a.act(STATE) for _ in range(6)])
    run_b = np.stack([b.act(STATE) for _ in range(6)])
    np.testing.assert_array_equal(run_a, run_b)
    np.testing.assert_array_equal(run_a[0], run_a[1])
    assert not np.array_equal(run_a[1], run_a[2])
    b.reset(6)
    assert not np.array_equal(run_a[0], b.act(STATE))


def test_generator_makes_planning_samples_reproducible():
    s = GraspReflexSampler()
    state = torch.from_numpy(STATE)
    x1 = s.sample(10, 6, state, torch.Generator().manual_seed(3))
    x2 = s.sample(10, 6, state, torch.Generator().manual_seed(3))
    assert torch.equal(x1, x2)
    assert not torch.equal(x1, s.sample(10, 6, state, torch.Generator().manual_seed(4)))  # from the generator given


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"std": [0.1, -0.1]}, r"non-negative.*-0\.1"),
        ({"action_repeat": 0}, "action_repeat must be an integer >= 1, got 0"),
        ({"low": 1.0, "high": 0.0}, r"low.*\[1\.0"),
        ({"mean": [0.0, 0.0]}, "mean must be a number or a list of 4"),
    ],
)
def test_gaussian_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        GaussianSampler(**kwargs)


def test_unknown_sampler_names_the_value():
    with pytest.raises(KeyError, match="grasp_reflx.*Did you mean 'grasp_reflex'"):
        registry.build("samplers", {"name": "grasp_reflx"})


def test_reflex_rule_in_collection():
    # deterministic movement: straight down 0.05 per step, then straight up
    sampler = GraspReflexSampler(std=[0.0, 0.0, 0.0, 0.0], mean=[0.0, 0.0, -0.05, 0.0], action_repeat=1, z_threshold=0.03, release_probability=0.0)
    sampler.reset(0)
    grips = []
    z = 0.12
    for _ in range(3):
        a = sampler.act(np.array([0, 0, z, 0, 0.04]))
        grips.append(a[-1])
        z += a[2]
    # heights moved to: 0.07, 0.02 (< 0.03 -> close), -0.03
    assert grips == [-1.0, 1.0, 1.0]
    sampler.mean[2] = 0.05  # lift: stays closed (hold) with release_probability 0
    for _ in range(3):
        a = sampler.act(np.array([0, 0, z, 0, 0.0]))
        z += a[2]
        assert a[-1] == 1.0
    sampler.release_probability = 1.0  # above the threshold: released at once
    assert sampler.act(np.array([0, 0, z, 0, 0.0]))[-1] == -1.0
    sampler.reset(0)
    assert sampler.closed is False


def test_reflex_rule_on_cumulative_predicted_height():
    s = GraspReflexSampler(std=[0.0, 0.0, 0.0, 0.0], mean=[0.0, 0.0, -0.04, 0.0], action_repeat=1, z_threshold=0.03, release_probability=0.0)
    x = s.sample(3, 5, torch.tensor([0.0, 0.0, 0.12, 0.0, 0.04]))
    # cumulative heights 0.08, 0.04, 0.00, -0.04, -0.08: closes from step 3 on
    assert x[0, :, -1].tolist() == [-1.0, -1.0, 1.0, 1.0, 1.0]
    clamped = GraspReflexSampler(std=[0.0] * 4, mean=[0.0, 0.0, -0.04, 0.0], action_repeat=1, z_threshold=0.03, release_probability=0.0, z_limits=(0.1, 0.2))
    assert (clamped.sample(2, 5, torch.tensor([0.0, 0.0, 0.12, 0.0, 0.04]))[..., -1] == -1.0).all()
    starting_closed = GraspReflexSampler(std=[0.0] * 4, action_repeat=1, release_probability=0.0, closed_opening_below=0.01)
    assert (starting_closed.sample(2, 4, torch.tensor([0.0, 0.0, 0.12, 0.0, 0.005]))[..., -1] == 1.0).all()
    assert (starting_closed.sample(2, 4, torch.tensor([0.0, 0.0, 0.12, 0.0, 0.04]))[..., -1] == -1.0).all()


def test_reflex_release_probability_statistics():
    s = GraspReflexSampler(std=[0.0] * 4, action_repeat=1, release_probability=0.25, closed_opening_below=0.01)
    x = s.sample(4000, 2, torch.tensor([0.0, 0.0, 0.12, 0.0, 0.0]), torch.Generator().manual_seed(0))
    open_after_one = (x[:, 0, -1] == -1.0).float().mean().item()
    assert open_after_one == pytest.approx(0.25, abs=0.03)
    # once open above the threshold it stays open
    assert ((x[:, 0, -1] == -1.0) <= (x[:, 1, -1] == -1.0)).all()


def test_reflex_needs_state_and_validates():
    with pytest.raises(ValueError, match="needs the current robot state"):
        GraspReflexSampler().sample(2, 3)
    with pytest.raises(ValueError, match="release_probability must be in \\[0, 1\\], got 1.5"):
        GraspReflexSampler(release_probability=1.5)
    with pytest.raises(ValueError, match="got an array of shape \\(2,\\)"):
        GraspReflexSampler().act(np.zeros(2))


def test_cloth_reduces_lateral_motion_near_table():
    s = ClothSampler(std=[0.05, 0.05, 0.0, 0.0], action_repeat=1, z_threshold=0.03, near_table_height=0.06, lateral_scale=0.2)
    g = torch.Generator().manual_seed(0)
    high = s.sample(5000, 1, torch.tensor([0.0, 0.0, 0.15, 0.0, 0.04]), g)
    low = s.sample(5000, 1, torch.tensor([0.0, 0.0, 0.04, 0.0, 0.04]), g)
    assert high[:, 0, 0].std().item() == pytest.approx(0.05, rel=0.06)
    assert low[:, 0, 0].std().item() == pytest.approx(0.01, rel=0.06)
    s.reset(0)
    near = np.stack([s.act(np.array([0, 0, 0.04, 0, 0.04]))[:2] for _ in range(3000)])
    assert near.std(0) == pytest.approx([0.01, 0.01], rel=0.08)
    with pytest.raises(ValueError, match="near_table_height \\(0.01\\) must be >= z_threshold \\(0.03\\)"):
        ClothSampler(near_table_height=0.01, z_threshold=0.03)


def test_reflex_reopens_at_once_when_the_grasp_missed():
    lift = GraspReflexSampler(std=[0.0] * 4, mean=[0.0, 0.0, 0.05, 0.0], action_repeat=1, release_probability=0.0, empty_opening_below=0.0)
    lift.reset(0)
    lift.closed = True
    assert lift.act(np.array([0.0, 0.0, 0.05, 0.0, -0.02]))[-1] == -1.0  # fingers shut on nothing
    lift.closed = True
    assert lift.act(np.array([0.0, 0.0, 0.05, 0.0, 0.03]))[-1] == 1.0  # holding a 3 cm block
    down = GraspReflexSampler(std=[0.0] * 4, mean=[0.0, 0.0, -0.05, 0.0], action_repeat=1, release_probability=0.0, empty_opening_below=0.0)
    down.reset(0)
    down.closed = True
    assert down.act(np.array([0.0, 0.0, 0.05, 0.0, -0.02]))[-1] == 1.0  # below the threshold: closed


def test_apply_reflex_closes_below_the_threshold_for_every_candidate_and_lets_the_plan_release():
    """The reflex as the planner's gripper controller: the command closes wherever the
    cumulative commanded height is below z_threshold, whatever the candidate asked; above it
    a closed gripper holds or opens as the candidate says, an open one stays open."""
    s = GraspReflexSampler(z_threshold=0.03, z_limits=(0.005, 0.2), closed_opening_below=0.08)
    state = torch.tensor([0.0, 0.0, 0.10, 0.0, 0.09])  # 10 cm up, gripper open
    dz = torch.tensor([-0.05, -0.05, 0.0, 0.05, 0.05, 0.05])  # heights 0.05, 0.005 (clamped), 0.005, 0.055, 0.105, 0.155
    actions = torch.zeros(3, 6, 5)
    actions[..., 2] = dz
    actions[0, :, 4] = -1.0  # never asks to close
    actions[1, :, 4] = torch.tensor([1.0, -1.0, -1.0, 1.0, 1.0, -0.2])  # holds while lifting, then lets go
    actions[2, :, 4] = 1.0  # asks to close from the start, in the air
    out = s.apply_reflex(actions, state)
    assert torch.equal(out[..., :4], actions[..., :4])  # movements untouched
    np.testing.assert_array_equal(out[0, :, 4].numpy(), [-1, 1, 1, -1, -1, -1])  # caught at the bottom, opened above
    np.testing.assert_array_equal(out[1, :, 4].numpy(), [-1, 1, 1, 1, 1, -1])
    np.testing.assert_array_equal(out[2, :, 4].numpy(), [-1, 1, 1, 1, 1, 1])  # nothing closes in the air
    # a gripper already closed at the start (opening below closed_opening_below) holds above the threshold
    held = s.apply_reflex(torch.cat([torch.zeros(1, 2, 4), torch.ones(1, 2, 1)], dim=-1), torch.tensor([0.0, 0.0, 0.1, 0.0, 0.02]))
    np.testing.assert_array_equal(held[0, :, 4].numpy(), [1, 1])
    with pytest.raises(ValueError, match=r"actions must be \[M, H, A=5\]"):
        s.apply_reflex(actions[..., :4], state)
    with pytest.raises(ValueError, match=r"state must be \[S\] with the wrist height at index 2"):
        s.apply_reflex(actions, state[:2])


# ---------------------------------------------------------------------------------- object_push
def push_sampler(**kwargs):
    from vf_lightning.sampling.object_push import ObjectPushSampler

    return ObjectPushSampler(**kwargs)


SCENE = {"object_positions": np.array([[0.10, 0.0, 0.02], [0.0, -0.2, 0.02]]), "is_distractor": np.array([False, True])}


def test_object_push_is_registered_and_needs_the_scene():
    from vf_lightning.sampling.object_push import ObjectPushSampler

    sampler = registry.build("samplers", {"name": "object_push"})
    assert isinstance(sampler, ObjectPushSampler) and sampler.action_dim == 2
    sampler.reset(0)
    with pytest.raises(ValueError, match=r"observe\(ground_truth\)"):
        sampler.act(STATE)
    with pytest.raises(ValueError, match="object_positions.*got keys \\['gripper'\\]"):
        sampler.observe({"gripper": STATE})
    sampler.observe(SCENE)
    assert sampler.act(STATE).shape == (2,)
    # planning has no object positions: the first CEM iteration draws the wander Gaussian
    plans = sampler.sample(50, 6, generator=torch.Generator().manual_seed(0))
    gaussian = GaussianSampler(std=[0.05, 0.05], low=[-0.05, -0.05], high=[0.05, 0.05])
    assert torch.equal(plans, gaussian.sample(50, 6, generator=torch.Generator().manual_seed(0)))


def test_object_push_pokes_straight_through_the_object_then_reaims():
    sampler = push_sampler(push_probability=1.0, speed=[0.02, 0.02], max_angle=0.0, overshoot=[0.03, 0.03])
    sampler.reset(1)
    sampler.observe(SCENE)  # the distractor at (0, -0.2) is never a target
    gripper = np.array([0.0, 0.0, 0.02, 0.0, 0.0], dtype=np.float32)
    actions = []
    for _ in range(9):  # 0.10 m to the block + 0.03 past it at 0.02 m a step: 7 steps -> 3 decisions
        actions.append(sampler.act(gripper))
        assert sampler.pushing
        sampler.observe({"object_positions": SCENE["object_positions"] + 0.05, "is_distractor": SCENE["is_distractor"]})
    np.testing.assert_allclose(np.stack(actions), np.tile([0.02, 0.0], (9, 1)), atol=1e-7)
    # the next decision aims again, at where the block is now (moved by +5 cm in x and y)
    nxt = sampler.act(gripper)
    assert sampler.pushing and np.arctan2(nxt[1], nxt[0]) == pytest.approx(np.arctan2(0.05, 0.15), abs=1e-6)


def test_object_push_angle_spread_bounds_and_mixture():
    sampler = push_sampler(push_probability=1.0, max_angle=0.5, low=[-0.04, -0.04], high=[0.04, 0.04])
    offsets, acts = [], []
    for seed in range(200):
        sampler.reset(seed)
        sampler.observe({"object_positions": np.array([[0.0, 0.15, 0.02]])})
        a = sampler.act(STATE)
        acts.append(a)
        offsets.append(np.arctan2(a[1], a[0]) - np.pi / 2)
    offsets, acts = np.array(offsets), np.stack(acts)
    assert acts.min() >= -0.04 and acts.max() <= 0.04
    assert np.abs(offsets).max() <= 0.5 + 1e-6 and np.abs(offsets).max() > 0.4 and offsets.std() > 0.2
    half = push_sampler(push_probability=0.5)
    pushing = []
    for seed in range(300):
        half.reset(seed)
        half.observe(SCENE)
        half.act(STATE)
        pushing.append(half.pushing)
    assert 0.4 < np.mean(pushing) < 0.6


def test_object_push_with_zero_probability_is_the_gaussian_sampler():
    kwargs = {"std": [0.05, 0.05], "action_repeat": 3, "low": [-0.05, -0.05], "high": [0.05, 0.05]}
    a, b = GaussianSampler(**kwargs), push_sampler(push_probability=0.0, **kwargs)
    a.reset(7)
    b.reset(7)
    b.observe(SCENE)
    np.testing.assert_array_equal(np.stack([a.act(STATE) for _ in range(12)]), np.stack([b.act(STATE) for _ in range(12)]))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"push_probability": 1.5}, "push_probability must be a number in \\[0, 1\\], got 1.5"),
        ({"speed": [0.05, 0.02]}, "speed must be \\[low, high\\].*got \\[0.05, 0.02\\]"),
        ({"speed": [0.0, 0.0]}, "speed must allow a positive speed"),
        ({"overshoot": [-0.01, 0.02]}, "overshoot must be \\[low, high\\] with 0.0 <= low"),
        ({"overshoot": 0.02}, "overshoot must be two numbers"),
        ({"max_angle": 4.0}, "max_angle must be in \\[0, pi\\] radians, got 4.0"),
        ({"xy_indices": [0, 0]}, "xy_indices must be two different action dimensions in 0..1, got \\[0, 0\\]"),
        ({"state_xy_indices": [0]}, "state_xy_indices must be two different state entries"),
    ],
)
def test_object_push_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        push_sampler(**kwargs)


@pytest.mark.render
def test_object_push_moves_the_blocks_more_than_gaussian_play_in_the_real_tabletop():
    """Collection calls observe before every act: in the MuJoCo scene the pokes reach the blocks."""
    from vf_lightning.data.collect import collect_trajectory, make_env
    from vf_lightning.envs.config import TabletopConfig

    env = make_env(TabletopConfig(num_objects=2, image_height=24, image_width=32, action_space="xy"))
    bounds = {"std": [0.05, 0.05], "action_repeat": 3, "low": [-0.05, -0.05], "high": [0.05, 0.05]}
    moved = {}
    for name, sampler in {"gaussian": GaussianSampler(**bounds), "object_push": push_sampler(push_probability=1.0, **bounds)}.items():
        shares = []
        for index in range(4):
            trajectory = collect_trajectory(env, sampler, 16, index, seed=0)
            xy = trajectory.ground_truth["object_positions"][:, :, :2]
            shares.append((np.linalg.norm(np.diff(xy, axis=0), axis=-1) > 0.002).mean())
        moved[name] = float(np.mean(shares))
    assert moved["object_push"] > 2 * moved["gaussian"] and moved["object_push"] > 0.1, moved
