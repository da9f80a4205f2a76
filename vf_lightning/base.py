"""Plugin base classes: what a cost, a sampler and an optimizer must provide.

These are the three extension points of visual MPC (Ebert, Finn et al. 2018, §3-5). Every
plugin registered in the entry-point groups ``vf_lightning.costs``, ``vf_lightning.samplers``
and ``vf_lightning.optimizers`` must be a subclass of the matching class here; the registry
(:mod:`vf_lightning.registry`) checks it when it loads the plugin.

Conventions used by all three:

* ``M`` candidate action sequences, planning horizon ``H``, action dimension ``A``.
* Pixel coordinates are ``(row, col)`` floats in image pixels, origin at the top-left.
* ``V`` camera views, ``P`` designated pixels per view, images ``Hh x Ww``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
import torch

__all__ = ["Cost", "Goal", "OptimizationResult", "Optimizer", "Rollout", "Sampler"]


@dataclass
class Rollout:
    """Predicted futures of ``M`` candidate action sequences, the input of every cost.

    Attributes:
        actions: ``[M, H, A]`` the action sequences that produced the prediction.
        images: ``[M, H, V, C, Hh, Ww]`` float in [0, 1]: predicted frames, or ``None``.
        pixel_distributions: ``[M, H, V, P, Hh, Ww]`` float, each map sums to 1 over
            ``(Hh, Ww)``: where each designated pixel is predicted to be, or ``None``.
        extras: anything else a predictor exposes (e.g. latent features for a classifier).
    """

    actions: torch.Tensor
    images: torch.Tensor | None = None
    pixel_distributions: torch.Tensor | None = None
    extras: dict[str, torch.Tensor] = field(default_factory=dict)

    @property
    def num_samples(self) -> int:
        return int(self.actions.shape[0])


@dataclass
class Goal:
    """What the planner is asked to achieve.

    Attributes:
        goal_pixels: ``[V, P, 2]`` where each designated pixel should end up, or ``None``.
        goal_images: ``[V, C, Hh, Ww]`` float in [0, 1] goal image per view, or ``None``.
        designated_pixels: ``[V, P, 2]`` where each designated pixel is now, or ``None``.
        start_images: ``[V, C, Hh, Ww]`` the first image of the episode, or ``None``.
        pixel_weights: ``[V, P]`` non-negative weights per view and pixel (the registration
            λ of the paper, eq. 4); ``None`` means equal weights.
        goal_examples: ``[K, V, C, Hh, Ww]`` float in [0, 1]: a few images of success for a
            few-shot goal classifier (paper §4.3), or ``None``.
    """

    goal_pixels: torch.Tensor | None = None
    goal_images: torch.Tensor | None = None
    designated_pixels: torch.Tensor | None = None
    start_images: torch.Tensor | None = None
    pixel_weights: torch.Tensor | None = None
    goal_examples: torch.Tensor | None = None


class Cost(ABC):
    """Scores predicted futures; lower is better. A pure function of a rollout and a goal."""

    #: Whether the cost reads the designated pixels' predicted distributions (and so needs a
    #: tracker to say where they are now). Costs that score images only (goal-image MSE, a goal
    #: classifier, a latent distance) set it False; evaluation then builds no tracker for them.
    uses_designated_pixels: ClassVar[bool] = True

    @abstractmethod
    def __call__(self, rollout: Rollout, goal: Goal) -> torch.Tensor:
        """Return ``[M]`` costs, one per candidate action sequence."""


class Sampler(ABC):
    """Proposes actions: step by step for data collection, in batches for planning.

    The same object serves both uses so that the play data and the first CEM iteration come
    from one distribution (paper §5: "the same sampling distribution used for data
    collection").
    """

    #: Number of action dimensions this sampler produces.
    action_dim: int

    @abstractmethod
    def reset(self, seed: int | None = None) -> None:
        """Start a new trajectory (collection) with its own random stream."""

    def observe(self, ground_truth: Mapping[str, np.ndarray]) -> None:  # noqa: B027 (optional hook)
        """Data collection calls this before every :meth:`act` with the simulator's ground
        truth of the current state (``GroundTruth.as_dict()``: ``object_positions`` etc.).
        Samplers that steer toward objects use it; the default ignores it, and planning never
        calls it."""

    @abstractmethod
    def act(self, state: np.ndarray) -> np.ndarray:
        """One action ``[A]`` for data collection, given the current robot state ``[S]``."""

    @abstractmethod
    def sample(
        self,
        num_samples: int,
        horizon: int,
        state: torch.Tensor | None = None,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """``[M, H, A]`` action sequences for the first planning iteration."""


@dataclass
class OptimizationResult:
    """What an optimizer returns.

    Attributes:
        best_actions: ``[H, A]`` the lowest-cost sequence found.
        best_cost: scalar cost of ``best_actions``.
        mean: ``[H, A]`` final sampling mean (used for warm starts).
        std: ``[H, A]`` final sampling standard deviation.
        history: per-iteration diagnostics (e.g. best and elite-mean cost).
    """

    best_actions: torch.Tensor
    best_cost: float
    mean: torch.Tensor
    std: torch.Tensor
    history: list[dict[str, float]] = field(default_factory=list)


class Optimizer(ABC):
    """Black-box minimiser of a batched objective over action sequences ``[M, H, A]``.

    Optimizers know nothing about images or models; the objective hides the predictor and the
    cost (mbrl-lib's split).
    """

    @abstractmethod
    def optimize(
        self,
        objective: Callable[[torch.Tensor], torch.Tensor],
        horizon: int,
        action_dim: int,
        initial_mean: torch.Tensor | None = None,
        initial_std: torch.Tensor | None = None,
        sampler: Sampler | None = None,
        generator: torch.Generator | None = None,
    ) -> OptimizationResult:
        """Minimise ``objective([M, H, A]) -> [M]`` and return the best sequence."""
