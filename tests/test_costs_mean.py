"""PixelDistanceCost / RegistrationCost ``of_mean``: the distance of each map's mean, blind to its spread."""

from __future__ import annotations

import pytest
import torch

from vf_lightning.base import Goal, Rollout
from vf_lightning.planning.costs import (
    PixelDistanceCost,
    RegistrationCost,
    expected_distance,
    mean_distance,
)


def _maps(points_and_mass: list[list[tuple[int, int, float]]], h: int = 12, w: int = 16) -> torch.Tensor:
    """``[M, H=1, V=1, P=1, h, w]`` maps, each the given (row, col, mass) points."""
    out = torch.zeros(len(points_and_mass), 1, 1, 1, h, w)
    for m, points in enumerate(points_and_mass):
        for r, c, mass in points:
            out[m, 0, 0, 0, r, c] = mass
    return out


def test_the_mean_distance_ignores_the_spread_that_the_expected_distance_charges():
    goal = torch.tensor([[[5.0, 10.0]]])
    sharp = [(5, 4, 1.0)]  # 6 px from the goal
    blurred = [(2, 4, 0.5), (8, 4, 0.5)]  # the same mean, half the mass 3 px above, half below
    maps = _maps([sharp, blurred])
    torch.testing.assert_close(mean_distance(maps, goal).flatten(), torch.tensor([6.0, 6.0]))
    expected = expected_distance(maps, goal).flatten()
    assert expected[0].item() == pytest.approx(6.0) and expected[1].item() == pytest.approx((9.0 + 36.0) ** 0.5)
    assert bool((mean_distance(maps, goal) <= expected_distance(maps, goal) + 1e-6).all())  # Jensen
    g = Goal(goal_pixels=goal)
    rollout = Rollout(actions=torch.zeros(2, 1, 2), pixel_distributions=maps)
    plain, of_mean = PixelDistanceCost(final_step_weight=1.0)(rollout, g), PixelDistanceCost(final_step_weight=1.0, of_mean=True)(rollout, g)
    assert plain[1] > plain[0] and of_mean[0] == of_mean[1]
    # the registration cost takes the same option, per source
    reg = RegistrationCost(final_step_weight=1.0, of_mean=True)(rollout, Goal(goal_pixels=goal, pixel_weights=torch.ones(1, 1)))
    torch.testing.assert_close(reg, of_mean)


def test_bad_of_mean_settings_are_named():
    with pytest.raises(ValueError, match="PixelDistanceCost: of_mean scores each map's mean, so quantile must be null; got quantile 0.5"):
        PixelDistanceCost(quantile=0.5, of_mean=True)
    with pytest.raises(ValueError, match="RegistrationCost: of_mean must be true or false; got 'yes'"):
        RegistrationCost(of_mean="yes")
    with pytest.raises(ValueError, match=r"goal_pixels must be \[V=1, P=1, 2\]"):
        mean_distance(_maps([[(1, 1, 1.0)]]), torch.zeros(2, 1, 2))
