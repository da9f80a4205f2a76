"""Online adaptation: the planning model fine-tunes itself on the episode, in the real tabletop."""

from __future__ import annotations

import pytest
import torch
from test_mpc import RecordingCEM, observe, one_thread, push_setup, tiny_sna  # noqa: F401  (one_thread: autouse, 1 thread)

from vf_lightning.planning.adaptation import (
    AdaptivePredictor,
    EpisodeHistory,
    build_adaptive,
    stack_history,
)
from vf_lightning.planning.costs import PixelDistanceCost
from vf_lightning.planning.mpc import VisualMPC, estimate_points
from vf_lightning.planning.predictor import EnsemblePredictor, PlanningContext, VideoPredictor
from vf_lightning.planning.trackers import GroundTruthTracker, TrackEstimate


def weights(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


def push_episode(steps: int = 5):
    """A real push (the gripper behind the block, moving +x) with the simulator's pixel tracked."""
    env, ts, designated, goal_pixels, _ = push_setup(cameras=("front",))
    tracker = GroundTruthTracker([0])
    obs = observe(env, ts)
    frames, states, pixels, actions = [obs.images], [obs.state], [tracker.reset(obs, designated, goal_pixels).pixels], []
    for _ in range(steps):
        a = torch.tensor([0.03, 0.0])
        obs = observe(env, env.step(a.numpy()))
        actions.append(a)
        frames.append(obs.images)
        states.append(obs.state)
        pixels.append(tracker.update(obs, None, None).pixels)
    env.close()
    return frames, actions, states, pixels


def test_the_controller_adapts_before_each_replan_and_the_next_task_starts_from_the_trained_weights():
    env, ts, designated, goal_pixels, _ = push_setup(cameras=("front",))
    base = VideoPredictor(tiny_sna())
    trained = weights(base.network)
    predictor = AdaptivePredictor(base, steps=2, lr=1e-2, track_weight=0.01)
    mpc = VisualMPC(predictor, PixelDistanceCost(), RecordingCEM(num_samples=4, num_iterations=1, num_elites=2, action_repeat=1, initial_std=0.02),
                    GroundTruthTracker([0]), action_dim=2, horizon=3, replan_every=2)
    obs = observe(env, ts)
    mpc.reset(obs, designated, goal_pixels, designated_objects=[0], seed=0)
    infos = []
    for _ in range(5):
        action, info = mpc.act(obs)
        infos.append(info)
        obs = observe(env, env.step(action))
    env.close()
    assert [i.replanned for i in infos] == [True, False, True, False, True]
    # no history at the first replan (one frame); at steps 2 and 4 three and five frames
    assert infos[0].adaptation == {} and infos[1].adaptation == {}
    for info in (infos[2], infos[4]):
        a = info.adaptation
        assert set(a) >= {"loss", "recon", "track_px", "loss_last", "recon_last", "track_px_last", "seconds"}
        assert a["seconds"] > 0 and info.planning_seconds >= a["seconds"]
        assert a["cpu_seconds"] > 0 and info.planning_cpu_seconds >= a["cpu_seconds"]
        assert a["loss_last"] < a["loss"]  # two steps at lr 1e-2 on one short sequence
    # the planner's network is the adapted one (the weights moved) ...
    assert any(not torch.equal(trained[k], v) for k, v in base.network.state_dict().items())
    # ... and a new episode restores the trained weights exactly
    env, ts, designated, goal_pixels, _ = push_setup(cameras=("front",))
    mpc.reset(observe(env, ts), designated, goal_pixels, designated_objects=[0], seed=1)
    env.close()
    assert all(torch.equal(trained[k], v) for k, v in base.network.state_dict().items())
    assert predictor.last == {}


def test_adapting_on_a_real_push_makes_the_network_predict_that_push_better():
    """Ten steps on a real five-step push: the advected pixel follows the block more closely
    in a fresh open-loop rollout of the same actions, and with 0 steps nothing changes."""
    frames, actions, states, pixels = push_episode()
    history = stack_history(frames, actions, states, pixels, None)
    assert len(history) == 6 and history.pixels.shape == (6, 1, 1, 2)
    base = VideoPredictor(tiny_sna())

    def track_error(predictor) -> float:
        ctx = PlanningContext.from_history(frames[:2], states[:2], actions[:1], 2, 2)
        from vf_lightning.planning.pixels import distribution_mean, points_to_distributions

        out = predictor.rollout(ctx, torch.stack(actions[1:]).unsqueeze(0), points_to_distributions(pixels[1], 48, 64))
        return float((distribution_mean(out.pixel_distributions[0]) - torch.stack(pixels[2:])).norm(dim=-1).mean())

    before = track_error(base)
    assert before > 0.5  # the block really moved and the untrained network does not know it
    idle = AdaptivePredictor(base, steps=0)
    assert idle.adapt(history) == {} and track_error(idle) == before
    adaptive = AdaptivePredictor(base, steps=10, lr=3e-3, recon_weight=0.0, track_weight=1.0)
    result = adaptive.adapt(history)
    assert result["track_px_last"] < result["track_px"]
    assert track_error(adaptive) < before
    adaptive.reset_episode()
    assert track_error(adaptive) == pytest.approx(before, abs=1e-6)


def test_estimate_points_averages_the_sources_by_their_weights():
    est = TrackEstimate(pixels=torch.tensor([[[10.0, 10.0], [20.0, 30.0]]]), weights=torch.tensor([[3.0, 1.0]]))
    assert torch.allclose(estimate_points(est, 1), torch.tensor([[[12.5, 15.0]]]))
    assert torch.allclose(estimate_points(TrackEstimate(pixels=est.pixels), 1), torch.tensor([[[15.0, 20.0]]]))
    assert torch.equal(estimate_points(TrackEstimate(pixels=est.pixels), 2), est.pixels)
    with pytest.raises(ValueError, match=r"\(1, 2, 2\) do not hold R \* 3 pixels"):
        estimate_points(est, 3)


def test_bad_adaptation_settings_are_refused_by_name():
    base = VideoPredictor(tiny_sna())
    with pytest.raises(ValueError, match="steps must be a whole number >= 0; got -1"):
        AdaptivePredictor(base, steps=-1)
    with pytest.raises(ValueError, match="window must be a whole number >= context_frames \\+ 1 = 3; got 2"):
        AdaptivePredictor(base, window=2)
    with pytest.raises(ValueError, match="lr must be > 0; got 0"):
        AdaptivePredictor(base, lr=0)
    with pytest.raises(ValueError, match="not both 0"):
        AdaptivePredictor(base, recon_weight=0.0, track_weight=0.0)
    with pytest.raises(ValueError, match="precision must be '32', 'bf16' or None"):
        AdaptivePredictor(base, precision="fp16")
    with pytest.raises(TypeError, match="adapts a VideoPredictor"):
        AdaptivePredictor(EnsemblePredictor([base, VideoPredictor(tiny_sna())]))
    with pytest.raises(ValueError, match=r"predictor.adaptation: unknown option\(s\) \['step'\]"):
        build_adaptive(base, {"step": 3})
    with pytest.raises(ValueError, match="cannot adapt"):
        build_adaptive(EnsemblePredictor([base, VideoPredictor(tiny_sna())]), {"steps": 1})
    assert build_adaptive(base, None) is base
    with pytest.raises(ValueError, match=r"actions must be \[T - 1, A\] = \[2, A\] for 3 frames; got \(3, 2\)"):
        EpisodeHistory(torch.rand(3, 1, 3, 48, 64), torch.zeros(3, 2))
