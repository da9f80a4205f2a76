"""Example cost plugin: expected L1 distance of designated-pixel distributions to goals."""

from __future__ import annotations

import torch

from vf_lightning.base import Cost, Goal, Rollout

__all__ = ["ExpectedL1PixelCost"]


class ExpectedL1PixelCost(Cost):
    """Sum over steps of E[|row - goal_row| + |col - goal_col|] under each pixel distribution.

    Args:
        final_step_weight: weight of the last predicted step relative to the others.
    """

    def __init__(self, final_step_weight: float = 10.0) -> None:
        if final_step_weight < 0:
            raise ValueError(f"final_step_weight must be >= 0, got {final_step_weight!r}")
        self.final_step_weight = float(final_step_weight)

    def __call__(self, rollout: Rollout, goal: Goal) -> torch.Tensor:
        if rollout.pixel_distributions is None or goal.goal_pixels is None:
            raise ValueError("pixel_l1 needs rollout.pixel_distributions and goal.goal_pixels")
        dist = rollout.pixel_distributions  # [M, H, V, P, Hh, Ww]
        hh, ww = dist.shape[-2:]
        rows = torch.arange(hh, dtype=dist.dtype, device=dist.device).view(hh, 1)
        cols = torch.arange(ww, dtype=dist.dtype, device=dist.device).view(1, ww)
        goal_pixels = goal.goal_pixels.to(dist)  # [V, P, 2]
        d_row = (rows - goal_pixels[..., 0, None, None]).abs()  # [V, P, Hh, 1]
        d_col = (cols - goal_pixels[..., 1, None, None]).abs()  # [V, P, 1, Ww]
        expected = (dist * (d_row + d_col)).sum(dim=(-2, -1))  # [M, H, V, P]
        weights = torch.ones(expected.shape[1], dtype=dist.dtype, device=dist.device)
        weights[-1] = self.final_step_weight
        per_pixel = (expected * weights.view(1, -1, 1, 1)).sum(dim=1)  # [M, V, P]
        if goal.pixel_weights is not None:
            per_pixel = per_pixel * goal.pixel_weights.to(dist)
        return per_pixel.sum(dim=(-2, -1))
