"""Closed-loop control: oracle pushing in the real tabletop, tiny SNA rollouts, trackers."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vf_lightning.envs import cameras as cams
from vf_lightning.envs.tabletop import make_env
from vf_lightning.models.registration import RegistrationNetwork
from vf_lightning.models.sna import SNAPredictor
from vf_lightning.planning.costs import PixelDistanceCost, RegistrationCost
from vf_lightning.planning.mpc import VisualMPC
from vf_lightning.planning.optimizers import CEM
from vf_lightning.planning.predictor import (
    Predictor,
    RegistrationModel,
    SimulatorPredictor,
    VideoPredictor,
)
from vf_lightning.planning.trackers import (
    GroundTruthTracker,
    Observation,
    OpenCVTracker,
    PredictorTracker,
    RegistrationTracker,
    build_tracker,
)


@pytest.fixture(autouse=True)
def one_thread():
    """2 shared cores: a second intra-op thread only adds contention (10x slower here)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def observe(env, ts) -> Observation:
    images = torch.as_tensor(ts.observation["images"]).permute(0, 3, 1, 2).float() / 255.0
    return Observation(images, torch.as_tensor(ts.observation["state"]), env.ground_truth())


def push_setup(seed: int = 3, cameras=("front",)):
    """One block, the gripper just behind it (-x), goal 8 cm further along +x."""
    env = make_env(seed=0, cameras=cameras)
    env.reset(seed=seed)
    gt = env.ground_truth()
    obj = gt.object_positions[0]
    env.physics.set_gripper(np.array([obj[0] - 0.07, obj[1], env.config.push_height]), 0.0, True)
    ts = env.step(np.zeros(2))
    gt = env.ground_truth()
    goal_world = gt.object_positions[0] + np.array([0.08, 0.0, 0.0])
    goal_pixels = np.stack([cams.project(goal_world[None], gt.camera_matrices[v])[0][0] for v in range(len(cameras))])
    designated = torch.tensor(gt.object_pixels[0][:, None], dtype=torch.float32)  # [V, P=1, 2]
    return env, ts, designated, torch.tensor(goal_pixels[:, None], dtype=torch.float32), goal_world


class RecordingCEM(CEM):
    """The real CEM, remembering the warm-start arguments it was called with."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.initial_means: list = []

    def optimize(self, objective, horizon, action_dim, initial_mean=None, initial_std=None, **kwargs):
        self.initial_means.append(None if initial_mean is None else (initial_mean.clone(), initial_std.clone()))
        return super().optimize(objective, horizon, action_dim, initial_mean, initial_std, **kwargs)


def recording_sampler(std: float, action_repeat: int = 1, bound: float | None = None):
    """The collection GaussianSampler, counting its planning proposals (``calls``: ``(M, H)`` each)."""
    from vf_lightning.sampling.gaussian import GaussianSampler

    class Recording(GaussianSampler):
        def __init__(self):
            super().__init__(std=[std, std], action_repeat=action_repeat, low=None if bound is None else -bound, high=bound)
            self.calls: list[tuple[int, int]] = []

        def sample(self, num_samples, horizon, state=None, generator=None):
            self.calls.append((num_samples, horizon))
            return super().sample(num_samples, horizon, state, generator)

    return Recording()


def test_oracle_closed_loop_pushes_the_block_toward_the_goal_with_warm_start():
    env, ts, designated, goal_pixels, goal_world = push_setup()
    sim = make_env(seed=0, cameras=("front",))
    sim.reset(seed=3)
    optimizer = RecordingCEM(num_samples=16, num_iterations=2, num_elites=4, action_repeat=2, initial_std=0.03, action_low=-0.05, action_high=0.05)
    sampler = recording_sampler(0.03, action_repeat=2, bound=0.05)
    mpc = VisualMPC(SimulatorPredictor(sim), PixelDistanceCost(), optimizer, GroundTruthTracker([0]), action_dim=2, horizon=4, sampler=sampler)
    obs = observe(env, ts)
    mpc.reset(obs, designated, goal_pixels, designated_objects=[0], seed=0)
    d0 = np.linalg.norm(env.ground_truth().object_positions[0, :2] - goal_world[:2])
    for _ in range(4):
        action, info = mpc.act(obs, env.get_sim_state())
        assert info.replanned and info.planning_seconds > 0 and action.shape == (2,)
        np.testing.assert_array_equal(action, info.plan[0].numpy())  # replanning every step: each plan's first action
        ts = env.step(action)
        obs = observe(env, ts)
    d1 = np.linalg.norm(env.ground_truth().object_positions[0, :2] - goal_world[:2])
    assert d1 < d0 - 0.02, (d0, d1)
    # one entry per CEM iteration; the gripper starts behind the block, so some sample pushes it
    assert len(info.max_pixel_motion) == 2 and max(info.max_pixel_motion) > 1.0
    # first replan from the sampler, later ones warm-started from the shifted previous plan
    assert optimizer.initial_means[0] is None and all(m is not None for m in optimizer.initial_means[1:])
    assert sampler.calls == [(16, 4)]  # the sampler proposed for the cold replan only
    mean, std = optimizer.initial_means[1]
    assert std[-1, 0] == pytest.approx(0.03) and std[0, 0] == pytest.approx(0.015)


class WaitingCEM(CEM):
    """The real CEM after ``wait`` seconds of sleep: time spent off the CPU, as when the process
    waits for a core or is stopped."""

    def __init__(self, wait: float, **kwargs):
        super().__init__(**kwargs)
        self.wait = wait

    def optimize(self, *args, **kwargs):
        import time

        time.sleep(self.wait)
        return super().optimize(*args, **kwargs)


def test_planning_cpu_seconds_leave_out_time_off_the_cpu_that_the_wall_time_counts():
    env, ts, designated, goal_pixels, _ = push_setup()
    predictor = VideoPredictor(tiny_sna(), chunk_size=4)
    optimizer = WaitingCEM(0.5, num_samples=4, num_iterations=1, num_elites=2, action_repeat=1, initial_std=0.02)
    mpc = VisualMPC(predictor, PixelDistanceCost(), optimizer, PredictorTracker(predictor), action_dim=2, horizon=2)
    mpc.reset(observe(env, ts), designated, goal_pixels, seed=0)
    _, info = mpc.act(observe(env, ts))
    assert info.replanned and info.planning_seconds >= 0.5
    assert 0 < info.planning_cpu_seconds < info.planning_seconds - 0.4, (info.planning_seconds, info.planning_cpu_seconds)


def tiny_sna(action_dim: int = 2) -> SNAPredictor:
    torch.manual_seed(0)
    return SNAPredictor(action_dim=action_dim, ngf=4, num_transformed_images=1, lstm_kernel_size=3).eval()


def test_video_predictor_controller_two_steps_with_predictor_propagation_and_replan_every():
    env, ts, designated, goal_pixels, _ = push_setup(cameras=("front", "side"))
    predictor = VideoPredictor(tiny_sna(), chunk_size=3)
    optimizer = RecordingCEM(num_samples=4, num_iterations=1, num_elites=2, action_repeat=1, initial_std=0.02)
    sampler = recording_sampler(0.02)
    mpc = VisualMPC(predictor, PixelDistanceCost(), optimizer, PredictorTracker(predictor), action_dim=2, horizon=3, replan_every=2,
                    record_predictions=True, sampler=sampler)
    obs = observe(env, ts)
    mpc.reset(obs, designated, goal_pixels, seed=0)
    infos, actions = [], []
    for _ in range(3):
        action, info = mpc.act(obs)
        infos.append(info)
        actions.append(action)
        obs = observe(env, env.step(action))
    assert [i.replanned for i in infos] == [True, False, True]
    # between replans the plan's next actions are executed, then the new plan's first
    for k, (i, j) in enumerate(((0, 0), (0, 1), (2, 0))):
        np.testing.assert_array_equal(actions[k], infos[i].plan[j].numpy())
    assert not np.array_equal(actions[0], actions[1])
    assert sampler.calls == [(4, 3)]  # cold first replan only; the replan at step 2 was warm-started
    assert len(infos[0].max_pixel_motion) == 1 and infos[0].max_pixel_motion[0] >= 0 and infos[1].max_pixel_motion == []
    assert infos[1].planning_seconds == 0.0 and torch.equal(infos[1].plan, infos[0].plan)
    assert infos[0].planning_cpu_seconds > 0 and infos[1].planning_cpu_seconds == 0.0
    pred = infos[0].predicted
    assert pred.images.shape == (1, 3, 2, 3, 48, 64) and pred.pixel_distributions.shape == (1, 3, 2, 1, 48, 64)
    # the tracked distribution after two executed steps is still a distribution
    est = infos[2].estimate
    assert torch.allclose(est.distributions.sum((-2, -1)), torch.ones(2, 1), atol=1e-4)
    # the replan at step 2 was warm-started with the plan shifted by the 2 executed steps
    mean, _ = optimizer.initial_means[1]
    assert torch.allclose(mean[0], infos[0].plan[2])


def test_video_predictor_batches_all_samples_and_checks_context():
    predictor = VideoPredictor(tiny_sna())
    from vf_lightning.planning.predictor import PlanningContext

    ctx = PlanningContext(images=torch.rand(2, 1, 3, 48, 64))
    pd = torch.zeros(1, 1, 48, 64)
    pd[0, 0, 20, 30] = 1
    r = predictor.rollout(ctx, torch.zeros(5, 2, 2), pd)
    assert r.images.shape == (5, 2, 1, 3, 48, 64) and r.pixel_distributions.shape == (5, 2, 1, 1, 48, 64)
    # identical action sequences give identical predictions (one batched, deterministic call)
    assert torch.allclose(r.pixel_distributions[0], r.pixel_distributions[4])
    # distinct actions: all at once, in chunks of 2 (2 + 2 + 1) and each sample alone predict the same
    actions = torch.randn(5, 2, 2, generator=torch.Generator().manual_seed(0)) * 0.5
    whole = predictor.rollout(ctx, actions, pd)
    chunked = VideoPredictor(predictor.network, chunk_size=2).rollout(ctx, actions, pd)
    alone = [predictor.rollout(ctx, actions[k : k + 1], pd) for k in range(5)]
    for other in (chunked, *alone):
        assert other.images.shape[1:] == whole.images.shape[1:]
    for name in ("images", "pixel_distributions"):  # equal up to float32 summation order of batched kernels
        batched = getattr(whole, name)
        torch.testing.assert_close(getattr(chunked, name), batched, rtol=0, atol=1e-5)
        torch.testing.assert_close(torch.cat([getattr(a, name) for a in alone]), batched, rtol=0, atol=1e-5)
    # ... and the samples' predictions differ, so an order mix-up would show
    for k in range(1, 5):
        assert (whole.images[k] - whole.images[0]).abs().max() > 1e-3
        assert (whole.pixel_distributions[k] - whole.pixel_distributions[0]).abs().max() > 1e-7
    with pytest.raises(ValueError, match="needs 2 context frames; got 1"):
        predictor.rollout(PlanningContext(images=torch.rand(1, 1, 3, 48, 64)), torch.zeros(5, 2, 2), pd)


def test_ground_truth_tracker_follows_the_pushed_block():
    env, ts, designated, goal_pixels, _ = push_setup()
    tracker = GroundTruthTracker([0])
    tracker.reset(observe(env, ts), designated + 1.0, goal_pixels)
    for _ in range(3):
        ts = env.step(np.array([0.04, 0.0]))
    est = tracker.update(observe(env, ts), None, torch.zeros(1, 2))
    truth = torch.tensor(env.ground_truth().object_pixels[0][:, None], dtype=torch.float32)
    assert torch.allclose(est.pixels, truth + 1.0, atol=1e-4)
    assert not torch.allclose(est.pixels, designated + 1.0, atol=0.5)  # it moved


def test_ground_truth_tracker_noise_has_the_configured_size_and_repeats_per_task():
    from vf_lightning.planning.trackers import build_tracker

    env, ts, designated, goal_pixels, _ = push_setup(cameras=("front", "side"))
    obs = observe(env, ts)
    exact = GroundTruthTracker([0])
    exact.reset(obs, designated, goal_pixels)
    truth = exact.update(obs, None, None).pixels
    noisy = build_tracker("ground_truth", designated_objects=[0], noise_px=1.5, noise_seed=3)
    runs = []
    for _ in range(2):  # a reset restarts the noise: every task sees the same sequence
        noisy.reset(obs, designated, goal_pixels)
        runs.append(torch.stack([noisy.update(obs, None, None).pixels for _ in range(400)]))
    assert torch.equal(runs[0], runs[1])
    offsets = runs[0] - truth
    assert abs(float(offsets.std()) - 1.5) < 0.1 and abs(float(offsets.mean())) < 0.1
    assert not torch.equal(runs[0][0], runs[0][1])  # independent draws at each update
    with pytest.raises(ValueError, match=r"noise_px must be a finite number of pixels >= 0, got -1"):
        GroundTruthTracker([0], noise_px=-1)


def test_opencv_tracker_follows_a_shifted_frame():
    env, ts, designated, goal_pixels, _ = push_setup()
    obs = observe(env, ts)
    tracker = OpenCVTracker(box_size=12, upscale=4)
    tracker.reset(obs, designated, goal_pixels)
    shifted = Observation(torch.roll(obs.images, shifts=(2, 3), dims=(-2, -1)))
    est = tracker.update(shifted, None, torch.zeros(1, 2))
    assert torch.allclose(est.pixels, designated + torch.tensor([2.0, 3.0]), atol=1.5), (est.pixels, designated)


def test_registration_tracker_gives_start_and_goal_estimates_with_lambdas():
    env, ts, designated, goal_pixels, _ = push_setup(cameras=("front", "side"))
    obs = observe(env, ts)
    goal_images = torch.roll(obs.images, shifts=4, dims=-1)
    matched: list[tuple[torch.Tensor, torch.Tensor]] = []

    class Recording(RegistrationModel):
        def track(self, current, references, reference_points):
            out = super().track(current, references, reference_points)
            matched.append(out)
            return out

    def eq4(errors: torch.Tensor) -> torch.Tensor:
        """lambda_i = e_i^-1 / sum_j e_j^-1 over all views, sources and pixels (eq. 4), laid out
        [V, R * P] source-major; an error of 0 (a perfect match) counts as the floor 1e-6."""
        r, v, p = errors.shape
        inverse = torch.empty(v, r * p)
        for i in range(r):
            for j in range(v):
                for k in range(p):
                    inverse[j, i * p + k] = 1.0 / max(float(errors[i, j, k]), 1e-6)
        return inverse / inverse.sum()

    tracker = RegistrationTracker(Recording(RegistrationNetwork(down_channels=(4, 4, 4), up_channels=(4, 4, 4))))
    est = tracker.reset(obs, designated, goal_pixels, goal_images)
    assert est.pixels.shape == (2, 2, 2) and est.weights.shape == (2, 2)
    # a zero-initialised network registers identically: estimates = the marked pixels, source-major
    assert torch.allclose(est.pixels[:, 0], designated[:, 0]) and torch.allclose(est.pixels[:, 1], goal_pixels[:, 0].clamp(min=0))
    # registering the start image to itself is perfect, so its lambda dominates
    assert (est.weights[:, 0] > est.weights[:, 1]).all() and torch.isclose(est.weights.sum(), torch.tensor(1.0))
    assert len(matched) == 1 and matched[0][1].shape == (2, 2, 1)  # [R, V, P] photometric errors
    torch.testing.assert_close(est.weights, eq4(matched[0][1]), rtol=1e-5, atol=0)
    # a changed frame: every registration has an error, and lambda is still exactly eq. 4 of them
    est = tracker.update(Observation(obs.images * 0.8 + 0.1 * torch.roll(obs.images, 1, dims=-1)), None, torch.zeros(1, 2))
    errors = matched[-1][1]
    assert len(matched) == 2 and (errors > 1e-4).all(), errors
    torch.testing.assert_close(est.weights, eq4(errors), rtol=1e-5, atol=0)
    assert (est.weights.sum(1) - 0.5).abs().max() > 1e-3  # normalised over the views together, not per view
    cost = RegistrationCost()
    from vf_lightning.base import Goal, Rollout
    from vf_lightning.planning.pixels import points_to_distributions

    pd = points_to_distributions(est.pixels, 48, 64)[None, None]
    assert cost(Rollout(torch.zeros(1, 1, 2), pixel_distributions=pd), Goal(goal_pixels=goal_pixels, pixel_weights=est.weights)).shape == (1,)
    with pytest.raises(ValueError, match="needs goal images"):
        tracker.reset(obs, designated, goal_pixels, None)


def test_goal_image_cost_needs_no_tracker():
    from vf_lightning.planning.costs import ImageMSECost

    env, ts, _designated, _goal_pixels, _ = push_setup()
    obs = observe(env, ts)
    mpc = VisualMPC(VideoPredictor(tiny_sna()), ImageMSECost(), CEM(num_samples=3, num_iterations=1, num_elites=1, action_repeat=1),
                    None, action_dim=2, horizon=2)
    mpc.reset(obs, None, None, goal_images=obs.images, seed=0)
    action, info = mpc.act(obs)
    assert action.shape == (2,) and info.estimate is None and np.isfinite(info.best_cost)
    with pytest.raises(ValueError, match="need a tracker"):
        mpc.reset(obs, _designated, _goal_pixels)


def test_opencv_tracker_box_at_the_border_and_registration_goal_outside_the_frame():
    env, ts, designated, goal_pixels, _ = push_setup()
    obs = observe(env, ts)
    corner = torch.tensor([[[1.0, 2.0]]])
    tracker = OpenCVTracker(box_size=12, upscale=4)
    tracker.reset(obs, corner, goal_pixels)
    est = tracker.update(obs, None, torch.zeros(1, 2))  # same frame: the pixel stays put
    assert torch.allclose(est.pixels, corner, atol=1.0)
    reg = RegistrationTracker(RegistrationModel(RegistrationNetwork(down_channels=(4, 4, 4), up_channels=(4, 4, 4))))
    est = reg.reset(obs, designated, torch.tensor([[[-3.0, 70.0]]]), obs.images)
    assert torch.allclose(est.pixels[0, 1], torch.tensor([0.0, 63.0]))


def test_ensemble_averages_its_members_and_its_pixel_cost_is_their_mean_cost():
    """An EnsemblePredictor of two differently initialised networks: its distributions are the
    members' mean (still distributions), its frames their mean frames, and the pixel_distance
    cost of its rollout is the mean of the members' costs (the cost is linear in the maps)."""
    from vf_lightning.base import Goal
    from vf_lightning.planning.pixels import points_to_distributions
    from vf_lightning.planning.predictor import EnsemblePredictor, PlanningContext

    first = VideoPredictor(tiny_sna())
    torch.manual_seed(1)
    second = VideoPredictor(SNAPredictor(action_dim=2, ngf=4, num_transformed_images=1, lstm_kernel_size=3).eval())
    ensemble = EnsemblePredictor([first, second])
    assert ensemble.context_frames == 2
    ctx = PlanningContext(images=torch.rand(2, 1, 3, 48, 64, generator=torch.Generator().manual_seed(0)))
    pd = points_to_distributions(torch.tensor([[[20.0, 30.0]]]), 48, 64, sigma=2.0)
    actions = torch.randn(4, 3, 2, generator=torch.Generator().manual_seed(2)) * 0.05
    a, b, both = first.rollout(ctx, actions, pd), second.rollout(ctx, actions, pd), ensemble.rollout(ctx, actions, pd)
    # untrained members move the pixel little, but differently; their frames differ a lot
    assert (a.pixel_distributions - b.pixel_distributions).abs().max() > 1e-5 and (a.images - b.images).abs().max() > 0.1
    assert torch.allclose(both.pixel_distributions, (a.pixel_distributions + b.pixel_distributions) / 2, rtol=0, atol=1e-8)
    assert torch.allclose(both.pixel_distributions.sum((-2, -1)), torch.ones(4, 3, 1, 1), atol=1e-4)
    assert torch.allclose(both.images, (a.images + b.images) / 2) and both.actions is actions
    goal = Goal(goal_pixels=torch.tensor([[[30.0, 50.0]]]))
    cost = PixelDistanceCost()
    assert not torch.equal(cost(a, goal), cost(b, goal))
    assert torch.allclose(cost(both, goal), (cost(a, goal) + cost(b, goal)) / 2, rtol=1e-6, atol=0)
    without_pixels = ensemble.rollout(ctx, actions, None)
    assert without_pixels.pixel_distributions is None and without_pixels.images.shape == (4, 3, 1, 3, 48, 64)


def test_ensemble_names_what_it_cannot_combine():
    from vf_lightning.planning.predictor import EnsemblePredictor

    one = VideoPredictor(tiny_sna())
    with pytest.raises(ValueError, match="an ensemble needs at least 2 predictors; got 1"):
        EnsemblePredictor([one])
    other = SimulatorPredictor(env=None)
    with pytest.raises(ValueError, match=r"want different context_frames \[1, 2\]"):
        EnsemblePredictor([one, other])


def test_bf16_rollouts_match_fp32():
    from vf_lightning.planning.pixels import points_to_distributions
    from vf_lightning.planning.predictor import PlanningContext

    net = tiny_sna()
    ctx = PlanningContext(images=torch.rand(2, 1, 3, 48, 64, generator=torch.Generator().manual_seed(0)))
    pd = points_to_distributions(torch.tensor([[[20.0, 30.0]]]), 48, 64, sigma=2.0)
    actions = torch.randn(3, 2, 2, generator=torch.Generator().manual_seed(1)) * 0.03
    fp32 = VideoPredictor(net).rollout(ctx, actions, pd)
    bf16 = VideoPredictor(net, precision="bf16").rollout(ctx, actions, pd)
    assert bf16.images.dtype == torch.float32
    assert (fp32.images - bf16.images).abs().max() > 0  # bf16 ran: its rounding leaves a difference
    assert (fp32.images - bf16.images).abs().max() < 0.05
    assert (fp32.pixel_distributions - bf16.pixel_distributions).abs().max() < 1e-3
    with pytest.raises(ValueError, match="precision must be '32', 'bf16' or 'auto'; got 'fp8'"):
        VideoPredictor(net, precision="fp8")


def test_objective_reports_the_largest_predicted_designated_pixel_motion():
    """Sample k's designated pixel ends (0, 2, 5) px right of its start: the diagnostic is 5."""
    from vf_lightning.base import Goal, Rollout
    from vf_lightning.planning.predictor import PlanningContext, Predictor, objective

    start = torch.zeros(1, 1, 24, 32)
    start[0, 0, 10, 10] = 1.0

    class Shifting(Predictor):
        def rollout(self, context, actions, pixel_distributions):
            m, h = actions.shape[:2]
            out = torch.zeros(m, h, 1, 1, 24, 32)
            for k, shift in enumerate((0, 2, 5)[:m]):
                out[k, :, 0, 0, 10, 10 + shift] = 1.0
            return Rollout(actions=actions, pixel_distributions=out)

    context = PlanningContext(images=torch.zeros(1, 1, 3, 24, 32))
    goal = Goal(goal_pixels=torch.tensor([[[10.0, 20.0]]]))
    diagnostics: dict = {}
    fn = objective(Shifting(), PixelDistanceCost(), context, start, goal, diagnostics)
    costs = fn(torch.zeros(3, 4, 2))
    assert costs.shape == (3,) and costs[2] < costs[1] < costs[0]
    fn(torch.zeros(1, 4, 2))
    assert diagnostics["max_pixel_motion"] == pytest.approx([5.0, 0.0])
    # without designated pixels there is nothing to report
    none: dict = {}
    objective(Shifting(), lambda r, g: torch.zeros(r.actions.shape[0]), context, None, None, none)(torch.zeros(2, 4, 2))
    assert none == {}
    # a cost that reports its terms: each term's spread over the samples, per call
    class Terms:
        def __call__(self, rollout, goal):
            m = rollout.actions.shape[0]
            self.last_terms = {"base": torch.arange(m, dtype=torch.float32), "pull": torch.zeros(m)}
            return self.last_terms["base"] + self.last_terms["pull"]

    spread: dict = {}
    objective(Shifting(), Terms(), context, start, goal, spread)(torch.zeros(3, 4, 2))
    objective(Shifting(), Terms(), context, start, goal, spread)(torch.zeros(1, 4, 2))  # one sample: no spread
    assert spread["cost_terms"] == [{"std_base": pytest.approx(1.0), "rho_base": pytest.approx(1.0), "std_pull": 0.0, "rho_pull": 0.0},
                                    {"std_base": 0.0, "rho_base": 0.0, "std_pull": 0.0, "rho_pull": 0.0}]
    assert "cost_terms" not in diagnostics  # PixelDistanceCost reports no terms


def test_term_statistics_tell_which_term_ranks_the_samples():
    from vf_lightning.planning.predictor import term_statistics

    base = torch.tensor([10.0, 0.0, 30.0, 20.0])  # a wide term
    pull = torch.tensor([0.4, 0.3, 0.1, 0.2])  # a narrow one that runs against it
    stats = term_statistics({"base": base, "pull": pull}, base + pull)
    assert stats["rho_base"] == pytest.approx(1.0) and stats["rho_pull"] == pytest.approx(-0.8)
    assert stats["std_base"] == pytest.approx(float(base.std())) and stats["std_pull"] == pytest.approx(float(pull.std()))
    # where the base is flat the pull ranks alone
    flat = term_statistics({"base": torch.full((4,), 5.0), "pull": pull}, 5.0 + pull)
    assert (flat["std_base"], flat["rho_base"], flat["rho_pull"]) == (0.0, 0.0, pytest.approx(1.0))


def test_action_map_predictor_plans_with_the_observed_calibration():
    """An SNA with action maps in the real tabletop: the controller hands the observation's
    calibration and states to the rollout, whose predictions depend on them; a context
    without them is refused by name."""
    from vf_lightning.evaluation.benchmark import observation_of
    from vf_lightning.planning.predictor import PlanningContext

    env, ts, designated, goal_pixels, _ = push_setup(cameras=("front", "side"))
    torch.manual_seed(0)
    net = SNAPredictor(action_dim=2, ngf=4, num_transformed_images=1, lstm_kernel_size=3, action_map_sigma=1.5).eval()
    with torch.no_grad():
        net.encoder[0].conv.conv.weight[:, 3:5] *= 50.0  # make the map channels matter at init
    predictor = VideoPredictor(net)
    obs = observation_of(env, ts)
    np.testing.assert_array_equal(obs.camera_matrices.numpy(), env.camera_matrices().astype(np.float32))
    mpc = VisualMPC(predictor, PixelDistanceCost(), CEM(num_samples=4, num_iterations=1, num_elites=2, action_repeat=1, initial_std=0.02),
                    PredictorTracker(predictor), action_dim=2, horizon=3)
    mpc.reset(obs, designated, goal_pixels, seed=0)
    for _ in range(2):
        action, info = mpc.act(obs)
        assert np.isfinite(action).all() and info.replanned
        obs = observation_of(env, env.step(action))
    ctx = mpc._context(None)
    assert ctx.camera_matrices.shape == (2, 3, 4) and ctx.states.shape == (2, 5)
    pd = torch.zeros(2, 1, 48, 64)
    pd[:, 0, 20, 30] = 1
    actions = torch.full((2, 3, 2), 0.03)
    base = predictor.rollout(ctx, actions, pd).images
    moved = PlanningContext(images=ctx.images, states=ctx.states, actions=ctx.actions, camera_matrices=ctx.camera_matrices.clone())
    moved.camera_matrices[:, 0, 3] += 40.0  # the fingertip drawn elsewhere: another prediction
    assert (predictor.rollout(moved, actions, pd).images - base).abs().max() > 1e-3
    blind = PlanningContext(images=ctx.images, states=ctx.states, actions=ctx.actions)
    with pytest.raises(ValueError, match=r"draws action maps .* camera_matrices None"):
        predictor.rollout(blind, actions, pd)


def test_action_filter_shapes_every_candidate_and_the_executed_plan():
    """VisualMPC(action_filter=reflex): the model only ever sees candidates whose gripper
    command is the reflex's, and the executed action is the filtered plan's first step."""
    from vf_lightning.sampling.grasp_reflex import GraspReflexSampler

    env = make_env(seed=0, cameras=("front",), action_space="xyz_yaw_grasp")
    ts = env.reset(seed=2)
    sim = make_env(seed=0, cameras=("front",), action_space="xyz_yaw_grasp")
    sim.reset(seed=2)
    reflex = GraspReflexSampler(std=[0.05, 0.05, 0.15, 0.17], z_threshold=0.03, z_limits=(0.005, 0.2), closed_opening_below=0.08)

    class Recording(SimulatorPredictor):
        seen: list = []

        def rollout(self, context, actions, pixel_distributions=None):
            self.seen.append(actions.clone())
            return super().rollout(context, actions, pixel_distributions)

    predictor = Recording(sim)
    optimizer = CEM(num_samples=8, num_iterations=2, num_elites=2, action_repeat=1, initial_std=[0.05, 0.05, 0.15, 0.17, 1.0],
                    action_low=[-0.05, -0.05, -0.05, -0.39, -1.0], action_high=[0.05, 0.05, 0.05, 0.39, 1.0])
    gt = env.ground_truth()
    designated = torch.tensor(gt.object_pixels[0][:, None], dtype=torch.float32)
    mpc = VisualMPC(predictor, PixelDistanceCost(), optimizer, GroundTruthTracker([0]), action_dim=5, horizon=4,
                    sampler=reflex, action_filter=reflex.apply_reflex)
    obs = observe(env, ts)
    mpc.reset(obs, designated, designated + 3.0, designated_objects=[0], seed=0)
    action, info = mpc.act(obs, env.get_sim_state())
    state = torch.as_tensor(obs.state, dtype=torch.float32)
    assert len(predictor.seen) == 2  # one call per CEM iteration
    for candidates in predictor.seen:
        torch.testing.assert_close(candidates, reflex.apply_reflex(candidates, state))
    torch.testing.assert_close(info.plan, reflex.apply_reflex(info.plan[None], state)[0])
    np.testing.assert_allclose(action, info.plan[0].numpy())
    assert set(info.plan[:, 4].tolist()) <= {-1.0, 1.0}


def test_tracked_goal_distance_weights_the_sources_and_takes_the_worst_pixel():
    from vf_lightning.planning.mpc import tracked_goal_distance
    from vf_lightning.planning.trackers import TrackEstimate

    goal = torch.tensor([[[10.0, 10.0], [20.0, 20.0]]])  # [V=1, P=2, 2]
    # R=2 sources, source-major: start-image estimates of pixels 0 and 1, then goal-image ones
    pixels = torch.tensor([[[10.0, 10.0], [20.0, 21.0], [10.0, 14.0], [20.0, 21.0]]])
    assert tracked_goal_distance(TrackEstimate(pixels), goal) == pytest.approx(2.0)  # pixel 0: (0 + 4) / 2
    weights = torch.tensor([[3.0, 1.0, 1.0, 1.0]]) / 6.0
    assert tracked_goal_distance(TrackEstimate(pixels, None, weights), goal) == pytest.approx(1.0)  # max(1, 1)
    with pytest.raises(ValueError, match=r"\[V, R \* P, 2\]"):
        tracked_goal_distance(TrackEstimate(pixels[:, :3]), goal)


def test_hold_within_px_holds_still_at_the_goal_and_plans_afresh_once_the_block_is_moved():
    env, ts, designated, _, _ = push_setup()
    sim = make_env(seed=0, cameras=("front",))
    sim.reset(seed=3)
    optimizer = RecordingCEM(num_samples=8, num_iterations=1, num_elites=2, action_repeat=1, initial_std=0.03, action_low=-0.05, action_high=0.05)
    mpc = VisualMPC(SimulatorPredictor(sim), PixelDistanceCost(), optimizer, GroundTruthTracker([0]), action_dim=2, horizon=3, replan_every=2, hold_within_px=3.0)
    goal_pixels = designated + torch.tensor([0.0, 2.0])  # 2 px away: inside the tolerance
    obs = observe(env, ts)
    mpc.reset(obs, designated, goal_pixels, designated_objects=[0], seed=0)
    start = env.ground_truth().object_positions[0].copy()
    truth = GroundTruthTracker([0])
    truth.reset(obs, designated, goal_pixels)
    for _ in range(3):
        action, info = mpc.act(obs, env.get_sim_state())
        assert info.held and not info.replanned and np.isnan(info.best_cost)
        assert np.array_equal(action, np.zeros(2, dtype=np.float32))
        obs = observe(env, env.step(action))
    assert optimizer.initial_means == []  # the optimizer never ran
    assert np.abs(env.ground_truth().object_positions[0] - start).max() < 1e-3  # the block stayed put
    # hysteresis: once holding, only beyond hold_release_ratio (2) x 3 px does it plan again
    from vf_lightning.planning.mpc import tracked_goal_distance

    pushed = between = 0
    while tracked_goal_distance(truth.update(obs, None, None), goal_pixels) <= 6.0:
        obs = observe(env, env.step(np.array([0.05, 0.0])))  # push the block along +x
        pushed += 1
        if 3.0 < tracked_goal_distance(truth.update(obs, None, None), goal_pixels) <= 6.0:
            action, info = mpc.act(obs, env.get_sim_state())  # outside the tolerance, inside the release
            assert info.held, pushed
            between += 1
            obs = observe(env, env.step(action))
        assert pushed < 20
    assert between >= 1  # the band between the tolerance and the release was visited
    action, info = mpc.act(obs, env.get_sim_state())
    assert info.replanned and not info.held
    assert optimizer.initial_means == [None]  # afresh: no warm start from the held plan
    # the rest action is configurable, and bad settings name the value
    with pytest.raises(ValueError, match="hold_within_px must be > 0"):
        VisualMPC(SimulatorPredictor(sim), PixelDistanceCost(), optimizer, GroundTruthTracker([0]), action_dim=2, hold_within_px=0.0)
    with pytest.raises(ValueError, match="hold_release_ratio must be >= 1"):
        VisualMPC(SimulatorPredictor(sim), PixelDistanceCost(), optimizer, GroundTruthTracker([0]), action_dim=2, hold_within_px=1.0, hold_release_ratio=0.5)
    with pytest.raises(ValueError, match=r"rest_action must have action_dim=2 entries; got \[0.0\]"):
        VisualMPC(SimulatorPredictor(sim), PixelDistanceCost(), optimizer, GroundTruthTracker([0]), action_dim=2, hold_within_px=1.0, rest_action=[0.0])


class BlockMatcher(RegistrationModel):
    """Classic block matching in place of the network (exhaustive SSD search of a 5x5 patch
    within ``radius`` px of each reference pixel): the registration tracker's search-centre
    logic, not the network, is under test, and this search has a known, hard range."""

    def __init__(self, radius: int = 4):
        self.radius = radius

    def track(self, current, references, reference_points):
        r, v, p, _ = reference_points.shape
        points = reference_points.clone()
        errors = torch.zeros(r, v, p)
        h, w = current.shape[-2:]
        for i in range(r):
            for j in range(v):
                for k in range(p):
                    y, x = (int(round(c)) for c in reference_points[i, j, k].tolist())
                    patch = references[i, j, :, y - 2 : y + 3, x - 2 : x + 3]
                    best = (float("inf"), y, x)
                    for dy in range(-self.radius, self.radius + 1):
                        for dx in range(-self.radius, self.radius + 1):
                            yy, xx = y + dy, x + dx
                            if 2 <= yy < h - 2 and 2 <= xx < w - 2:
                                ssd = float(((current[j, :, yy - 2 : yy + 3, xx - 2 : xx + 3] - patch) ** 2).sum())
                                best = min(best, (ssd, yy, xx))
                    errors[i, j, k] = best[0]
                    points[i, j, k] = torch.tensor([best[1], best[2]], dtype=torch.float32)
        return points, errors


def square_at(col: int) -> torch.Tensor:
    """``[V=1, 3, 32, 48]``: a white 4x4 square with its top-left corner at (10, col)."""
    images = torch.zeros(1, 3, 32, 48)
    images[..., 10:14, col : col + 4] = 1.0
    return images


def test_translate_images_moves_by_whole_pixels_and_repeats_the_border():
    from vf_lightning.planning.trackers import translate_images

    images = torch.arange(2 * 1 * 5 * 6, dtype=torch.float32).view(2, 1, 5, 6)
    moved = translate_images(images, torch.tensor([[2, -1], [0, 0]]))
    assert torch.equal(moved[1], images[1])
    assert torch.equal(moved[0, 0, 2:, :5], images[0, 0, :3, 1:])  # pixel x + (2, -1) is the input's x
    assert torch.equal(moved[0, 0, 0], moved[0, 0, 2]) and torch.equal(moved[0, 0, :, 5], moved[0, 0, :, 4])


@pytest.mark.parametrize(("centre", "step"), [("reference", 1), ("tracked", 1), ("both", 1), ("tracked", 4), ("both", 4)])
def test_registration_search_centred_on_the_estimate_follows_a_block_beyond_the_search_range(centre, step):
    """The square moves 3 px a frame, 15 px in all, against a +-6 px search; its goal is 24 px
    from the start. Searching around the reference pixels (the paper) loses it as soon as it is
    out of range of both; searching around the previous estimate (moved in whole steps of
    ``step`` px) follows it to the pixel."""
    designated = torch.tensor([[[10.0, 8.0]]])  # the square's corner
    goal_pixels = torch.tensor([[[10.0, 32.0]]])
    tracker = RegistrationTracker(BlockMatcher(radius=6), search_centre=centre, centre_step=step)
    assert tracker.num_sources == (4 if centre == "both" else 2)
    est = tracker.reset(Observation(square_at(8)), designated, goal_pixels, square_at(32))
    for step in range(1, 6):
        est = tracker.update(Observation(square_at(8 + 3 * step)), None, torch.zeros(1, 2))
    true = torch.tensor([10.0, 23.0])
    w = est.weights[0] / est.weights[0].sum()
    fused = (w.unsqueeze(-1) * est.pixels[0]).sum(0)
    if centre == "reference":
        assert (fused - true).norm() > 5.0, fused  # lost: each search ends at its range's edge
    else:
        assert torch.allclose(fused, true, atol=1e-3), (fused, est.pixels, w)
        # the goal image's square, translated onto the estimate, matches exactly too
        assert torch.allclose(est.pixels[0, 1 if centre == "tracked" else 3], true)


def test_registration_tracker_names_a_bad_search_centre():
    with pytest.raises(ValueError, match=r"search_centre must be one of \('reference', 'tracked', 'both'\), got 'previous'"):
        RegistrationTracker(BlockMatcher(), search_centre="previous")
    with pytest.raises(ValueError, match=r"centre_step must be a whole number of pixels >= 1, got 0"):
        RegistrationTracker(BlockMatcher(), search_centre="both", centre_step=0)


def test_centred_search_within_half_a_step_of_the_reference_is_the_papers():
    """With ``centre_step`` 8 a block 3 px from its start pixel leaves the start search where
    the paper puts it (no translation), while the goal search, 24 px away, moves by 24."""
    tracker = RegistrationTracker(BlockMatcher(radius=6), search_centre="both", centre_step=8)
    tracker.reset(Observation(square_at(8)), torch.tensor([[[10.0, 8.0]]]), torch.tensor([[[10.0, 32.0]]]), square_at(32))
    tracker.centre = torch.tensor([[[10.0, 11.0]]])
    _, points = tracker._centred()
    assert torch.equal(points[:, 0, 0], torch.tensor([[10.0, 8.0], [10.0, 8.0]]))  # start: 0; goal: 32 - 24
    est = tracker.update(Observation(square_at(11)), None, torch.zeros(1, 2))
    assert torch.equal(est.pixels[0, 0], est.pixels[0, 2]) and torch.equal(est.pixels[0, 0], torch.tensor([10.0, 11.0]))


@pytest.mark.parametrize("centre", ["reference", "both"])
def test_fused_registration_tracker_gives_one_lambda_weighted_pixel_per_designated_pixel(centre):
    """``fuse=True`` returns the lambda-weighted mean over the sources, one per designated pixel,
    without weights: what the ``pixel_distance`` cost reads; the sources themselves are the
    unfused tracker's."""
    designated = torch.tensor([[[10.0, 8.0], [11.0, 9.0]]])
    goal_pixels = torch.tensor([[[10.0, 32.0], [11.0, 33.0]]])
    kwargs = {"search_centre": centre, "centre_step": 4}
    sources = RegistrationTracker(BlockMatcher(radius=6), **kwargs)
    fused = RegistrationTracker(BlockMatcher(radius=6), fuse=True, **kwargs)
    assert fused.num_sources == 1 and sources.num_sources == (4 if centre == "both" else 2)
    for tracker in (sources, fused):
        tracker.reset(Observation(square_at(8)), designated, goal_pixels, square_at(32))
    for step in range(1, 4):
        obs = Observation(square_at(8 + 3 * step) * 0.9 + 0.05 * step)  # imperfect matches: unequal lambdas
        a = sources.update(obs, None, torch.zeros(1, 2))
        b = fused.update(obs, None, torch.zeros(1, 2))
        assert b.pixels.shape == (1, 2, 2) and b.weights is None and b.distributions is None
        for k in range(2):  # designated pixel k's sources sit at s * P + k (source-major)
            w = a.weights[0, k::2]
            expected = (w.unsqueeze(-1) * a.pixels[0, k::2]).sum(0) / w.sum()
            assert torch.allclose(b.pixels[0, k], expected, atol=1e-5), (k, b.pixels, a.pixels, a.weights)
    with pytest.raises(ValueError, match="fuse must be true or false, got 'yes'"):
        RegistrationTracker(BlockMatcher(), fuse="yes")


class Sliding(Predictor):
    """A fast, deterministic stand-in for a video predictor: each designated pixel's expected
    position moves by ``10 * cumsum(actions)`` px (rows, cols); the frames are the context's."""

    context_frames = 1

    def rollout(self, context, actions, pixel_distributions):
        from vf_lightning.base import Rollout
        from vf_lightning.planning.pixels import distribution_mean, points_to_distributions

        m, h, _ = actions.shape
        images = context.images[-1].expand(m, h, *context.images.shape[1:])
        if pixel_distributions is None:
            return Rollout(actions=actions, images=images)
        hh, ww = pixel_distributions.shape[-2:]
        start = distribution_mean(pixel_distributions.float())  # [V, P, 2]
        path = start + 10.0 * actions.float().cumsum(1)[:, :, None, None, :]  # [M, H, V, P, 2]
        return Rollout(actions=actions, images=images, pixel_distributions=points_to_distributions(path, hh, ww))


def sliding_episode(optimizer, warm_start=True, pixel_sigma=0.0, tracker_sigma=None):
    predictor = Sliding()
    images = torch.rand(1, 3, 24, 32, generator=torch.Generator().manual_seed(0))
    mpc = VisualMPC(predictor, PixelDistanceCost(), optimizer, PredictorTracker(predictor, pixel_sigma=tracker_sigma),
                    action_dim=2, horizon=3, warm_start=warm_start, pixel_sigma=pixel_sigma)
    designated, goal = torch.tensor([[[8.0, 8.0]]]), torch.tensor([[[12.0, 20.0]]])
    return mpc, Observation(images, torch.zeros(2)), designated, goal


def test_predictor_propagation_moves_the_estimate_by_the_executed_actions_and_replan_every_executes_the_plan():
    """Sliding moves a pixel by 10 px per unit of action: after each executed action the
    predictor tracker's estimate is the designated pixel plus 10 x the actions executed so far.
    With replan_every 3 the controller executes plan[0], plan[1], plan[2] of the first plan,
    then replans warm-started; the sampler proposes for the first, cold replan only."""
    predictor = Sliding()
    optimizer = RecordingCEM(num_samples=8, num_iterations=1, num_elites=2, action_repeat=1, initial_std=0.1)
    sampler = recording_sampler(0.1)
    mpc = VisualMPC(predictor, PixelDistanceCost(), optimizer, PredictorTracker(predictor), action_dim=2, horizon=4,
                    replan_every=3, sampler=sampler)
    images = torch.rand(1, 3, 24, 32, generator=torch.Generator().manual_seed(0))
    obs = Observation(images, torch.zeros(2))
    designated, goal = torch.tensor([[[8.0, 8.0]]]), torch.tensor([[[12.0, 20.0]]])
    mpc.reset(obs, designated, goal, seed=0)
    assert torch.equal(mpc.estimate.pixels, designated)
    infos, actions = [], []
    for _ in range(5):
        action, info = mpc.act(obs)
        infos.append(info)
        actions.append(torch.as_tensor(action))
    assert [i.replanned for i in infos] == [True, False, False, True, False]
    for k in range(3):
        assert torch.equal(actions[k], infos[0].plan[k]), k
    assert torch.equal(actions[3], infos[3].plan[0]) and torch.equal(actions[4], infos[3].plan[1])
    assert not torch.equal(infos[3].plan, infos[0].plan)
    assert sampler.calls == [(8, 4)]
    assert optimizer.initial_means[0] is None and torch.equal(optimizer.initial_means[1][0][0], infos[0].plan[3])
    moved = torch.stack(actions).cumsum(0)
    assert float(moved[-1].abs().max()) > 0.05  # the pixel does move (more than half a pixel)
    for k, info in enumerate(infos):  # the estimate each act planned from: k actions executed before it
        expected = designated + (10.0 * moved[k - 1] if k else torch.zeros(2))
        torch.testing.assert_close(info.estimate.pixels, expected, rtol=0, atol=1e-4)


def test_warm_start_false_gives_the_optimizer_no_initial_mean():
    optimizer = RecordingCEM(num_samples=8, num_iterations=1, num_elites=2, action_repeat=1, initial_std=0.1)
    mpc, obs, designated, goal = sliding_episode(optimizer, warm_start=False)
    mpc.reset(obs, designated, goal, seed=0)
    for _ in range(3):
        mpc.act(obs)
    assert optimizer.initial_means == [None, None, None]
    warm = RecordingCEM(num_samples=8, num_iterations=1, num_elites=2, action_repeat=1, initial_std=0.1)
    mpc, obs, designated, goal = sliding_episode(warm)
    mpc.reset(obs, designated, goal, seed=0)
    for _ in range(3):
        mpc.act(obs)
    assert warm.initial_means[0] is None and all(m is not None for m in warm.initial_means[1:])


def test_two_episodes_through_one_controller_repeat_under_the_same_seed():
    """reset, act x3, reset, act x3 with one seed: the second episode's actions are the first's
    (nothing carries over: warm start, tracker, random stream)."""
    mpc, obs, designated, goal = sliding_episode(CEM(num_samples=8, num_iterations=2, num_elites=2, action_repeat=1, initial_std=0.1))
    episodes = []
    for _ in range(2):
        mpc.reset(obs, designated, goal, seed=5)
        episodes.append(np.stack([mpc.act(obs)[0] for _ in range(3)]))
    np.testing.assert_array_equal(episodes[0], episodes[1])
    assert not np.array_equal(episodes[0][0], episodes[0][1])  # the actions are not all one value
    mpc.reset(obs, designated, goal, seed=6)
    assert not np.array_equal(mpc.act(obs)[0], episodes[0][0])  # another seed, another plan


def spread(distributions: torch.Tensor) -> float:
    """Per-axis std (px) of ``[..., Hh, Ww]`` maps, averaged."""
    from vf_lightning.planning.pixels import distribution_mean

    h, w = distributions.shape[-2:]
    mean = distribution_mean(distributions)
    rows = torch.arange(h, dtype=torch.float32).view(h, 1) - mean[..., 0, None, None]
    cols = torch.arange(w, dtype=torch.float32).view(1, w) - mean[..., 1, None, None]
    var_r = (distributions * rows.pow(2)).sum((-2, -1))
    var_c = (distributions * cols.pow(2)).sum((-2, -1))
    return float(((var_r.sqrt() + var_c.sqrt()) / 2).mean())


def test_predictor_tracker_honours_the_planners_pixel_sigma():
    """planner.pixel_sigma widens the predictor tracker's distributions as it widens the point
    masses of the other trackers; 0 (default) is the bilinear point mass, bit for bit."""
    from vf_lightning.planning.pixels import points_to_distributions

    optimizer = CEM(num_samples=4, num_iterations=1, num_elites=2, action_repeat=1, initial_std=0.1)
    mpc, obs, designated, goal = sliding_episode(optimizer, pixel_sigma=2.0)
    mpc.reset(obs, designated, goal, seed=0)
    assert abs(spread(mpc.tracker.distributions) - 2.0) < 0.1
    assert abs(spread(mpc._distributions(mpc.estimate)) - 2.0) < 0.1  # what the planner predicts from
    assert torch.equal(mpc.estimate.pixels, designated)
    # the tracker's own setting wins over the controller's; without either it is 0
    mpc, obs, designated, goal = sliding_episode(optimizer, pixel_sigma=2.0, tracker_sigma=1.0)
    mpc.reset(obs, designated, goal, seed=0)
    assert abs(spread(mpc.tracker.distributions) - 1.0) < 0.1
    mpc, obs, designated, goal = sliding_episode(optimizer)
    mpc.reset(obs, designated, goal, seed=0)
    assert torch.equal(mpc.tracker.distributions, points_to_distributions(designated, 24, 32))
    tracker = PredictorTracker(Sliding(), pixel_sigma=2.0)
    assert abs(spread(tracker.reset(obs, designated, goal).distributions) - 2.0) < 0.1
    with pytest.raises(ValueError, match=r"pixel_sigma must be a finite number of pixels >= 0 or None; got -1.0"):
        PredictorTracker(Sliding(), pixel_sigma=-1.0)
    # a row's tracker_options reach the predictor tracker; one it does not take is named
    assert build_tracker("predictor", Sliding(), pixel_sigma=1.5).pixel_sigma == 1.5
    with pytest.raises(ValueError, match=r"takes only the option 'pixel_sigma'; got \['search_centre'\]"):
        build_tracker("predictor", Sliding(), search_centre="both")


class FakeTabletop:
    """The parts of a TabletopEnv that SimulatorPredictor uses: object 0 moves 10 px per unit
    of action (rows, cols), object 1 stays; one view."""

    def __init__(self):
        from types import SimpleNamespace

        self.base = np.array([[[10.0, 10.0]], [[20.0, 30.0]]])  # [N=2, V=1, 2]
        self.shift = np.zeros(2)
        self.config = SimpleNamespace(substeps=1)
        self.physics = SimpleNamespace(step=lambda substeps: None)
        self.task = SimpleNamespace(before_step=self._move, after_step=lambda physics: None)

    def _move(self, action, physics):
        self.shift = self.shift + 10.0 * np.asarray(action[:2])

    def get_sim_state(self):
        return self.shift.copy()

    def set_sim_state(self, state):
        self.shift = np.array(state, dtype=float)

    def ground_truth(self):
        from types import SimpleNamespace

        pixels = self.base.copy()
        pixels[0] += self.shift
        return SimpleNamespace(object_pixels=pixels)


def test_simulator_predictor_keeps_each_registration_sources_offset_with_several_pixels():
    """Registration tracker, 2 designated pixels, R=2 sources (source-major): each of the R*P
    estimates moves with its object and keeps its own offset from the object's reference pixel
    (it used to fail subtracting [V, R*P, 2] from [V, P, 2])."""
    from vf_lightning.planning.pixels import distribution_mean, points_to_distributions
    from vf_lightning.planning.predictor import PlanningContext

    env = FakeTabletop()
    predictor = SimulatorPredictor(env)
    designated = torch.tensor([[[12.0, 13.0], [20.0, 30.0]]])  # object 0's pixel is +(2, 3) off its reference
    sources = torch.cat([designated, designated + torch.tensor([1.0, -1.0])], dim=1)  # [V=1, R*P=4, 2]
    ctx = PlanningContext(images=torch.zeros(1, 1, 3, 48, 64), sim_state=env.get_sim_state(), designated_objects=[0, 1])
    actions = torch.tensor([[[0.0, 0.0], [0.0, 0.0]], [[0.1, 0.2], [0.1, 0.2]]])  # [M=2, H=2, A=2]
    out = predictor.rollout(ctx, actions, points_to_distributions(sources, 48, 64))
    assert out.pixel_distributions.shape == (2, 2, 1, 4, 48, 64)
    got = distribution_mean(out.pixel_distributions)  # [M, H, V, 4, 2]
    moves = torch.tensor([[1.0, 0.0, 1.0, 0.0]]).view(1, 4, 1)  # object 0's estimates move, object 1's do not
    for t, step in enumerate((1.0, 2.0)):
        torch.testing.assert_close(got[0, t], sources, atol=1e-4, rtol=0)
        torch.testing.assert_close(got[1, t], sources + moves * torch.tensor([1.0, 2.0]) * step, atol=1e-4, rtol=0)
    # one distribution per pixel (fused or a point tracker) as before
    one = predictor.rollout(ctx, actions, points_to_distributions(designated, 48, 64))
    torch.testing.assert_close(distribution_mean(one.pixel_distributions)[1, 1], designated + moves[:, :2] * torch.tensor([2.0, 4.0]), atol=1e-4, rtol=0)
    with pytest.raises(ValueError, match=r"3 pixel distributions per view is not a multiple of the 2 designated objects \[0, 1\]"):
        predictor.rollout(ctx, actions, points_to_distributions(sources[:, :3], 48, 64))


def test_the_benchmark_trace_keeps_the_first_iterations_term_spreads():
    """evaluate's per-replan trace: ``std_<term>``, ``rho_<term>`` from the first objective call, none without terms."""
    from vf_lightning.evaluation.benchmark import _trace_entry
    from vf_lightning.planning.mpc import PlanInfo

    info = PlanInfo(replanned=True, planning_seconds=1.0, best_cost=3.0, plan=torch.zeros(2, 2), estimate=None,
                    cost_terms=[{"std_base": 4.0, "rho_base": 0.9, "std_pull": 0.5, "rho_pull": 0.1}, {"std_base": 1.0, "rho_base": 0.2}])
    entry = _trace_entry(0, {"distance": 0.1}, info, {"median_cost": 5.0}, None)
    assert (entry["std_base"], entry["rho_base"], entry["std_pull"], entry["rho_pull"]) == (4.0, 0.9, 0.5, 0.1)
    assert (entry["best_cost"], entry["median_cost"]) == (3.0, 5.0)
    plain = _trace_entry(0, {"distance": 0.1}, PlanInfo(replanned=True, planning_seconds=1.0, best_cost=3.0, plan=torch.zeros(2, 2), estimate=None), {}, None)
    assert not any(k.startswith(("std_", "rho_")) for k in plain)
