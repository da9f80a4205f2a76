"""Spatial action maps: the commanded gripper path, its projection, the maps, and the SNA network
and training module that use them."""

import numpy as np
import pytest
import torch

from vf_lightning.envs.projection import project
from vf_lightning.models.action_maps import (
    commanded_pixels,
    commanded_positions,
    project_points,
    render_maps,
)
from vf_lightning.models.sna import SNAPredictor
from vf_lightning.models.video_prediction import VideoPredictionModule, load_network_weights

# A camera 1 m above the table looking straight down: at z = 0, row = 40 y + 8, col = 40 x + 8.
DOWN = torch.tensor([[40.0, 0.0, 8.0, 8.0], [0.0, 40.0, 8.0, 8.0], [0.0, 0.0, 1.0, 1.0]])


def _cams(b: int, v: int = 2) -> torch.Tensor:
    side = DOWN.clone()
    side[0, 3] = 12.0  # a second view, shifted by 4 px in col at unit depth
    return torch.stack([DOWN, side][:v]).expand(b, v, 3, 4).clone()


def test_commanded_positions_by_hand():
    states = torch.tensor([[[0.0, 0.0, 0.01, 0, 0], [0.1, 0.2, 0.01, 0, 0], [9.0, 9.0, 9.0, 0, 0]]])  # frame 2 unread
    actions = torch.tensor([[[0.01, 0.02], [0.03, -0.01], [0.02, 0.02], [-0.05, 0.0]]])
    before, after = commanded_positions(states, actions, anchor=1)
    # t = 0 < anchor: the state of frame 0, plus its action
    torch.testing.assert_close(before[0, 0], torch.tensor([0.0, 0.0, 0.01]))
    torch.testing.assert_close(after[0, 0], torch.tensor([0.01, 0.02, 0.01]))
    # from the anchor on: its state plus the running sum of the actions, z held
    expected_after = torch.tensor([[0.13, 0.19, 0.01], [0.15, 0.21, 0.01], [0.10, 0.21, 0.01]])
    torch.testing.assert_close(after[0, 1:], expected_after)
    torch.testing.assert_close(before[0, 1], torch.tensor([0.1, 0.2, 0.01]))
    torch.testing.assert_close(before[0, 2:], expected_after[:-1])


def test_commanded_positions_clip_to_the_workspace_after_every_action():
    states = torch.tensor([[[0.0, 0.0, 0.01], [0.2, 0.0, 0.01]]])
    actions = torch.tensor([[[0.0, 0.0], [0.04, 0.01], [0.04, 0.01], [-0.04, 0.0]]])
    _, after = commanded_positions(states, actions, 1, low=(-0.25, -0.25), high=(0.25, 0.25))
    # 0.24, then clipped at 0.25 (not 0.28), then back by 4 cm from the clipped target
    torch.testing.assert_close(after[0, 1:, 0], torch.tensor([0.24, 0.25, 0.21]))
    torch.testing.assert_close(after[0, 1:, 1], torch.tensor([0.01, 0.02, 0.02]))
    _, free = commanded_positions(states, actions, 1)
    torch.testing.assert_close(free[0, -1, 0], torch.tensor(0.24))
    with pytest.raises(ValueError, match="give both workspace bounds or neither"):
        commanded_positions(states, actions, 1, low=(-0.25, -0.25))
    with pytest.raises(ValueError, match="action_map_workspace must be"):
        SNAPredictor(action_dim=2, action_map_sigma=1.0, action_map_workspace=[[0.1, 0.1], [0.0, 0.2]])


def test_commanded_positions_follow_dz_with_z_limits_and_hold_z_without():
    """xyz actions (dz third): with z_limits the commanded height integrates dz and is clipped
    after every action like x and y; without, it stays at the anchor's (the push behaviour)."""
    states = torch.tensor([[[0.0, 0.0, 0.10, 0, 0], [0.0, 0.0, 0.05, 0, 0]]])
    actions = torch.tensor([[[0.0, 0.0, 0.5, 0, 0], [0.01, 0.0, -0.02, 0.3, 1.0], [0.0, 0.0, -0.04, 0, 1.0], [0.0, 0.0, 0.03, 0, -1.0]]])
    before, after = commanded_positions(states, actions, 1, low=(-0.25, -0.25), high=(0.25, 0.25), z_limits=(0.002, 0.2))
    # t = 0 < anchor: the stored state plus its action, dz included
    torch.testing.assert_close(after[0, 0], torch.tensor([0.0, 0.0, 0.60]))
    # 0.05 - 0.02 = 0.03, then clipped at 0.002 (not -0.01), then up 3 cm from the clip
    torch.testing.assert_close(after[0, 1:, 2], torch.tensor([0.03, 0.002, 0.032]))
    torch.testing.assert_close(before[0, 2:, 2], torch.tensor([0.03, 0.002]))
    torch.testing.assert_close(after[0, 1:, 0], torch.tensor([0.01, 0.01, 0.01]))  # yaw and grasp do not move it
    _, held = commanded_positions(states, actions, 1, low=(-0.25, -0.25), high=(0.25, 0.25))
    torch.testing.assert_close(held[0, 1:, 2], torch.full((3,), 0.05))
    _, unclipped_xy = commanded_positions(states, actions, 1, z_limits=(0.002, 0.2))  # z bounds alone
    torch.testing.assert_close(unclipped_xy[0, 1:, 2], torch.tensor([0.03, 0.002, 0.032]))
    with pytest.raises(ValueError, match=r"z_limits=\(0.002, 0.2\) needs actions \[B, N, A>=3\]"):
        commanded_positions(states, actions[..., :2], 1, z_limits=(0.002, 0.2))
    with pytest.raises(ValueError, match="z_limits must be"):
        commanded_positions(states, actions, 1, z_limits=(0.2, 0.1))
    with pytest.raises(ValueError, match=r"action_map_z_limits must be \[z_low, z_high\]"):
        SNAPredictor(action_dim=5, action_map_sigma=1.0, action_map_z_limits=[0.2, 0.0])
    with pytest.raises(ValueError, match="action_map_z_limits needs actions with dz third"):
        SNAPredictor(action_dim=2, action_map_sigma=1.0, action_map_z_limits=[0.0, 0.2])


def test_the_network_draws_the_commanded_height_with_action_map_z_limits():
    """With z limits a pure-dz action moves the maps of a camera that sees height; without,
    the network draws the gripper where it started."""
    side = torch.tensor([[40.0, 0.0, 0.0, 8.0], [0.0, 0.0, -40.0, 40.0], [0.0, 1.0, 0.0, 1.0]])  # row = 40 - 40 z
    cams = torch.stack([DOWN, side])[None]
    states = torch.tensor([[[0.0, 0.0, 0.05, 0, 0]] * 2])
    actions = torch.zeros(1, 3, 5)
    actions[..., 2] = 0.05  # straight up, 5 cm per action
    lifted = SNAPredictor(action_dim=5, action_map_sigma=1.0, action_map_z_limits=[0.002, 0.2])
    flat = SNAPredictor(action_dim=5, action_map_sigma=1.0)
    up = lifted._action_pixels(states, actions, cams, 2, 2)  # [B, N, V, 2 (before/after), 2]
    still = flat._action_pixels(states, actions, cams, 2, 2)
    # after the last action z = 0.05 + 0.10 = 0.15 (action 0 precedes the anchor frame)
    torch.testing.assert_close(up[0, -1, 1, 1], torch.tensor([40.0 - 40 * 0.15, 8.0]))
    torch.testing.assert_close(still[0, -1, 1, 1], torch.tensor([40.0 - 40 * 0.05, 8.0]))


def test_commanded_positions_rejects_bad_shapes():
    with pytest.raises(ValueError, match=r"states must be \[B, T, S>=3\]"):
        commanded_positions(torch.zeros(1, 2, 2), torch.zeros(1, 3, 2), 1)
    with pytest.raises(ValueError, match=r"actions must be \[B=1, N, A>=2\]"):
        commanded_positions(torch.zeros(1, 2, 5), torch.zeros(1, 3, 1), 1)
    with pytest.raises(ValueError, match="anchor must index a given state frame in \\[0, 2\\); got 2"):
        commanded_positions(torch.zeros(1, 2, 5), torch.zeros(1, 3, 2), 2)


def test_project_points_matches_the_numpy_projection():
    rng = np.random.default_rng(0)
    mats = rng.normal(size=(2, 3, 3, 4))
    mats[..., 2, 3] = 5.0  # points in front of every camera
    pts = rng.normal(scale=0.3, size=(2, 4, 3))
    got = project_points(torch.tensor(pts, dtype=torch.float32), torch.tensor(mats, dtype=torch.float32))
    for b in range(2):
        for v in range(3):
            expected, depth = project(pts[b], mats[b, v])
            assert (depth > 0).all()
            np.testing.assert_allclose(got[b, :, v].numpy(), expected, rtol=1e-4, atol=1e-4)
    behind = project_points(torch.tensor([[[0.0, 0.0, -2.0]]]), DOWN.expand(1, 1, 3, 4))
    assert behind.abs().min() > 1e5  # behind the camera: far outside the image, never mirrored in


def test_render_maps_peaks_at_the_pixel():
    maps = render_maps(torch.tensor([[[3.0, 5.0], [1e6, 1e6]]]), 8, 10, sigma=1.0)
    assert maps.shape == (1, 2, 8, 10)
    assert maps[0, 0, 3, 5] == 1.0 and maps[0, 0].argmax() == 3 * 10 + 5
    torch.testing.assert_close(maps[0, 0, 4, 5], torch.tensor(np.exp(-0.5), dtype=torch.float32))
    assert maps[0, 1].max() == 0.0  # off-image pixels draw nothing
    with pytest.raises(ValueError, match="sigma must be > 0 pixels; got 0"):
        render_maps(torch.zeros(1, 1, 2), 4, 4, 0.0)


def test_commanded_pixels_stack_before_and_after_per_view():
    states = torch.tensor([[[0.05, -0.05, 0.0, 0, 0], [0.1, 0.1, 0.0, 0, 0]]])
    actions = torch.tensor([[[0.0, 0.0], [0.05, 0.0]]])
    pix = commanded_pixels(states, actions, _cams(1), anchor=1)
    assert pix.shape == (1, 2, 2, 2, 2)
    torch.testing.assert_close(pix[0, 1, 0, 0], torch.tensor([12.0, 12.0]))  # row = 40 y + 8, col = 40 x + 8
    torch.testing.assert_close(pix[0, 1, 0, 1], torch.tensor([12.0, 14.0]))  # +5 cm in x = +2 px in col
    torch.testing.assert_close(pix[0, 1, 1, 1], torch.tensor([12.0, 18.0]))  # the shifted view


def _net(sigma: float, seed: int = 0) -> SNAPredictor:
    torch.manual_seed(seed)
    return SNAPredictor(action_dim=2, state_dim=5, ngf=4, encoder_multipliers=(1, 2), decoder_multipliers=(2, 1),
                        encoder_lstm=(True, True), decoder_lstm=(True, False), action_map_sigma=sigma).eval()


def _sequence(b: int = 2, t: int = 6, v: int = 2):
    g = torch.Generator().manual_seed(1)
    images = torch.rand(b, t, v, 3, 16, 16, generator=g)
    actions = (torch.rand(b, t - 1, 2, generator=g) - 0.5) * 0.1
    states = torch.rand(b, t, 5, generator=g) * 0.2 - 0.1
    return images, actions, states


def test_network_needs_states_and_cameras_and_uses_them():
    net = _net(1.5)
    images, actions, states = _sequence()
    with pytest.raises(ValueError, match=r"action_map_sigma=1.5 needs camera_matrices \[B=2, V=2, 3, 4\]; got None"):
        net(images, actions, states)
    with pytest.raises(ValueError, match=r"action_map_sigma=1.5 needs states \[B=2, T>=2, S>=3\]"):
        net(images, actions, None, camera_matrices=_cams(2))
    with pytest.raises(ValueError, match="action_map_sigma must be >= 0 pixels"):
        SNAPredictor(action_dim=2, action_map_sigma=-1.0)
    with torch.no_grad():
        base = net(images, actions, states, camera_matrices=_cams(2)).images
        moved = states.clone()
        moved[:, 1, :2] += 0.1  # the anchor state: the whole commanded path moves by 4 px
        other = net(images, actions, moved, camera_matrices=_cams(2)).images
        later = states.clone()
        later[:, 3:, :2] += 0.1  # states after the context are never read (open loop, as in planning)
        same = net(images, actions, later, camera_matrices=_cams(2)).images
    assert (base - other).abs().max() > 1e-4
    torch.testing.assert_close(base, same)


def test_rollout_draws_the_same_maps_as_forward():
    """Planning's rollout (shared context, M samples) predicts what training's open-loop forward
    predicts for the same sequences: the commanded path is anchored at the same frame."""
    net = _net(1.5)
    images, actions, states = _sequence(b=3)
    cams = _cams(3)
    shared = images[:1].expand(3, -1, -1, -1, -1, -1)
    shared_states = states[:1].expand(3, -1, -1)
    shared_actions = torch.cat((actions[:1, :1].expand(3, 1, 2), actions[:, 1:]), dim=1)
    with torch.no_grad():
        full = net(shared, shared_actions, shared_states, keep_internals=False, camera_matrices=cams)
        roll = net.rollout(images[:1, :2], states[:1, :2], shared_actions[:, 1:], context_actions=actions[:1, :1],
                           camera_matrices=cams[:1])
    torch.testing.assert_close(roll.images, full.images[:, 1:].clamp(0, 1), atol=1e-5, rtol=1e-5)


def test_load_network_weights_zero_initialises_the_new_map_channels(tmp_path):
    old = _net(0.0, seed=3)
    path = tmp_path / "old.pt"
    torch.save({"state_dict": {f"net.{k}": v for k, v in old.state_dict().items()}}, path)
    new = _net(1.5, seed=4)
    widened = load_network_weights(new, path)
    assert widened == ["encoder.0.conv.conv.weight"]
    w = new.encoder[0].conv.conv.weight
    assert w[:, 3:5].abs().max() == 0 and torch.equal(w[:, :3], old.encoder[0].conv.conv.weight[:, :3])
    images, actions, states = _sequence()
    with torch.no_grad():
        a = old(images, actions, states).images
        b = new(images, actions, states, camera_matrices=_cams(2)).images
    torch.testing.assert_close(a, b)  # the same function until training uses the maps
    other = SNAPredictor(action_dim=2, ngf=8, action_map_sigma=1.5)
    with pytest.raises(ValueError, match="does not fit this network|has shape"):
        load_network_weights(other, path)
    with pytest.raises(FileNotFoundError, match="init_checkpoint '.*missing.pt' is not a file"):
        load_network_weights(new, tmp_path / "missing.pt")


def test_module_needs_camera_matrices_in_the_batch():
    module = VideoPredictionModule(net=_net(1.5), schedule_sampling_k=0)
    images, actions, states = _sequence()
    batch = {"images": images, "actions": actions, "states": states}
    with pytest.raises(ValueError, match="set data.init_args.camera_matrices true"):
        module.training_step(batch, 0)
    batch["camera_matrices"] = _cams(2)
    loss = module.training_step(batch, 0)
    loss.backward()
    assert module.net.encoder[0].conv.conv.weight.grad[:, 3:5].abs().sum() > 0  # the maps reach the loss
