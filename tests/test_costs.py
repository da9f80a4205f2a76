"""Costs: each minimal at the goal, ranks a better hand-made rollout above a worse one."""

from __future__ import annotations

import pytest
import torch

from vf_lightning import registry
from vf_lightning.base import Goal, Rollout
from vf_lightning.planning.costs import (
    ImageMSECost,
    PixelDistanceCost,
    RegistrationCost,
    distance_quantile,
    expected_distance,
)
from vf_lightning.planning.pixels import distribution_mean, points_to_distributions

H, W = 48, 64


def trajectories(*paths: list[tuple[float, float]], sigma: float = 1.0) -> torch.Tensor:
    """``[M, T, V=1, P=1, H, W]`` distributions following the given (row, col) paths."""
    pts = torch.tensor(paths, dtype=torch.float32)  # [M, T, 2]
    return points_to_distributions(pts, H, W, sigma)[:, :, None, None]


def test_points_to_distributions_are_normalised_and_centred():
    pts = torch.tensor([[10.3, 20.7], [0.0, 63.0], [47.0, 0.5]])
    for sigma in (0.0, 1.5):
        d = points_to_distributions(pts, H, W, sigma)
        assert torch.allclose(d.sum((-2, -1)), torch.ones(3))
    assert torch.allclose(distribution_mean(points_to_distributions(pts, H, W)), pts, atol=1e-5)
    with pytest.raises(ValueError, match=r"\(row, col\); got shape \(3,\)"):
        points_to_distributions(torch.zeros(3), H, W)


def test_expected_distance_of_a_point_mass_is_euclidean():
    d = points_to_distributions(torch.tensor([[[3.0, 4.0]]]), H, W)  # [V=1, P=1, H, W]
    assert torch.allclose(expected_distance(d, torch.zeros(1, 1, 2)), torch.tensor([[5.0]]))


def test_pixel_distance_minimal_at_goal_and_ranks_rollouts():
    goal = Goal(goal_pixels=torch.tensor([[[30.0, 50.0]]]))
    at_goal = [(30.0, 50.0)] * 4
    better = [(20, 30), (24, 38), (28, 45), (30, 49)]
    worse = [(20, 30), (19, 28), (18, 26), (17, 24)]
    pd = trajectories(at_goal, better, worse)
    cost = PixelDistanceCost()
    c = cost(Rollout(actions=torch.zeros(3, 4, 2), pixel_distributions=pd), goal)
    assert c[0] < c[1] < c[2]
    assert c.shape == (3,)
    # final-step weight: two rollouts with the same path sum but different end points
    early = trajectories([(30, 50), (30, 50), (30, 50), (30, 40)], sigma=0.0)
    late = trajectories([(30, 40), (30, 50), (30, 50), (30, 50)], sigma=0.0)
    both = torch.cat([early, late])
    c2 = cost(Rollout(torch.zeros(2, 4, 2), pixel_distributions=both), goal)
    assert torch.allclose(c2, torch.tensor([100.0, 10.0]))
    c3 = PixelDistanceCost(final_step_weight=1.0)(Rollout(torch.zeros(2, 4, 2), pixel_distributions=both), goal)
    assert torch.allclose(c3, torch.tensor([10.0, 10.0]))


def test_distance_quantile_is_exact_for_a_point_mass_and_ignores_a_smeared_minority():
    goal = torch.tensor([[[30.0, 50.0]]])
    point = points_to_distributions(torch.tensor([[[33.0, 54.0]]]), H, W)  # 5 px from the goal
    for q in (0.1, 0.5, 0.9, 1.0):
        assert torch.allclose(distance_quantile(point, goal, q), torch.tensor([[5.0]]))
    # 70 % of the mass stays 20 px away, 30 % is smeared onto the goal: the expectation falls
    # by 30 %, the median does not move; the 0.2 quantile sees the smeared part
    stay = points_to_distributions(torch.tensor([[[30.0, 30.0]]]), H, W)
    mixed = 0.7 * stay + 0.3 * points_to_distributions(goal, H, W)
    assert torch.allclose(expected_distance(mixed, goal), torch.tensor([[14.0]]), atol=1e-4)
    assert torch.allclose(distance_quantile(mixed, goal, 0.5), torch.tensor([[20.0]]))
    assert torch.allclose(distance_quantile(mixed, goal, 0.2), torch.tensor([[0.0]]))
    # batched maps (leading [M, T] dims) agree with one map at a time
    batch = torch.stack([torch.stack([point, mixed]), torch.stack([mixed, stay])])  # [2, 2, 1, 1, H, W]
    out = distance_quantile(batch, goal, 0.5)
    assert out.shape == (2, 2, 1, 1)
    assert torch.allclose(out.flatten(), torch.tensor([5.0, 20.0, 20.0, 20.0]))
    with pytest.raises(ValueError, match="quantile must be in"):
        distance_quantile(point, goal, 0.0)


def test_quantile_costs_rank_a_full_push_above_a_smear_the_expectation_prefers():
    goal = Goal(goal_pixels=torch.tensor([[[30.0, 50.0]]]))
    start = points_to_distributions(torch.tensor([[[30.0, 30.0]]]), H, W)[None]  # [T=1, V, P, H, W]
    half_way = points_to_distributions(torch.tensor([[[30.0, 36.0]]]), H, W)[None]  # all of it 6 px closer
    smear = 0.6 * start + 0.4 * points_to_distributions(torch.tensor([[[30.0, 50.0]]]), H, W)[None]  # 40 % at the goal
    pd = torch.stack([half_way, smear])  # [M=2, T=1, V, P, H, W]
    rollout = Rollout(actions=torch.zeros(2, 1, 2), pixel_distributions=pd)
    expected = PixelDistanceCost(final_step_weight=1.0)(rollout, goal)
    median = PixelDistanceCost(final_step_weight=1.0, quantile=0.5)(rollout, goal)
    assert torch.allclose(expected, torch.tensor([14.0, 12.0]), atol=1e-4)  # the paper's cost prefers the smear
    assert torch.allclose(median, torch.tensor([14.0, 20.0]))  # the median prefers the push
    lam = torch.ones(1, 2)
    reg = RegistrationCost(final_step_weight=1.0, quantile=0.5)(
        Rollout(actions=torch.zeros(2, 1, 2), pixel_distributions=pd.repeat(1, 1, 1, 2, 1, 1)), Goal(goal_pixels=goal.goal_pixels, pixel_weights=lam)
    )
    assert torch.allclose(reg, median)
    for cls in (PixelDistanceCost, RegistrationCost):
        with pytest.raises(ValueError, match=r"quantile must be in \(0, 1\] or null.*got 1.5"):
            cls(quantile=1.5)
    assert registry.build("costs", {"name": "pixel_distance", "quantile": 0.5}).quantile == 0.5


def test_pixel_distance_multi_pixel_multi_view_with_weights():
    goal_pixels = torch.tensor([[[10.0, 10.0], [40.0, 60.0]], [[5.0, 5.0], [20.0, 20.0]]])  # [V=2, P=2, 2]
    at_goal = points_to_distributions(goal_pixels, H, W)[None, None]  # [1, 1, 2, 2, H, W]
    off = points_to_distributions(goal_pixels + torch.tensor([[[0.0, 3.0], [0.0, 0.0]], [[0.0, 0.0], [4.0, 0.0]]]), H, W)[None, None]
    pd = torch.cat([at_goal, off])
    weights = torch.tensor([[1.0, 0.0], [0.0, 2.0]])
    c = PixelDistanceCost(final_step_weight=1.0)(Rollout(torch.zeros(2, 1, 2), pixel_distributions=pd), Goal(goal_pixels=goal_pixels, pixel_weights=weights))
    assert torch.allclose(c, torch.tensor([0.0, 3.0 * 1.0 + 4.0 * 2.0]), atol=1e-5)
    with pytest.raises(ValueError, match=r"pixel_weights must be \[V, P\] = \[2, 2\]; got \(2,\)"):
        PixelDistanceCost()(Rollout(torch.zeros(2, 1, 2), pixel_distributions=pd), Goal(goal_pixels=goal_pixels, pixel_weights=torch.ones(2)))


def test_pixel_distance_errors_name_what_is_missing():
    cost = PixelDistanceCost()
    with pytest.raises(ValueError, match="pixel_distributions"):
        cost(Rollout(torch.zeros(1, 2, 2)), Goal(goal_pixels=torch.zeros(1, 1, 2)))
    with pytest.raises(ValueError, match=r"goal_pixels must be \[V=1, P=1, 2\]"):
        cost(Rollout(torch.zeros(1, 2, 2), pixel_distributions=trajectories([(1, 1), (2, 2)])), Goal(goal_pixels=torch.zeros(2, 1, 2)))
    with pytest.raises(ValueError, match="final_step_weight must be >= 0; got -1"):
        PixelDistanceCost(final_step_weight=-1)


def test_registration_cost_minimal_at_goal_ranks_and_trusts_the_good_registration():
    goal = torch.tensor([[[30.0, 50.0]]])  # [V=1, P=1, 2]
    # S=2 estimates per pixel (registered to start / to goal), source-major on the pixel axis
    def rollout(start_path, goal_path):
        a = trajectories(start_path)[:, :, :, 0]  # [M, T, V, H, W]
        b = trajectories(goal_path)[:, :, :, 0]
        return torch.stack([a, b], 3)  # [M, T, V, 2, H, W]

    at = [(30.0, 50.0)] * 3
    good = [(25, 40), (28, 46), (30, 49)]
    bad = [(25, 40), (22, 34), (20, 30)]
    pd = torch.cat([rollout(at, at), rollout(good, good), rollout(bad, bad)])
    cost = RegistrationCost()
    lam = 1.0 / torch.tensor([[0.05, 0.5]])  # inverse photometric errors (eq. 4, unnormalised)
    c = cost(Rollout(torch.zeros(3, 3, 2), pixel_distributions=pd), Goal(goal_pixels=goal, pixel_weights=lam))
    assert c[0] < c[1] < c[2]
    # exactly c = sum_i lambda_i c_i, lambda normalised to 1 (10/11, 1/11), c_i = sum_t w_t E||d - g||
    w_t = torch.tensor([1.0, 1.0, 10.0])
    each = expected_distance(pd, goal.repeat(1, 2, 1))  # [M, T, V, S]
    assert torch.allclose(c, torch.einsum("mtvs,t,vs->m", each, w_t, torch.tensor([[10 / 11, 1 / 11]])), rtol=1e-6)
    # point masses on whole pixels, distances by hand: start-registered (3, 2, 5) px, goal-registered (10, 10, 0) px
    exact = torch.stack([trajectories([(30, 47), (30, 48), (34, 53)], sigma=0.0)[:, :, :, 0],
                         trajectories([(30, 40), (36, 58), (30, 50)], sigma=0.0)[:, :, :, 0]], 3)
    c_exact = cost(Rollout(torch.zeros(1, 3, 2), pixel_distributions=exact), Goal(goal_pixels=goal, pixel_weights=torch.tensor([[20.0, 2.0]])))
    assert torch.allclose(c_exact, torch.tensor([10 / 11 * (3 + 2 + 10 * 5) + 1 / 11 * (10 + 10 + 10 * 0)]), rtol=1e-6)
    # the start-registered estimate says "good", the goal-registered one says "bad": the cost follows the low-error one
    mixed = torch.cat([rollout(good, bad), rollout(bad, good)])
    c2 = cost(Rollout(torch.zeros(2, 3, 2), pixel_distributions=mixed), Goal(goal_pixels=goal, pixel_weights=lam))
    assert c2[0] < c2[1]
    # raw (unnormalised) lambdas give the same cost
    c3 = cost(Rollout(torch.zeros(2, 3, 2), pixel_distributions=mixed), Goal(goal_pixels=goal, pixel_weights=lam * 7))
    assert torch.allclose(c2, c3)
    with pytest.raises(ValueError, match="registration lambdas"):
        cost(Rollout(torch.zeros(2, 3, 2), pixel_distributions=mixed), Goal(goal_pixels=goal))
    with pytest.raises(ValueError, match=r"pixel_weights must be \[V=1, S\*P=2\]"):
        cost(Rollout(torch.zeros(2, 3, 2), pixel_distributions=mixed), Goal(goal_pixels=goal, pixel_weights=torch.ones(1, 3)))


def test_registration_cost_gives_each_sources_estimate_of_pixel_p_the_goal_of_pixel_p():
    """V=1, P=2 designated pixels with different goals, S=2 sources: entry s * P + p of the
    pixel axis is source s's estimate of pixel p (source-major) and is scored against goal p;
    c = sum_i lambda_i c_i with lambda normalised over all entries. Point masses, hand distances."""
    goals = torch.tensor([[[30.0, 50.0], [10.0, 10.0]]])  # [V=1, P=2, 2]
    paths = [  # (entry, path over T=2, its distances to its own goal by hand)
        [(30, 47), (30, 50)],  # s=0, p=0: 3, 0
        [(13, 14), (10, 12)],  # s=0, p=1: 5, 2
        [(36, 58), (30, 49)],  # s=1, p=0: 10, 1
        [(10, 10), (10, 17)],  # s=1, p=1: 0, 7
    ]
    pd = torch.cat([trajectories(path, sigma=0.0) for path in paths], dim=3)  # [M=1, T=2, V=1, S*P=4, H, W]
    lam = torch.tensor([[4.0, 3.0, 2.0, 1.0]])  # raw: normalised to 0.4, 0.3, 0.2, 0.1
    c = RegistrationCost()(Rollout(torch.zeros(1, 2, 2), pixel_distributions=pd), Goal(goal_pixels=goals, pixel_weights=lam))
    expected = 0.4 * (3 + 10 * 0) + 0.3 * (5 + 10 * 2) + 0.2 * (10 + 10 * 1) + 0.1 * (0 + 10 * 7)  # final_step_weight 10
    assert torch.allclose(c, torch.tensor([expected]), rtol=1e-6), (c, expected)


def test_image_mse_minimal_at_goal_image_and_ranks():
    g = torch.Generator().manual_seed(0)
    goal_img = torch.rand(1, 3, H, W, generator=g)
    start = torch.rand(1, 3, H, W, generator=g)
    alphas = torch.linspace(0, 1, 4)
    toward = torch.stack([(1 - a) * start + a * goal_img for a in alphas])  # [T, V, C, H, W]
    away = torch.stack([start for _ in alphas])
    imgs = torch.stack([goal_img.expand(4, 1, 3, H, W), toward, away])  # [M=3, T, V, C, H, W]
    c = ImageMSECost()(Rollout(torch.zeros(3, 4, 2), images=imgs), Goal(goal_images=goal_img))
    assert c[0] == 0 and c[0] < c[1] < c[2]
    with pytest.raises(ValueError, match="must match"):
        ImageMSECost()(Rollout(torch.zeros(3, 4, 2), images=imgs), Goal(goal_images=goal_img[:, :1]))


def test_image_mse_to_the_nearest_example_is_minimal_at_any_example():
    g = torch.Generator().manual_seed(1)
    examples = torch.rand(3, 1, 3, H, W, generator=g)  # [K, V, C, H, W]
    other = torch.rand(1, 3, H, W, generator=g)
    half = 0.5 * examples[2] + 0.5 * other
    imgs = torch.stack([x.expand(4, 1, 3, H, W) for x in (examples[0], examples[2], half, other)])  # [M=4, T, ...]
    cost = ImageMSECost(reference="nearest_example")
    c = cost(Rollout(torch.zeros(4, 4, 2), images=imgs), Goal(goal_examples=examples))
    assert c[0] == 0 and c[1] == 0 and 0 < c[2] < c[3]
    # the goal image alone would score the second example as far as a random image
    c_goal = ImageMSECost()(Rollout(torch.zeros(4, 4, 2), images=imgs), Goal(goal_images=examples[0]))
    assert c_goal[0] == 0 and c_goal[1] > c_goal[2]
    with pytest.raises(ValueError, match="goal_examples"):
        cost(Rollout(torch.zeros(4, 4, 2), images=imgs), Goal(goal_images=examples[0]))
    with pytest.raises(ValueError, match="must match"):
        cost(Rollout(torch.zeros(4, 4, 2), images=imgs), Goal(goal_examples=examples[:, :, :1]))
    with pytest.raises(ValueError, match="reference must be"):
        ImageMSECost(reference="closest")


def test_costs_load_through_the_registry():
    pixel = registry.build("costs", {"name": "pixel_distance", "final_step_weight": 5.0})
    assert isinstance(pixel, PixelDistanceCost) and pixel.final_step_weight == 5.0
    assert isinstance(registry.build("costs", "registration"), RegistrationCost)
    assert isinstance(registry.build("costs", {"class_path": "vf_lightning.planning.costs.ImageMSECost"}), ImageMSECost)


def test_image_mse_rejects_a_quantile_it_would_ignore():
    with pytest.raises(ValueError, match=r"ImageMSECost: quantile=0.5 is not supported .*expected null"):
        ImageMSECost(quantile=0.5)
    with pytest.raises(ValueError, match=r"quantile=0.5"):
        registry.build("costs", {"name": "image_mse", "quantile": 0.5})
    assert ImageMSECost(quantile=None).reference == "goal_image"


def test_costs_say_whether_they_read_designated_pixels():
    from vf_lightning.planning.classifier_cost import ClassifierCost
    from vf_lightning.planning.costs import uses_designated_pixels
    from vf_lightning.planning.latent_cost import LatentDistanceCost

    assert ImageMSECost.uses_designated_pixels is False
    assert ClassifierCost.uses_designated_pixels is False
    assert LatentDistanceCost.uses_designated_pixels is False
    assert PixelDistanceCost.uses_designated_pixels is True and RegistrationCost.uses_designated_pixels is True
    assert not uses_designated_pixels(ImageMSECost()) and uses_designated_pixels(PixelDistanceCost())
    assert uses_designated_pixels(lambda rollout, goal: None)  # a cost that does not say: pixels assumed


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_registration_cost_rejects_non_finite_lambdas(bad):
    goal = torch.tensor([[[30.0, 50.0]]])
    pd = trajectories([(30.0, 50.0)] * 2).repeat(1, 1, 1, 2, 1, 1)  # [M=1, T=2, V=1, S*P=2, H, W]
    lam = torch.tensor([[1.0, bad]])
    with pytest.raises(ValueError, match=rf"RegistrationCost: registration weights must be finite; got \[\[1.0, {bad}\]\]"):
        RegistrationCost()(Rollout(torch.zeros(1, 2, 2), pixel_distributions=pd), Goal(goal_pixels=goal, pixel_weights=lam))
