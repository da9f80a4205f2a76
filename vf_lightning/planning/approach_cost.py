"""A pixel cost plus a pull of the commanded gripper toward the side of the block it must push.

Why (``benchmarks/planning_results.md``, sessions 18 and 35): with a learned predictor, in
37-55 % of the push suite's replans no sampled action sequence is predicted to move the
designated pixel, so every sample costs the same and CEM's plan wanders; with the same samples
the simulator as the model leaves only 8 of 50 tasks untouched. The tie needs no model to break:
the robot knows where each sample sends its fingertip (its state and the calibrated cameras,
what the action maps already draw: ``rollout.extras["commanded_pixels"]``), and the tracker says
where the designated pixel is now. The block moves toward its goal only when pushed from the
side away from the goal, so a sample that brings the fingertip to that side is the better of
two samples that the model says leave the block where it is.

``c = base(rollout, goal) + weight * mean_{v,p} min_t || f_t^v - (d_{v,p} - offset_px * u_{v,p}) ||``
``      + overshoot_weight * mean_{v,p} max_t max(0, (f_t^v - (g_{v,p} - offset_px * u_{v,p})) . u_{v,p})``

(with ``fade_px`` each pixel's first term is scaled by ``min(1, ||d - g|| / fade_px)``), with
``f_t^v`` the commanded fingertip pixel after action ``t`` in view ``v``, ``d`` the
designated pixel now (``goal.designated_pixels``), ``u`` the unit vector from ``d`` to its goal
pixel ``g``: the push point sits ``offset_px`` behind the block on the goal line. The minimum
over the horizon counts the closest pass; the base cost (``pixel_distance`` or ``registration``)
still decides among samples the model predicts to push. The optional second term charges a
fingertip that goes past the stop line, ``offset_px`` short of the goal: pushed that far the
block reaches its goal, and further it overshoots. In session 49's replays, in each of the 5
push tasks (of 20) that the approach row failed with ground-truth tracking the block went past
its goal (task 1's, replayed with the rest action after the push, slides 20 cm on as the
gripper stops: ``benchmarks/push_slide.py``); from there the push point was at or beyond
the workspace edge, or the return push overshot too. In two of them the block had been
inside the success radius, and the fingertip, drawn to a push point whose direction is noise
near the goal, pushed it out again: ``fade_px`` lets the pull fade out near the goal.

``+ front_weight * mean_{v,p} max_{t <= t*} (1 + cos a_t) / 2 * max(0, r - ||f_t^v - d_{v,p}||)``

charges the way to the push point (``t*``: the step of the closest pass) for going through the
block instead of around it: ``r`` is ``front_radius_px`` and ``a_t`` the angle at ``d`` between
the fingertip and the goal direction, so an incursion on the goal side counts fully, one from
the side half and one from behind not at all. In session 51's replays of seed 3's
registration row with this cost (``benchmarks/push_sides.py``), 15 of the 18 replanning
windows that moved a block more than 1 cm away from its goal began with the gripper on the
block's goal side, against 8 of the 47 that moved it toward: the wrong-way moves are pushes
from the front by a fingertip carried past the block (or started there) and drawn back to
the push point through it, not slides, and the model predicted too little of them for the
base cost to stop them. Not in the paper: options for predictors whose costs are flat, off
unless a row names them.
"""

from __future__ import annotations

from typing import Any, ClassVar

import torch

from vf_lightning.base import Cost, Goal, Rollout

__all__ = ["ApproachCost", "front_incursion", "overshoot_distance", "push_point_distance"]


def _push_lines(
    commanded_pixels: torch.Tensor,
    designated_pixels: torch.Tensor,
    goal_pixels: torch.Tensor,
    pixel_weights: torch.Tensor | None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(now [V, P, 2], unit [V, P, 2], distance [V, P])``: where each designated pixel is now
    (its sources' weighted mean), the unit vector from there to its goal (zero at the goal) and
    the distance to it. Checks shapes."""
    if commanded_pixels.dim() != 4 or commanded_pixels.shape[-1] != 2:
        raise ValueError(f"commanded_pixels must be [M, H, V, 2]; got {tuple(commanded_pixels.shape)}")
    v = commanded_pixels.shape[2]
    if goal_pixels.dim() != 3 or goal_pixels.shape[0] != v or goal_pixels.shape[-1] != 2:
        raise ValueError(f"goal.goal_pixels must be [V={v}, P, 2]; got {tuple(goal_pixels.shape)}")
    p = goal_pixels.shape[1]
    if designated_pixels.dim() != 3 or designated_pixels.shape[0] != v or designated_pixels.shape[1] % p:
        raise ValueError(
            f"goal.designated_pixels must be [V={v}, S*P, 2] with P={p} goal pixels; got {tuple(designated_pixels.shape)}"
        )
    s = designated_pixels.shape[1] // p
    d = designated_pixels.float().reshape(v, s, p, 2)
    if pixel_weights is None:
        w = torch.ones(v, s, p, dtype=d.dtype, device=d.device)
    else:
        w = pixel_weights.to(d).reshape(v, s, p)
    w = w / w.sum(1, keepdim=True).clamp_min(1e-12)  # over the sources of each pixel
    now = (w.unsqueeze(-1) * d).sum(1)  # [V, P, 2]
    toward = goal_pixels.to(now) - now
    norm = toward.norm(dim=-1, keepdim=True)
    unit = torch.where(norm > 1e-6, toward / norm.clamp_min(1e-6), torch.zeros_like(toward))
    return now, unit, norm.squeeze(-1)


def push_point_distance(
    commanded_pixels: torch.Tensor,
    designated_pixels: torch.Tensor,
    goal_pixels: torch.Tensor,
    offset_px: float,
    pixel_weights: torch.Tensor | None = None,
    fade_px: float = 0.0,
    delay_px: float = 0.0,
) -> torch.Tensor:
    """``[M]``: each sample's closest pass (px) of the commanded fingertip to the push points.

    Args:
        commanded_pixels: ``[M, H, V, 2]`` the fingertip pixel (row, col) after each action.
        designated_pixels: ``[V, Q, 2]`` where each designated pixel is now; ``Q = P``, or
            ``Q = S * P`` source-major (the registration tracker's estimates from ``S`` sources),
            averaged per pixel with ``pixel_weights [V, Q]`` (equal weights if ``None``).
        goal_pixels: ``[V, P, 2]``.
        offset_px: how far behind the pixel, away from its goal, the push point is.
        fade_px: a pixel closer than this to its goal counts in proportion to its distance
            (``min(1, |d - g| / fade_px)``), so a block at its goal stops drawing the fingertip
            to it; ``0``: every pixel counts fully.
        delay_px: px added to the distance after each action for every action before it
            (``min_t (gap_t + delay_px * t)``, ``t = 0`` after the first): a pass that comes
            later counts as farther, so of two ways to the push point the quicker ranks first;
            ``0``: the closest pass, whenever it comes.

    Returns the mean over views and pixels of the (faded) distance's minimum over the horizon.
    """
    now, unit, distance = _push_lines(commanded_pixels, designated_pixels, goal_pixels, pixel_weights)
    push = now - float(offset_px) * unit  # [V, P, 2]
    gap = (commanded_pixels.float()[:, :, :, None, :] - push[None, None]).norm(dim=-1)  # [M, H, V, P]
    if delay_px > 0:
        gap = gap + float(delay_px) * torch.arange(gap.shape[1], dtype=gap.dtype, device=gap.device)[None, :, None, None]
    closest = gap.min(dim=1).values  # [M, V, P]
    if fade_px > 0:
        closest = closest * (distance / float(fade_px)).clamp(max=1.0)
    return closest.mean(dim=(1, 2))


def overshoot_distance(
    commanded_pixels: torch.Tensor,
    designated_pixels: torch.Tensor,
    goal_pixels: torch.Tensor,
    offset_px: float,
    pixel_weights: torch.Tensor | None = None,
) -> torch.Tensor:
    """``[M]``: how far (px) each sample's commanded fingertip goes past the stop line.

    The stop line of a pixel crosses its push line (from the pixel now to its goal) at right
    angles, ``offset_px`` short of the goal: a fingertip that pushes the block from behind and
    stops there leaves the block at its goal; one that goes on pushes it past. The distance is
    the fingertip's largest signed progress beyond that line along the push direction over the
    horizon (0 if it never crosses), averaged over views and pixels; it ignores how far to the
    side the fingertip is. Arguments as :func:`push_point_distance`.
    """
    now, unit, _ = _push_lines(commanded_pixels, designated_pixels, goal_pixels, pixel_weights)
    stop = goal_pixels.to(now) - float(offset_px) * unit  # [V, P, 2]
    beyond = ((commanded_pixels.float()[:, :, :, None, :] - stop[None, None]) * unit[None, None]).sum(-1)  # [M, H, V, P]
    return beyond.clamp_min(0.0).max(dim=1).values.mean(dim=(1, 2))


def front_incursion(
    commanded_pixels: torch.Tensor,
    designated_pixels: torch.Tensor,
    goal_pixels: torch.Tensor,
    offset_px: float,
    radius_px: float,
    pixel_weights: torch.Tensor | None = None,
) -> torch.Tensor:
    """``[M]``: how deep (px) each sample's fingertip cuts into the block on its way to the push point.

    For each view and pixel the way is the commanded path up to and including its closest
    pass to the push point (``offset_px`` behind the pixel, as :func:`push_point_distance`;
    the first step at the minimum). Each point of it within ``radius_px`` of the designated
    pixel counts ``radius_px - distance``, scaled by ``(1 + cos a) / 2`` with ``a`` the angle at
    the pixel between the fingertip and the direction to the goal: 1 straight ahead of the
    block, 1/2 beside it, 0 behind it (where pushing moves it toward the goal); a fingertip on
    the pixel itself counts ``radius_px / 2``, and at its goal (no direction) every side counts
    1/2. The largest over the way, averaged over views and pixels. The push after the closest
    pass is not charged: it goes through where the block is now because the block moves.
    Arguments as :func:`push_point_distance`; ``radius_px`` the block's reach from its
    designated pixel (an L-block's reaches 5-11 px from the middle of its long arm in the push
    suite, where the gripper pushes it from).
    """
    now, unit, _ = _push_lines(commanded_pixels, designated_pixels, goal_pixels, pixel_weights)
    path = commanded_pixels.float()[:, :, :, None, :]  # [M, H, V, 1, 2]
    gap = (path - (now - float(offset_px) * unit)[None, None]).norm(dim=-1)  # [M, H, V, P] to the push point
    way = torch.arange(gap.shape[1], device=gap.device)[None, :, None, None] <= gap.argmin(dim=1, keepdim=True)
    rel = path - now[None, None]  # [M, H, V, P, 2] fingertip relative to the pixel
    dist = rel.norm(dim=-1)
    cos = torch.where(dist > 1e-6, (rel * unit[None, None]).sum(-1) / dist.clamp_min(1e-6), torch.zeros_like(dist))
    depth = (float(radius_px) - dist).clamp_min(0.0) * (1.0 + cos) / 2.0
    return (depth * way).max(dim=1).values.mean(dim=(1, 2))


class ApproachCost(Cost):
    """``base`` plus ``weight`` times the fingertip's closest pass to each block's push point.

    Args:
        base: the pixel cost it adds to: a plugin name or spec (``pixel_distance``,
            ``{name: registration, final_step_weight: 10}``) or a built :class:`Cost`.
        weight: cost units per pixel of the closest pass; ``0`` is the base cost exactly. The
            base cost of a 13-step horizon moves by about ``H + final_step_weight - 1`` (22) per
            pixel of predicted progress, so at ``weight 1`` a predicted push outranks a pass
            that is 22 px closer. That is per view for ``pixel_distance`` (weight 1 each);
            ``registration`` normalises its lambdas over views, sources and pixels, so with two
            views the same weight pulls twice as hard against it, and ``weight / V`` gives the
            ground-truth row's balance (tests/test_approach_cost.py).
        offset_px: the push point's distance behind the designated pixel (px; about the block's
            half size plus the fingertip's at 48x64); the stop line sits as far short of the goal.
        overshoot_weight: cost units per pixel that the commanded fingertip goes past the stop
            line (:func:`overshoot_distance`); ``0`` (the default, session 48's cost) leaves
            overshooting to the model's predictions.
        fade_px: within this distance (px) of its goal a pixel's pull fades linearly to 0 at
            the goal (:func:`push_point_distance`); ``0`` (the default, session 48's cost) keeps
            the pull at a block already at its goal, where the push direction is noise.
        front_weight: cost units per pixel that the fingertip, on its way to the push point,
            cuts into the block from its goal side or its sides (:func:`front_incursion`);
            ``0`` (the default, session 48's cost) leaves the way to the model.
        front_radius_px: the block's reach around the designated pixel for ``front_weight``
            (px; ``None``: ``offset_px``, where the push point sits).
        delay_px: px of closest pass added per action before it (:func:`push_point_distance`),
            so the pull prefers the quicker way to the push point; ``0`` (the default, session
            48's cost) counts a pass at the horizon's last step as one at its first, and a
            receding horizon can then put the approach off from replan to replan.
    """

    uses_designated_pixels: ClassVar[bool] = True

    #: after each call, its weighted terms (``base``, and ``pull``, ``overshoot``, ``front``
    #: where their weights are not 0), each ``[M]``, summing to the returned cost: what the
    #: planner's diagnostics read to tell which term ranks the samples
    last_terms: dict[str, torch.Tensor]

    def __init__(
        self,
        base: Any = "pixel_distance",
        weight: float = 1.0,
        offset_px: float = 4.0,
        overshoot_weight: float = 0.0,
        fade_px: float = 0.0,
        front_weight: float = 0.0,
        front_radius_px: float | None = None,
        delay_px: float = 0.0,
    ) -> None:
        if front_radius_px is None:
            front_radius_px = offset_px
        for name, value in (("weight", weight), ("offset_px", offset_px), ("overshoot_weight", overshoot_weight), ("fade_px", fade_px),
                            ("front_weight", front_weight), ("front_radius_px", front_radius_px), ("delay_px", delay_px)):
            if not value >= 0:
                raise ValueError(f"{name} must be >= 0; got {value!r}")
        from vf_lightning import registry

        self.base = registry.build("costs", base)  # a name, a spec or a built Cost
        if not getattr(self.base, "uses_designated_pixels", True):
            raise ValueError(f"base must be a designated-pixel cost; {type(self.base).__name__} scores images only")
        self.weight = float(weight)
        self.offset_px = float(offset_px)
        self.overshoot_weight = float(overshoot_weight)
        self.fade_px = float(fade_px)
        self.front_weight = float(front_weight)
        self.front_radius_px = float(front_radius_px)
        self.delay_px = float(delay_px)
        self.last_terms = {}

    def __call__(self, rollout: Rollout, goal: Goal) -> torch.Tensor:
        """``[M]`` costs. Needs what ``base`` needs, ``goal.designated_pixels`` and
        ``rollout.extras["commanded_pixels"]`` (a predictor that draws action maps)."""
        cost = self.base(rollout, goal)
        self.last_terms = {"base": cost.detach()}
        if self.weight == 0 and self.overshoot_weight == 0 and self.front_weight == 0:
            return cost
        commanded = rollout.extras.get("commanded_pixels")
        if commanded is None:
            raise ValueError(
                "ApproachCost needs rollout.extras['commanded_pixels'] [M, H, V, 2]: a predictor that draws action "
                "maps (SNAPredictor action_map_sigma > 0, with states and camera matrices); got extras "
                f"{sorted(rollout.extras)}"
            )
        if goal.designated_pixels is None or goal.goal_pixels is None:
            raise ValueError("ApproachCost needs goal.designated_pixels and goal.goal_pixels [V, P, 2]")
        args = (commanded, goal.designated_pixels, goal.goal_pixels, self.offset_px, goal.pixel_weights)
        terms = {}
        if self.weight:
            terms["pull"] = self.weight * push_point_distance(*args, fade_px=self.fade_px, delay_px=self.delay_px).to(cost)
        if self.overshoot_weight:
            terms["overshoot"] = self.overshoot_weight * overshoot_distance(*args).to(cost)
        if self.front_weight:
            terms["front"] = self.front_weight * front_incursion(*args[:4], self.front_radius_px, goal.pixel_weights).to(cost)
        for term in terms.values():
            cost = cost + term
        self.last_terms.update({k: v.detach() for k, v in terms.items()})
        return cost
