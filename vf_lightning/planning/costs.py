"""Planning costs (paper §4): pure functions of a predicted :class:`Rollout` and a :class:`Goal`.

* :class:`PixelDistanceCost` — eq. (2): the expected Euclidean distance of each designated
  pixel's predicted distribution ``P_t`` to its goal pixel, summed over predicted steps (the
  last one weighted by ``final_step_weight``, 10 in the original code), over designated pixels
  and views, optionally weighted per pixel.
* :class:`RegistrationCost` — §4.2: the same distance for each pixel *estimate* obtained by
  registering the current image to the start image and to the goal image (and per view),
  combined as ``c = sum_i lambda_i c_i`` with the weights ``lambda_i`` of eq. (4) (inverse
  photometric errors of the registration, computed by the registration tracker).
* :class:`ImageMSECost` — the naive goal-image l2 distance; the paper's failure case (the arm
  dominates the error), kept as a baseline.

Every cost says with the class attribute ``uses_designated_pixels`` whether it reads the
designated pixels (the rollout's pixel distributions, goal pixels, registration weights): the
image-only costs (:class:`ImageMSECost`, the classifier and latent-distance costs) do not, so a
controller running them needs no tracker. :func:`uses_designated_pixels` reads it, ``True``
for a cost that does not say.

The classifier cost (CAML, paper §4.3) is in :mod:`vf_lightning.planning.classifier_cost`, the
DSAE latent-distance baseline in :mod:`vf_lightning.planning.latent_cost`.
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal

import torch

from vf_lightning.base import Cost, Goal, Rollout
from vf_lightning.planning.pixels import distribution_mean

__all__ = [
    "ImageMSECost",
    "PixelDistanceCost",
    "RegistrationCost",
    "distance_quantile",
    "expected_distance",
    "mean_distance",
    "step_weights",
    "uses_designated_pixels",
]


def uses_designated_pixels(cost: Any) -> bool:
    """Whether ``cost`` reads the designated pixels (its ``uses_designated_pixels`` class
    attribute); ``True`` for a cost without the attribute (a plugin's: the safe assumption)."""
    return bool(getattr(cost, "uses_designated_pixels", True))


def step_weights(horizon: int, final_step_weight: float, device=None, dtype=torch.float32) -> torch.Tensor:
    """``[H]``: 1 for every predicted step, ``final_step_weight`` for the last."""
    w = torch.ones(horizon, device=device, dtype=dtype)
    w[-1] = final_step_weight
    return w


def _check_goal_pixels(pixel_distributions: torch.Tensor, goal_pixels: torch.Tensor) -> None:
    *_, v, p, _, _ = pixel_distributions.shape
    if goal_pixels.shape != (v, p, 2):
        raise ValueError(
            f"goal_pixels must be [V={v}, P={p}, 2] to match pixel_distributions "
            f"{tuple(pixel_distributions.shape)}; got {tuple(goal_pixels.shape)}"
        )


def _distance_maps(pixel_distributions: torch.Tensor, goal_pixels: torch.Tensor) -> torch.Tensor:
    """``[V, P, Hh, Ww]``: each pixel's Euclidean distance to its map's goal pixel."""
    _check_goal_pixels(pixel_distributions, goal_pixels)
    h, w = pixel_distributions.shape[-2:]
    dev, dt = pixel_distributions.device, pixel_distributions.dtype
    rows = torch.arange(h, device=dev, dtype=dt).view(h, 1)
    cols = torch.arange(w, device=dev, dtype=dt).view(1, w)
    g = goal_pixels.to(device=dev, dtype=dt)
    return ((rows - g[..., 0, None, None]).pow(2) + (cols - g[..., 1, None, None]).pow(2)).sqrt()


def expected_distance(pixel_distributions: torch.Tensor, goal_pixels: torch.Tensor) -> torch.Tensor:
    """``E_{d ~ P}[||d - d_g||_2]`` for every distribution map.

    Args:
        pixel_distributions: ``[..., V, P, Hh, Ww]`` non-negative maps, each summing to 1.
        goal_pixels: ``[V, P, 2]`` ``(row, col)`` goal of each map.

    Returns:
        ``[..., V, P]`` expected distances in pixels.
    """
    return (pixel_distributions * _distance_maps(pixel_distributions, goal_pixels)).sum((-2, -1))


def distance_quantile(pixel_distributions: torch.Tensor, goal_pixels: torch.Tensor, quantile: float) -> torch.Tensor:
    """The ``quantile`` of ``||d - d_g||_2`` for ``d ~ P``, for every distribution map.

    The smallest pixel distance within which at least a share ``quantile`` of the map's mass
    lies (exact: a one-hot map gives its pixel's distance for every quantile). ``0.5`` is
    the median distance: unlike the expectation, it does not fall when a minority of the
    mass moves toward the goal (a model smearing the object along the gripper's path), only
    when most of it does.

    Args: as :func:`expected_distance`, and ``quantile`` in (0, 1].

    Returns:
        ``[..., V, P]`` distances in pixels.
    """
    if not 0.0 < quantile <= 1.0:
        raise ValueError(f"quantile must be in (0, 1]; got {quantile}")
    dist = _distance_maps(pixel_distributions, goal_pixels).flatten(-2)  # [V, P, N]
    sorted_dist, order = dist.sort(dim=-1)
    mass = pixel_distributions.flatten(-2)
    cum = mass.gather(-1, order.expand(mass.shape)).cumsum(-1)  # [..., V, P, N], by distance
    target = quantile * cum[..., -1:]
    # the first pixel, nearest first, at which the cumulative mass reaches the target
    k = torch.searchsorted(cum.contiguous(), target.contiguous()).clamp_max(cum.shape[-1] - 1)
    return sorted_dist.expand(mass.shape).gather(-1, k).squeeze(-1)


def mean_distance(pixel_distributions: torch.Tensor, goal_pixels: torch.Tensor) -> torch.Tensor:
    """``||E_{d ~ P}[d] - d_g||_2`` for every distribution map: the distance of the map's mean.

    Unlike :func:`expected_distance` (which it never exceeds, by Jensen's inequality) it does
    not grow as a map spreads out around the same mean, so a blurred prediction costs no more
    than a sharp one. Args and returns as :func:`expected_distance`.
    """
    _check_goal_pixels(pixel_distributions, goal_pixels)
    mean = distribution_mean(pixel_distributions)  # [..., V, P, 2]
    return (mean - goal_pixels.to(mean)).norm(dim=-1)


def _map_distance(pixel_distributions: torch.Tensor, goal_pixels: torch.Tensor, quantile: float | None, of_mean: bool = False) -> torch.Tensor:
    if of_mean:
        return mean_distance(pixel_distributions, goal_pixels)
    if quantile is None:
        return expected_distance(pixel_distributions, goal_pixels)
    return distance_quantile(pixel_distributions, goal_pixels, quantile)


def _check_quantile(name: str, quantile: float | None) -> float | None:
    if quantile is None:
        return None
    if not 0.0 < float(quantile) <= 1.0:
        raise ValueError(f"{name}: quantile must be in (0, 1] or null (the expected distance); got {quantile}")
    return float(quantile)


def _check_of_mean(name: str, of_mean: bool, quantile: float | None) -> bool:
    if not isinstance(of_mean, bool):
        raise ValueError(f"{name}: of_mean must be true or false; got {of_mean!r}")
    if of_mean and quantile is not None:
        raise ValueError(f"{name}: of_mean scores each map's mean, so quantile must be null; got quantile {quantile}")
    return of_mean


def _check_distributions(rollout: Rollout, cost_name: str) -> torch.Tensor:
    pd = rollout.pixel_distributions
    if pd is None:
        raise ValueError(f"{cost_name} needs rollout.pixel_distributions [M, H, V, P, Hh, Ww]; the predictor gave None")
    if pd.dim() != 6:
        raise ValueError(f"{cost_name}: pixel_distributions must be [M, H, V, P, Hh, Ww]; got {tuple(pd.shape)}")
    return pd


class PixelDistanceCost(Cost):
    """Expected distance of the designated pixels to their goals (paper eq. 2).

    ``c = sum_t w_t sum_{v,p} lambda_{v,p} E_{d ~ P_t^{v,p}} ||d - g_{v,p}||`` with
    ``w_t = 1`` and ``w_H = final_step_weight``; ``lambda`` = ``goal.pixel_weights`` (equal
    weights if ``None``).

    Args:
        final_step_weight: weight of the last predicted step (10 in the original code).
        quantile: ``None`` scores each map by its expected distance (the paper). A number in
            (0, 1] scores it by that quantile of the distance instead (:func:`distance_quantile`;
            0.5: the median), a risk-averse cost that a prediction moving only part of the
            object's mass toward the goal cannot lower.
        of_mean: score each map by its mean's distance to the goal (:func:`mean_distance`)
            instead: a prediction that spreads the mass out costs no more than a sharp one
            at the same mean. Not the paper's cost; exclusive with ``quantile``.
    """

    #: reads ``rollout.pixel_distributions`` and ``goal.goal_pixels``
    uses_designated_pixels: ClassVar[bool] = True

    def __init__(self, final_step_weight: float = 10.0, quantile: float | None = None, of_mean: bool = False) -> None:
        if final_step_weight < 0:
            raise ValueError(f"final_step_weight must be >= 0; got {final_step_weight}")
        self.final_step_weight = final_step_weight
        self.quantile = _check_quantile(type(self).__name__, quantile)
        self.of_mean = _check_of_mean(type(self).__name__, of_mean, self.quantile)

    def __call__(self, rollout: Rollout, goal: Goal) -> torch.Tensor:
        """``[M]`` costs. Needs ``rollout.pixel_distributions`` and ``goal.goal_pixels``."""
        pd = _check_distributions(rollout, type(self).__name__)
        if goal.goal_pixels is None:
            raise ValueError(f"{type(self).__name__} needs goal.goal_pixels [V, P, 2]; got None")
        dist = _map_distance(pd, goal.goal_pixels, self.quantile, self.of_mean)  # [M, H, V, P]
        weights = goal.pixel_weights
        if weights is None:
            weights = torch.ones(dist.shape[-2:], device=dist.device, dtype=dist.dtype)
        elif weights.shape != dist.shape[-2:]:
            raise ValueError(f"goal.pixel_weights must be [V, P] = {list(dist.shape[-2:])}; got {tuple(weights.shape)}")
        w_t = step_weights(dist.shape[1], self.final_step_weight, dist.device, dist.dtype)
        return torch.einsum("mhvp,h,vp->m", dist, w_t, weights.to(dist))


class RegistrationCost(Cost):
    """Registration-weighted pixel distance (paper §4.2, eq. 4 and the sum ``c = sum_i lambda_i c_i``).

    The tracker registers the current image to the start image and to the goal image (per
    view) and hands the predictor one designated pixel per (source, pixel); the predictor
    returns ``S * P`` distributions per view, source-major along the pixel axis
    (``[start_0..start_{P-1}, goal_0..goal_{P-1}]``). Every estimate of pixel ``p`` has the
    same goal ``goal_pixels[:, p]``. ``goal.pixel_weights`` ``[V, S*P]`` hold the raw
    ``lambda`` of eq. (4) (or any positive multiple, e.g. unnormalised inverse photometric
    errors); they are normalised here to sum to 1 over all views, sources and pixels.

    Args:
        final_step_weight: weight of the last predicted step.
        quantile: as :class:`PixelDistanceCost` (``None``: the expected distance).
        of_mean: as :class:`PixelDistanceCost` (each map's mean's distance).
    """

    #: reads the pixel distributions, goal pixels and registration weights
    uses_designated_pixels: ClassVar[bool] = True

    def __init__(self, final_step_weight: float = 10.0, quantile: float | None = None, of_mean: bool = False) -> None:
        if final_step_weight < 0:
            raise ValueError(f"final_step_weight must be >= 0; got {final_step_weight}")
        self.final_step_weight = final_step_weight
        self.quantile = _check_quantile(type(self).__name__, quantile)
        self.of_mean = _check_of_mean(type(self).__name__, of_mean, self.quantile)

    def __call__(self, rollout: Rollout, goal: Goal) -> torch.Tensor:
        """``[M]`` costs. Needs pixel distributions ``[M,H,V,S*P,Hh,Ww]``, goal pixels and λ."""
        name = type(self).__name__
        pd = _check_distributions(rollout, name)
        if goal.goal_pixels is None:
            raise ValueError(f"{name} needs goal.goal_pixels [V, P, 2]; got None")
        if goal.pixel_weights is None:
            raise ValueError(f"{name} needs goal.pixel_weights [V, S*P] (the registration lambdas); got None")
        v, sp = pd.shape[2], pd.shape[3]
        p = goal.goal_pixels.shape[1]
        if goal.goal_pixels.shape[0] != v or sp % p:
            raise ValueError(
                f"{name}: {sp} pixel distributions per view is not a multiple of the {p} goal pixels "
                f"(goal_pixels {tuple(goal.goal_pixels.shape)}, distributions {tuple(pd.shape)})"
            )
        if goal.pixel_weights.shape != (v, sp):
            raise ValueError(f"{name}: goal.pixel_weights must be [V={v}, S*P={sp}]; got {tuple(goal.pixel_weights.shape)}")
        lam = goal.pixel_weights.to(pd)
        if not bool(torch.isfinite(lam).all()):
            raise ValueError(f"{name}: registration weights must be finite; got {lam.tolist()}")
        if (lam < 0).any() or float(lam.sum()) <= 0:
            raise ValueError(f"{name}: registration weights must be >= 0 with a positive sum; got {lam.tolist()}")
        lam = lam / lam.sum()
        goals = goal.goal_pixels.repeat(1, sp // p, 1)  # [V, S*P, 2], source-major
        dist = _map_distance(pd, goals, self.quantile, self.of_mean)  # [M, H, V, S*P]
        w_t = step_weights(dist.shape[1], self.final_step_weight, dist.device, dist.dtype)
        return torch.einsum("mhvp,h,vp->m", dist, w_t, lam)


class ImageMSECost(Cost):
    """Mean squared error between predicted frames and the goal image (the naive baseline).

    ``c = sum_t w_t mean_{v,c,y,x} (I^_t - I_g)^2``; with ``reference="nearest_example"`` the
    goal is each of the goal's example images of success in turn and the cost is the smallest
    (``min_k sum_t w_t mean (I^_t - E_k)^2``): the pixel-error baseline of the paper's
    relative-arrangement comparison, given the same few examples as the classifier.

    Args:
        final_step_weight: weight of the last predicted step.
        quantile: must be ``None``: the cost is a mean over pixels, not a distance
            distribution, so there is no quantile to take (accepted so that a config may
            spell it out as null; any number is refused rather than ignored).
        reference: ``"goal_image"`` (``Goal.goal_images``) or ``"nearest_example"``
            (``Goal.goal_examples`` ``[K, V, C, Hh, Ww]``).
    """

    #: image-only: reads the predicted frames, not the designated pixels (no tracker needed)
    uses_designated_pixels: ClassVar[bool] = False

    def __init__(
        self,
        final_step_weight: float = 10.0,
        quantile: float | None = None,
        reference: Literal["goal_image", "nearest_example"] = "goal_image",
    ) -> None:
        if final_step_weight < 0:
            raise ValueError(f"final_step_weight must be >= 0; got {final_step_weight}")
        if reference not in ("goal_image", "nearest_example"):
            raise ValueError(f"reference must be 'goal_image' or 'nearest_example', got {reference!r}")
        if quantile is not None:
            raise ValueError(
                f"{type(self).__name__}: quantile={quantile!r} is not supported (the image MSE has no distance "
                f"distribution to take a quantile of); expected null"
            )
        self.final_step_weight = final_step_weight
        self.quantile = None
        self.reference = reference

    def __call__(self, rollout: Rollout, goal: Goal) -> torch.Tensor:
        """``[M]`` costs. Needs ``rollout.images`` ``[M,H,V,C,Hh,Ww]`` and ``goal.goal_images``
        (or ``goal.goal_examples`` with ``reference="nearest_example"``)."""
        name = type(self).__name__
        if rollout.images is None:
            raise ValueError(f"{name} needs rollout.images [M, H, V, C, Hh, Ww]; the predictor gave None")
        if self.reference == "nearest_example":
            if goal.goal_examples is None:
                raise ValueError(f"{name}(reference='nearest_example') needs goal.goal_examples [K, V, C, Hh, Ww]; got None")
            refs = goal.goal_examples
            what = "goal_examples"
        else:
            if goal.goal_images is None:
                raise ValueError(f"{name} needs goal.goal_images [V, C, Hh, Ww]; got None")
            refs = goal.goal_images.unsqueeze(0)
            what = "goal_images"
        if refs.ndim != 5 or refs.shape[1:] != rollout.images.shape[2:]:
            raise ValueError(
                f"{name}: {what} {tuple(getattr(goal, what).shape)} must match the predicted frames' "
                f"[V, C, Hh, Ww] = {tuple(rollout.images.shape[2:])}"
            )
        refs = refs.to(rollout.images)
        w_t = step_weights(rollout.images.shape[1], self.final_step_weight, rollout.images.device, rollout.images.dtype)
        costs = [(rollout.images - ref).pow(2).mean((2, 3, 4, 5)) @ w_t for ref in refs]  # K x [M]
        return torch.stack(costs).amin(0)
