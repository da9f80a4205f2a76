"""The approach cost: a pixel cost plus the commanded fingertip's closest pass to the push point."""

from __future__ import annotations

import math

import pytest
import torch

from vf_lightning import registry
from vf_lightning.base import Goal, Rollout
from vf_lightning.planning.approach_cost import (
    ApproachCost,
    front_incursion,
    overshoot_distance,
    push_point_distance,
)
from vf_lightning.planning.costs import PixelDistanceCost, RegistrationCost
from vf_lightning.planning.pixels import points_to_distributions


def test_push_point_sits_behind_the_pixel_on_its_goal_line_and_the_closest_pass_counts():
    # the pixel at (10, 10), its goal at (10, 20): the push point 4 px behind is (10, 6)
    designated, goal = torch.tensor([[[10.0, 10.0]]]), torch.tensor([[[10.0, 20.0]]])
    path = torch.zeros(2, 3, 1, 2)
    path[0] = torch.tensor([[[30.0, 30.0]], [[10.0, 6.0]], [[10.0, 30.0]]])  # passes the push point at step 1
    path[1] = torch.tensor([[[30.0, 30.0]], [[30.0, 30.0]], [[13.0, 10.0]]])  # ends 3 px from the pixel itself
    d = push_point_distance(path, designated, goal, offset_px=4.0)
    assert d[0].item() == pytest.approx(0.0)
    assert d[1].item() == pytest.approx(math.hypot(3.0, 4.0))  # (13, 10) to (10, 6)
    # a pixel already at its goal: the push point is the pixel
    at_goal = push_point_distance(path[1:], goal, goal, offset_px=4.0)
    assert at_goal.item() == pytest.approx(math.hypot(3.0, 10.0))  # (13, 10) to (10, 20)


def test_views_and_pixels_are_averaged_and_source_estimates_weighted():
    path = torch.zeros(1, 1, 2, 2)  # one step, two views, at the origin
    designated = torch.tensor([[[0.0, 10.0]], [[0.0, 20.0]]])  # [V=2, P=1, 2]
    goal = torch.tensor([[[0.0, 30.0]], [[0.0, 40.0]]])
    d = push_point_distance(path, designated, goal, offset_px=0.0)
    assert d.item() == pytest.approx((10.0 + 20.0) / 2)
    # the registration tracker's two sources per pixel, weighted 3:1 in view 0 and 1:1 in view 1
    two = torch.tensor([[[0.0, 8.0], [0.0, 16.0]], [[0.0, 20.0], [0.0, 20.0]]])  # [V, S*P = 2, 2]
    weights = torch.tensor([[3.0, 1.0], [1.0, 1.0]])
    d = push_point_distance(path, two, goal, offset_px=0.0, pixel_weights=weights)
    assert d.item() == pytest.approx((10.0 + 20.0) / 2)  # view 0: 0.75 * 8 + 0.25 * 16 = 10
    with pytest.raises(ValueError, match=r"designated_pixels must be \[V=2, S\*P, 2\] with P=2"):
        push_point_distance(path, designated, torch.zeros(2, 2, 2), 4.0)
    with pytest.raises(ValueError, match=r"commanded_pixels must be \[M, H, V, 2\]"):
        push_point_distance(torch.zeros(1, 2, 2), designated, goal, 4.0)


def test_the_overshoot_is_the_fingertips_farthest_progress_past_the_stop_line():
    # the pixel at (10, 10), its goal at (10, 20): the stop line is col 16 (4 px short of the goal)
    designated, goal = torch.tensor([[[10.0, 10.0]]]), torch.tensor([[[10.0, 20.0]]])
    path = torch.zeros(4, 3, 1, 2)
    path[0] = torch.tensor([[[10.0, 6.0]], [[10.0, 12.0]], [[10.0, 15.0]]])  # pushes and stops short
    path[1] = torch.tensor([[[10.0, 6.0]], [[10.0, 19.0]], [[10.0, 17.0]]])  # 3 px past at step 1, back at 2
    path[2] = torch.tensor([[[30.0, 19.0]], [[30.0, 19.0]], [[30.0, 19.0]]])  # 20 px to the side, 3 px past: counts
    path[3] = torch.tensor([[[10.0, 16.0]], [[10.0, 16.0]], [[10.0, 16.0]]])  # on the line: 0
    d = overshoot_distance(path, designated, goal, offset_px=4.0)
    torch.testing.assert_close(d, torch.tensor([0.0, 3.0, 3.0, 0.0]))
    # the line turns with the push direction: goal above the pixel at row 0, stop line at row 4
    up = overshoot_distance(torch.tensor([[[[1.0, 10.0]]]]), designated, torch.tensor([[[0.0, 10.0]]]), offset_px=4.0)
    assert up.item() == pytest.approx(3.0)
    # at its goal there is no direction, so nothing overshoots
    assert overshoot_distance(path, goal, goal, offset_px=4.0).abs().sum().item() == 0.0
    # two views averaged
    two = overshoot_distance(torch.tensor([[[[10.0, 19.0], [10.0, 16.0]]]]), designated.expand(2, 1, 2), goal.expand(2, 1, 2), 4.0)
    assert two.item() == pytest.approx(1.5)


def test_the_front_incursion_charges_the_way_through_the_block_and_not_the_push_after_it():
    # the pixel at (10, 10), its goal at (10, 20): the push point 4 px behind is (10, 6), radius 4
    designated, goal = torch.tensor([[[10.0, 10.0]]]), torch.tensor([[[10.0, 20.0]]])
    path = torch.zeros(5, 3, 1, 2)
    path[0] = torch.tensor([[[10.0, 13.0]], [[10.0, 10.0]], [[10.0, 6.0]]])  # from the goal side through the pixel
    path[1] = torch.tensor([[[10.0, 13.0]], [[14.0, 10.0]], [[10.0, 6.0]]])  # from the goal side around it, 4 px away
    path[2] = torch.tensor([[[12.0, 10.0]], [[10.0, 6.0]], [[10.0, 6.0]]])  # from the side, 2 px off the pixel
    path[3] = torch.tensor([[[10.0, 3.0]], [[10.0, 6.0]], [[10.0, 12.0]]])  # from behind, then pushes through
    path[4] = torch.tensor([[[10.0, 8.0]], [[10.0, 30.0]], [[10.0, 30.0]]])  # behind, 2 px from the pixel; never nearer the push point
    d = front_incursion(path, designated, goal, offset_px=4.0, radius_px=4.0)
    # 0: at (10, 13) 1 px inside, straight ahead (cos 1): 1; on the pixel: 4 * 1/2 = 2 -> 2
    # 1: 1 px inside ahead, then on the radius: 1.  2: 2 px inside, beside (cos 0): 1.
    # 3: behind, and the push through the pixel comes after the closest pass: 0.
    # 4: the closest pass is step 0 ((10, 8) is 2 px from (10, 6)), 2 px inside behind (cos -1): 0
    torch.testing.assert_close(d, torch.tensor([2.0, 1.0, 1.0, 0.0, 0.0]))
    # a wider radius reaches the way around as well
    assert front_incursion(path[1:2], designated, goal, 4.0, radius_px=6.0).item() == pytest.approx(3.0)  # (10, 13): 3 * 1
    # turned with the goal: the goal above the pixel, a fingertip 1 px above it is ahead
    up = front_incursion(torch.tensor([[[[9.0, 10.0]], [[14.0, 10.0]]]]), designated, torch.tensor([[[0.0, 10.0]]]), 4.0, 4.0)
    assert up.item() == pytest.approx(3.0)
    # two views averaged
    two = front_incursion(path[:1].expand(1, 3, 2, 2).clone(), designated.expand(2, 1, 2), goal.expand(2, 1, 2), 4.0, 4.0)
    assert two.item() == pytest.approx(2.0)


def test_the_front_term_ranks_the_way_around_the_block_above_the_way_through_it():
    goal = Goal(goal_pixels=torch.tensor([[[12.0, 20.0]]]), designated_pixels=torch.tensor([[[12.0, 10.0]]]))
    still = torch.tensor([12.0, 10.0]).expand(2, 3, 2).clone()  # the model predicts no push in either
    commanded = torch.zeros(2, 3, 1, 2)
    commanded[0] = torch.tensor([[[12.0, 12.0]], [[12.0, 9.0]], [[12.0, 6.0]]])  # through the block
    commanded[1] = torch.tensor([[[12.0, 14.0]], [[17.0, 10.0]], [[12.0, 6.0]]])  # around it
    rollout = _rollout(still, commanded)
    plain = ApproachCost(weight=1.0, offset_px=4.0)(rollout, goal)
    assert plain[0] == plain[1]  # both reach the push point: session 48's cost ties them
    cost = ApproachCost(weight=1.0, offset_px=4.0, front_weight=2.0)(rollout, goal)
    assert cost[1] < cost[0]
    expected = 2.0 * front_incursion(commanded, goal.designated_pixels, goal.goal_pixels, 4.0, 4.0)
    torch.testing.assert_close(cost - plain, expected)
    # the radius defaults to offset_px and can be set apart from it
    assert ApproachCost(offset_px=3.0).front_radius_px == 3.0
    assert ApproachCost(offset_px=3.0, front_radius_px=5.0).front_radius_px == 5.0
    # the front term alone (weight 0) still charges
    alone = ApproachCost(weight=0.0, front_weight=1.0)(rollout, goal)
    torch.testing.assert_close(alone - PixelDistanceCost()(rollout, goal), expected / 2.0)


def _rollout(pixels: torch.Tensor, commanded: torch.Tensor | None) -> Rollout:
    """A rollout whose designated pixel sits at ``pixels [M, H, 2]`` (one view, one pixel)."""
    m, h = pixels.shape[:2]
    pd = points_to_distributions(pixels.reshape(m * h, 1, 2), 24, 32, sigma=1.0).reshape(m, h, 1, 1, 24, 32)
    extras = {} if commanded is None else {"commanded_pixels": commanded}
    return Rollout(actions=torch.zeros(m, h, 2), pixel_distributions=pd, extras=extras)


def test_it_breaks_the_tie_of_a_flat_base_cost_and_leaves_a_predicted_push_first():
    goal = Goal(goal_pixels=torch.tensor([[[12.0, 20.0]]]), designated_pixels=torch.tensor([[[12.0, 10.0]]]))
    still = torch.tensor([12.0, 10.0]).expand(3, 4, 2).clone()  # the model moves the pixel in no sample
    commanded = torch.zeros(3, 4, 1, 2)
    commanded[0] = torch.tensor([2.0, 2.0])  # far from the block
    commanded[1] = torch.tensor([12.0, 6.0])  # behind it, on the goal line
    commanded[2] = torch.tensor([12.0, 14.0])  # on its goal side
    flat = _rollout(still, commanded)
    base = PixelDistanceCost()(flat, goal)
    assert torch.allclose(base, base[0].expand(3))  # a tie
    cost = ApproachCost(weight=1.0, offset_px=4.0)(flat, goal)
    assert cost[1] < cost[2] < cost[0]
    torch.testing.assert_close(cost - base, push_point_distance(commanded, goal.designated_pixels, goal.goal_pixels, 4.0))
    # a sample the model predicts to push the pixel 4 px toward the goal beats the best approach
    pushed = still.clone()
    pushed[0, 1:, 1] = torch.tensor([11.0, 12.0, 14.0])
    cost = ApproachCost(weight=1.0, offset_px=4.0)(_rollout(pushed, commanded), goal)
    assert cost.argmin().item() == 0
    # weight 0: the base cost exactly, extras or not
    torch.testing.assert_close(ApproachCost(weight=0.0)(_rollout(pushed, None), goal), PixelDistanceCost()(_rollout(pushed, None), goal))


def test_the_pull_fades_out_near_the_goal():
    # the pixel 2 px from its goal (10, 12): with fade_px 4 its pull counts half
    designated, goal = torch.tensor([[[10.0, 10.0]]]), torch.tensor([[[10.0, 12.0]]])
    path = torch.tensor([[[[10.0, 30.0]]]])  # one sample, one step, 24 px from the push point (10, 6)
    full = push_point_distance(path, designated, goal, offset_px=4.0)
    assert full.item() == pytest.approx(24.0)
    assert push_point_distance(path, designated, goal, offset_px=4.0, fade_px=4.0).item() == pytest.approx(12.0)
    assert push_point_distance(path, designated, goal, offset_px=4.0, fade_px=2.0).item() == pytest.approx(24.0)  # at the edge: full
    assert push_point_distance(path, goal, goal, offset_px=4.0, fade_px=4.0).item() == 0.0  # at the goal: no pull
    # per pixel: a far pixel keeps its pull beside a near one
    two_d = torch.tensor([[[10.0, 10.0], [30.0, 10.0]]])
    two_g = torch.tensor([[[10.0, 12.0], [30.0, 40.0]]])
    both = push_point_distance(torch.tensor([[[[20.0, 10.0]]]]), two_d, two_g, offset_px=0.0, fade_px=4.0)
    assert both.item() == pytest.approx((10.0 * 0.5 + 10.0) / 2)
    # through the cost: the fade changes only the pull
    rollout = _rollout(torch.tensor([10.0, 10.0]).expand(1, 1, 2).clone(), path)
    g = Goal(goal_pixels=goal, designated_pixels=designated)
    plain = ApproachCost(offset_px=4.0)(rollout, g)
    faded = ApproachCost(offset_px=4.0, fade_px=4.0)(rollout, g)
    torch.testing.assert_close(plain - faded, torch.tensor([12.0]))


def test_the_terms_it_reports_sum_to_its_cost():
    goal = Goal(goal_pixels=torch.tensor([[[12.0, 20.0]]]), designated_pixels=torch.tensor([[[12.0, 10.0]]]))
    predicted = torch.tensor([12.0, 10.0]).expand(2, 3, 2).clone()
    predicted[1, -1] = torch.tensor([12.0, 12.0])  # sample 1 predicts a 2 px push
    commanded = torch.zeros(2, 3, 1, 2)
    commanded[0] = torch.tensor([[[12.0, 6.0]], [[12.0, 11.0]], [[12.0, 26.0]]])  # through the push point and 2 px past the stop line
    commanded[1] = torch.tensor([[[30.0, 30.0]], [[30.0, 30.0]], [[12.0, 13.0]]])
    rollout = _rollout(predicted, commanded)
    cost = ApproachCost(weight=0.5, offset_px=4.0, overshoot_weight=2.0, front_weight=1.0, front_radius_px=10.0)
    total = cost(rollout, goal)
    assert sorted(cost.last_terms) == ["base", "front", "overshoot", "pull"]
    torch.testing.assert_close(sum(cost.last_terms.values()), total)
    torch.testing.assert_close(cost.last_terms["base"], PixelDistanceCost()(rollout, goal))
    torch.testing.assert_close(cost.last_terms["overshoot"], 2.0 * overshoot_distance(commanded, goal.designated_pixels, goal.goal_pixels, 4.0))
    # the terms whose weight is 0 are not reported; a second call replaces the first's
    plain = ApproachCost(weight=0.0)
    plain(rollout, goal)
    assert sorted(plain.last_terms) == ["base"]
    cost(_rollout(predicted[:1], commanded[:1]), goal)
    assert all(v.shape == (1,) for v in cost.last_terms.values())


def test_the_delay_makes_the_quicker_way_to_the_push_point_rank_first():
    # the pixel at (10, 10), its goal at (10, 20): the push point is (10, 6)
    designated, goal = torch.tensor([[[10.0, 10.0]]]), torch.tensor([[[10.0, 20.0]]])
    path = torch.zeros(2, 4, 1, 2)
    path[0] = torch.tensor([[[10.0, 26.0]], [[10.0, 6.0]], [[10.0, 6.0]], [[10.0, 6.0]]])  # there after 2 actions
    path[1] = torch.tensor([[[10.0, 26.0]], [[10.0, 26.0]], [[10.0, 26.0]], [[10.0, 6.0]]])  # there after 4
    torch.testing.assert_close(push_point_distance(path, designated, goal, offset_px=4.0), torch.tensor([0.0, 0.0]))  # a tie
    late = push_point_distance(path, designated, goal, offset_px=4.0, delay_px=1.5)
    torch.testing.assert_close(late, torch.tensor([1.5, 4.5]))  # 1 and 3 actions before the pass
    # the minimum is over the delayed distances: 2 px off at once beats on the point 3 actions later
    near_now = torch.tensor([[[[10.0, 8.0]], [[10.0, 26.0]], [[10.0, 26.0]], [[10.0, 6.0]]]])
    assert push_point_distance(near_now, designated, goal, offset_px=4.0, delay_px=1.0).item() == pytest.approx(2.0)
    # with a fade the delayed distance fades too; through the cost only the pull changes
    faded = push_point_distance(path, designated, torch.tensor([[[10.0, 12.0]]]), offset_px=4.0, fade_px=4.0, delay_px=1.5)
    torch.testing.assert_close(faded, torch.tensor([0.75, 2.25]))
    rollout = _rollout(torch.tensor([10.0, 10.0]).expand(2, 4, 2).clone(), path)
    g = Goal(goal_pixels=goal, designated_pixels=designated)
    plain, delayed = ApproachCost(offset_px=4.0)(rollout, g), ApproachCost(offset_px=4.0, delay_px=1.5)(rollout, g)
    assert plain[0] == plain[1] and delayed[0] < delayed[1]
    torch.testing.assert_close(delayed - plain, torch.tensor([1.5, 4.5]))


def test_the_overshoot_term_ranks_a_push_that_stops_at_the_goal_above_one_that_goes_on():
    goal = Goal(goal_pixels=torch.tensor([[[12.0, 20.0]]]), designated_pixels=torch.tensor([[[12.0, 10.0]]]))
    still = torch.tensor([12.0, 10.0]).expand(2, 3, 2).clone()  # the model predicts no push in either
    commanded = torch.zeros(2, 3, 1, 2)
    commanded[0] = torch.tensor([[[12.0, 6.0]], [[12.0, 11.0]], [[12.0, 16.0]]])  # to the stop line
    commanded[1] = torch.tensor([[[12.0, 6.0]], [[12.0, 14.0]], [[12.0, 24.0]]])  # 8 px past it
    rollout = _rollout(still, commanded)
    plain = ApproachCost(weight=1.0, offset_px=4.0)(rollout, goal)
    assert plain[0] == plain[1]  # both pass the push point: session 48's cost ties them
    cost = ApproachCost(weight=1.0, offset_px=4.0, overshoot_weight=2.0)(rollout, goal)
    torch.testing.assert_close(cost - plain, torch.tensor([0.0, 16.0]))
    # the overshoot term alone (weight 0) still charges, on top of the base cost
    alone = ApproachCost(weight=0.0, overshoot_weight=1.0)(rollout, goal)
    torch.testing.assert_close(alone - PixelDistanceCost()(rollout, goal), torch.tensor([0.0, 8.0]))


def test_bad_settings_and_missing_inputs_are_named():
    goal = Goal(goal_pixels=torch.tensor([[[12.0, 20.0]]]), designated_pixels=torch.tensor([[[12.0, 10.0]]]))
    rollout = _rollout(torch.tensor([12.0, 10.0]).expand(2, 3, 2).clone(), None)
    with pytest.raises(ValueError, match=r"needs rollout.extras\['commanded_pixels'\].*action maps.*got extras \[\]"):
        ApproachCost()(rollout, goal)
    with pytest.raises(ValueError, match="needs goal.designated_pixels"):
        ApproachCost()(_rollout(torch.zeros(2, 3, 2), torch.zeros(2, 3, 1, 2)), Goal(goal_pixels=goal.goal_pixels))
    with pytest.raises(ValueError, match=r"weight must be >= 0; got -1"):
        ApproachCost(weight=-1)
    with pytest.raises(ValueError, match=r"offset_px must be >= 0; got -2"):
        ApproachCost(offset_px=-2)
    with pytest.raises(ValueError, match=r"overshoot_weight must be >= 0; got -0.5"):
        ApproachCost(overshoot_weight=-0.5)
    with pytest.raises(ValueError, match=r"fade_px must be >= 0; got -1"):
        ApproachCost(fade_px=-1)
    with pytest.raises(ValueError, match=r"needs rollout.extras\['commanded_pixels'\]"):
        ApproachCost(weight=0.0, overshoot_weight=1.0)(rollout, goal)
    with pytest.raises(ValueError, match=r"front_weight must be >= 0; got -1"):
        ApproachCost(front_weight=-1)
    with pytest.raises(ValueError, match=r"front_radius_px must be >= 0; got -3"):
        ApproachCost(front_radius_px=-3)
    with pytest.raises(ValueError, match=r"needs rollout.extras\['commanded_pixels'\]"):
        ApproachCost(weight=0.0, front_weight=1.0)(rollout, goal)
    with pytest.raises(ValueError, match=r"delay_px must be >= 0; got -1.0"):
        ApproachCost(delay_px=-1.0)
    with pytest.raises(ValueError, match=r"delay_px must be >= 0; got nan"):
        ApproachCost(delay_px=float("nan"))
    with pytest.raises(ValueError, match="base must be a designated-pixel cost; ImageMSECost scores images only"):
        ApproachCost(base="image_mse")


def test_builds_through_the_registry_around_any_pixel_cost():
    cost = registry.build("costs", {"name": "approach", "base": {"name": "registration", "final_step_weight": 5.0}, "weight": 0.5})
    assert isinstance(cost, ApproachCost) and isinstance(cost.base, RegistrationCost)
    assert (cost.base.final_step_weight, cost.weight, cost.offset_px, cost.overshoot_weight) == (5.0, 0.5, 4.0, 0.0)
    stop = registry.build("costs", {"name": "approach", "overshoot_weight": 2.0, "fade_px": 3.0})
    assert (stop.overshoot_weight, stop.fade_px) == (2.0, 3.0)
    assert isinstance(ApproachCost().base, PixelDistanceCost)


def test_the_action_map_predictor_returns_where_each_sample_commands_the_fingertip():
    """VideoPredictor's ``commanded_pixels``: the current state plus the actions' running sum,
    clipped to the network's workspace, through the calibration: what its action maps draw."""
    from vf_lightning.models.action_maps import commanded_pixels
    from vf_lightning.models.sna import SNAPredictor
    from vf_lightning.planning.predictor import EnsemblePredictor, PlanningContext, VideoPredictor

    torch.manual_seed(0)
    net = SNAPredictor(action_dim=2, ngf=4, num_transformed_images=1, lstm_kernel_size=3, action_map_sigma=1.5,
                       action_map_workspace=[[-0.2, -0.2], [0.2, 0.2]]).eval()
    cams = torch.tensor([[[100.0, 0.0, 32.0, 0.0], [0.0, 100.0, 24.0, 0.0], [0.0, 0.0, 1.0, 1.0]]])  # [V=1, 3, 4]
    states = torch.tensor([[0.0, 0.0, 0.05, 0.0, 0.0], [0.18, 0.01, 0.05, 0.0, 0.0]])  # [Tc=2, S]
    ctx = PlanningContext(images=torch.rand(2, 1, 3, 48, 64), states=states, actions=torch.zeros(1, 2), camera_matrices=cams)
    actions = torch.tensor([[[0.01, 0.0], [0.01, 0.0], [0.01, 0.0]], [[0.0, -0.01], [0.0, -0.01], [0.0, 0.0]]])
    out = VideoPredictor(net).rollout(ctx, actions, torch.full((1, 1, 48, 64), 1 / (48 * 64)))
    got = out.extras["commanded_pixels"]
    assert got.shape == (2, 3, 1, 2)
    # what the network's own maps use for the future steps (the after-action pixel)
    expected = commanded_pixels(states[None].expand(2, -1, -1), torch.cat((torch.zeros(2, 1, 2), actions), 1),
                                cams[None].expand(2, -1, -1, -1), 1, (-0.2, -0.2), (0.2, 0.2))[:, 1:, :, 1]
    torch.testing.assert_close(got, expected)
    # sample 0 runs into the x bound at 0.2 m: the last two steps are the same pixel
    torch.testing.assert_close(got[0, 1], got[0, 2])
    assert not torch.allclose(got[0, 0], got[0, 1])
    # an ensemble keeps the members' common commanded pixels
    both = EnsemblePredictor([VideoPredictor(net), VideoPredictor(net)]).rollout(ctx, actions, torch.full((1, 1, 48, 64), 1 / (48 * 64)))
    torch.testing.assert_close(both.extras["commanded_pixels"], got)
    # with a member that draws no maps there is nothing common to keep, and no error
    plain = SNAPredictor(action_dim=2, ngf=4, num_transformed_images=1, lstm_kernel_size=3).eval()
    mixed = EnsemblePredictor([VideoPredictor(net), VideoPredictor(plain)]).rollout(ctx, actions, torch.full((1, 1, 48, 64), 1 / (48 * 64)))
    assert mixed.extras == {} and mixed.pixel_distributions.shape == (2, 3, 1, 1, 48, 64)


def test_the_overlay_rows_pair_with_push_cpu_rows_of_the_same_tracker():
    """overlays/approach.yaml: the same suite and planner as push_cpu.yaml (+ search_both), each
    row the push_cpu row of its tracker with its cost wrapped."""
    from pathlib import Path

    from vf_lightning.evaluation.benchmark import parse_config

    configs = Path(__file__).resolve().parents[1] / "configs" / "benchmark"
    stack = ["--config", str(configs / "push_cpu.yaml"), "--config", str(configs / "overlays" / "search_both.yaml")]
    base, _ = parse_config(stack)
    cfg, _ = parse_config([*stack, "--config", str(configs / "overlays" / "approach.yaml")])
    assert cfg.suite == base.suite and cfg.planner == base.planner and cfg.registration == base.registration
    plain = {r.name: r for r in base.rows}
    rows = {r.name: r for r in cfg.rows}
    variants = {"_approach": (0.0, 0.0), "_approach_stop": (4.0, 0.0), "_approach_fade": (0.0, 4.0)}  # overshoot, fade
    assert set(rows) == {t + v for t in ("ground_truth", "registration") for v in variants} | {
        "registration_approach_half",
        "propagation_approach",
        "ground_truth_approach_noise_1px",
        "registration_approach_half_plane",
        "ground_truth_approach_front",
        "registration_approach_half_front",
        "ground_truth_approach_delay",
        "registration_approach_half_delay",
        "ground_truth_approach_mean",
        "registration_approach_half_mean",
    }
    for name, like in (("ground_truth_approach_mean", "ground_truth_approach"), ("registration_approach_half_mean", "registration_approach_half")):
        assert rows[name].tracker == rows[like].tracker and rows[name].tracker_options == rows[like].tracker_options
        assert {**rows[name].cost, "base": {k: v for k, v in rows[name].cost["base"].items() if k != "of_mean"}} == rows[like].cost
        assert registry.build("costs", rows[name].cost).base.of_mean is True
    for name, like in (("ground_truth_approach_delay", "ground_truth_approach"), ("registration_approach_half_delay", "registration_approach_half")):
        assert rows[name].tracker == rows[like].tracker and rows[name].tracker_options == rows[like].tracker_options
        assert {k: v for k, v in rows[name].cost.items() if k != "delay_px"} == rows[like].cost
        assert registry.build("costs", rows[name].cost).delay_px == 1.0
    for name, like, front in (("ground_truth_approach_front", "ground_truth_approach", 4.0), ("registration_approach_half_front", "registration_approach_half", 2.0)):
        assert rows[name].tracker == rows[like].tracker and rows[name].tracker_options == rows[like].tracker_options
        assert {k: v for k, v in rows[name].cost.items() if k not in ("front_weight", "front_radius_px")} == rows[like].cost
        built = registry.build("costs", rows[name].cost)
        assert (built.front_weight, built.front_radius_px) == (front, 10.0)
    plane = rows["registration_approach_half_plane"]
    assert plane.tracker == "registration" and plane.tracker_options == {"plane_fusion": True}
    assert plane.cost == rows["registration_approach_half"].cost
    noisy = rows["ground_truth_approach_noise_1px"]
    assert noisy.tracker == "ground_truth" and noisy.tracker_options == {"noise_px": 1.0}
    assert noisy.cost == rows["ground_truth_approach"].cost
    prop = rows["propagation_approach"]
    assert prop.tracker == plain["predictor_propagation"].tracker == "predictor"
    assert prop.cost["base"] == plain["predictor_propagation"].cost and prop.cost["weight"] == 1.0
    half = registry.build("costs", rows["registration_approach_half"].cost)
    assert rows["registration_approach_half"].tracker == plain["registration"].tracker
    assert rows["registration_approach_half"].cost["base"] == plain["registration"].cost
    assert (half.weight, half.offset_px, half.overshoot_weight, half.fade_px) == (0.5, 4.0, 0.0, 0.0)
    for ref, tracker in (("ground_truth_registration", "ground_truth"), ("registration", "registration")):
        for suffix, (overshoot, fade) in variants.items():
            row = rows[tracker + suffix]
            assert row.tracker == plain[ref].tracker and row.cost["base"] == plain[ref].cost
            cost = registry.build("costs", row.cost)
            assert isinstance(cost, ApproachCost)
            assert (cost.weight, cost.offset_px, cost.overshoot_weight, cost.fade_px) == (1.0, 4.0, overshoot, fade)


def test_half_the_weight_on_the_registration_base_is_the_ground_truth_rows_balance():
    """With two views the registration base (lambdas normalised over views, sources and pixels)
    is half the pixel-distance base (weight 1 per view) for the same pixels, while the pull is a
    mean over views in both: so ``registration`` at weight 0.5 ranks samples as
    ``pixel_distance`` at weight 1 (configs/benchmark/overlays/approach.yaml's
    ``registration_approach_half``); at weight 1 it does not."""
    g = torch.Generator().manual_seed(0)
    m, h = 6, 3
    pixels = torch.rand(m, h, 2, 2, generator=g) * torch.tensor([24.0, 32.0])  # [M, H, V=2, 2]
    pd = points_to_distributions(pixels.reshape(m * h * 2, 1, 2), 24, 32, sigma=1.0).reshape(m, h, 2, 1, 24, 32)
    commanded = torch.rand(m, h, 2, 2, generator=g) * torch.tensor([24.0, 32.0])
    rollout = Rollout(actions=torch.zeros(m, h, 2), pixel_distributions=pd, extras={"commanded_pixels": commanded})
    now, target = torch.tensor([[[12.0, 10.0]], [[11.0, 14.0]]]), torch.tensor([[[12.0, 22.0]], [[9.0, 25.0]]])
    truth = Goal(designated_pixels=now, goal_pixels=target)
    tracked = Goal(designated_pixels=now, goal_pixels=target, pixel_weights=torch.ones(2, 1))  # one source per view
    base = {"name": "pixel_distance", "final_step_weight": 10.0}
    reg = {"name": "registration", "final_step_weight": 10.0}
    torch.testing.assert_close(RegistrationCost()(rollout, tracked), PixelDistanceCost()(rollout, truth) / 2)
    gt = ApproachCost(base=base, weight=1.0)(rollout, truth)
    torch.testing.assert_close(ApproachCost(base=reg, weight=0.5)(rollout, tracked), gt / 2)
    full = ApproachCost(base=reg, weight=1.0)(rollout, tracked)
    assert not torch.allclose(full, gt / 2)
