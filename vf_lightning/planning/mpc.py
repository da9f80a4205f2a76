"""Visual MPC: the closed loop of paper Alg. 1 (mbrl-lib's ``TrajectoryOptimizerAgent`` split).

At every real-world step (or every ``replan_every`` steps) the controller

1. asks the tracker where the designated pixels are now (predictor propagation,
   registration, OpenCV, or ground truth),
2. builds the context from the last real frames and the executed actions,
3. minimises ``cost(predictor.rollout(context, actions, pixels), goal)`` over ``[M, H, A]``
   with the optimizer, warm-started from the previous plan shifted by the executed steps
   (paper appendix), the first iteration otherwise drawn from the sampler,
4. executes the first action of the best plan (the next ones until the next replan).

The controller never touches a model directly: everything goes through the
:class:`~vf_lightning.planning.predictor.Predictor`.
"""

from __future__ import annotations

import inspect
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from vf_lightning.base import Cost, Goal, OptimizationResult, Optimizer, Rollout, Sampler
from vf_lightning.planning.adaptation import EpisodeHistory, stack_history
from vf_lightning.planning.pixels import points_to_distributions
from vf_lightning.planning.predictor import PlanningContext, Predictor, objective
from vf_lightning.planning.trackers import Observation, Tracker, TrackEstimate

__all__ = ["PlanInfo", "VisualMPC", "estimate_points", "tracked_goal_distance"]


@dataclass
class PlanInfo:
    """What one :meth:`VisualMPC.act` call did.

    Attributes:
        replanned: whether the optimizer ran at this step.
        planning_seconds: wall time of the optimization (0 if not replanned).
        planning_cpu_seconds: CPU time of this process (all its threads) over the same span. Unlike
            the wall time it does not grow while the process waits for a core or is stopped, so
            timings taken beside other work stay comparable; with T busy threads it is up to T
            times the wall time.
        best_cost: cost of the plan being executed.
        plan: ``[H, A]`` the plan being executed.
        estimate: where the designated pixels were taken to be (``None`` without them).
        predicted: the predictor's rollout of the plan (``M = 1``) if recorded, else ``None``.
        history: the optimizer's per-iteration diagnostics.
        max_pixel_motion: per objective call of this replan (one per CEM iteration), the largest
            predicted displacement (px) of a designated pixel over the samples (see
            :func:`vf_lightning.planning.predictor.objective`); empty without designated pixels.
        cost_terms: per objective call of this replan, for a cost that reports its terms
            (``ApproachCost``: ``base``, ``pull``, ...), each term's spread over the samples and
            rank correlation with the total (:func:`~vf_lightning.planning.predictor.term_statistics`);
            empty otherwise.
        held: the controller held still instead of planning, because the tracker put every
            designated pixel within ``hold_within_px`` of its goal (see :class:`VisualMPC`).
        adaptation: what the predictor's online adaptation did before this replan (losses at
            its first and last step, seconds; :meth:`~vf_lightning.planning.adaptation.AdaptivePredictor.adapt`),
            empty if it did not adapt. Its seconds are part of ``planning_seconds`` (and its
            ``cpu_seconds`` of ``planning_cpu_seconds``).
    """

    replanned: bool
    planning_seconds: float
    best_cost: float
    plan: torch.Tensor
    estimate: TrackEstimate | None
    predicted: Rollout | None = None
    history: list[dict[str, float]] = field(default_factory=list)
    max_pixel_motion: list[float] = field(default_factory=list)
    cost_terms: list[dict[str, float]] = field(default_factory=list)
    held: bool = False
    adaptation: dict[str, float] = field(default_factory=dict)
    planning_cpu_seconds: float = 0.0


def estimate_points(estimate: TrackEstimate, num_pixels: int) -> torch.Tensor:
    """``[V, P, 2]``: one position per designated pixel from a tracker's ``[V, R * P, 2]`` estimate.

    ``R`` sources (source-major, as the registration tracker returns them) are averaged,
    weighted by ``estimate.weights`` where given (eq. 4's lambda).
    """
    pixels = estimate.pixels.float()
    v, rp, _ = pixels.shape
    p = int(num_pixels)
    if p < 1 or rp % p:
        raise ValueError(f"estimate pixels {tuple(pixels.shape)} do not hold R * {p} pixels per view")
    r = rp // p
    stacked = pixels.reshape(v, r, p, 2)
    if estimate.weights is None:
        return stacked.mean(dim=1)
    w = estimate.weights.float().reshape(v, r, p, 1)
    return (w * stacked).sum(dim=1) / w.sum(dim=1).clamp_min(1e-12)


def tracked_goal_distance(estimate: TrackEstimate, goal_pixels: torch.Tensor) -> float:
    """The largest distance (px) from a tracked designated pixel to its goal pixel.

    ``estimate.pixels`` is ``[V, R * P, 2]`` (``R`` sources, source-major, as the registration
    tracker returns them) and ``goal_pixels`` ``[V, P, 2]``. Each pixel's distance is the mean
    over its ``R`` estimates, weighted by ``estimate.weights`` where given (eq. 4's lambda);
    the result is the maximum over views and pixels, so it is small only if every designated
    pixel is at its goal in every view.
    """
    v, p, _ = goal_pixels.shape
    pixels = estimate.pixels.float()
    if pixels.shape[0] != v or pixels.shape[1] % p:
        raise ValueError(f"estimate pixels {tuple(pixels.shape)} do not match goal pixels {tuple(goal_pixels.shape)} ([V, R * P, 2] against [V, P, 2])")
    r = pixels.shape[1] // p
    distance = (pixels.reshape(v, r, p, 2) - goal_pixels.float().unsqueeze(1)).norm(dim=-1)  # [V, R, P]
    if estimate.weights is None:
        per_pixel = distance.mean(dim=1)
    else:
        w = estimate.weights.float().reshape(v, r, p)
        per_pixel = (w * distance).sum(dim=1) / w.sum(dim=1).clamp_min(1e-12)
    return float(per_pixel.max())


class VisualMPC:
    """Closed-loop visual MPC controller.

    Args:
        predictor: the planning model.
        cost: scores rollouts against the goal.
        optimizer: minimises the batched objective (CEM by default in configs).
        tracker: where the designated pixels are at each step; ``None`` for goals without
            designated pixels (goal-image or classifier costs).
        action_dim: ``A``.
        horizon: ``H`` per-step actions planned (and frames predicted); 13 = 15-frame
            sequences with 2 context frames, as in the original.
        replan_every: run the optimizer every this many steps (1 = every step, paper Alg. 1).
        warm_start: start each optimization from the previous plan shifted by the executed
            steps (paper appendix); otherwise the first iteration comes from the sampler.
        sampler: first-iteration proposal (the data-collection distribution), or ``None``.
        pixel_sigma: std in pixels of the distributions built from tracked points (0 =
            bilinear point mass); a tracker that builds its own distributions and takes a
            ``pixel_sigma`` at reset (:class:`~vf_lightning.planning.trackers.PredictorTracker`)
            is given it, so every tracker starts from distributions of this width.
        record_predictions: after each replan, also predict the chosen plan (for GIFs).
        action_filter: ``(actions [M, H, A], state [S]) -> actions``, applied to every
            candidate before the model sees it and to the plan that is executed, e.g. the
            grasp reflex as the robot's gripper controller
            (:meth:`~vf_lightning.sampling.grasp_reflex.GraspReflexSampler.apply_reflex`);
            ``None``: the optimizer's actions as they are.
        hold_within_px: when the controller would replan and the tracker puts every
            designated pixel within this many pixels of its goal (:func:`tracked_goal_distance`,
            at the tracker's image size), it does not plan: it executes ``rest_action`` and asks
            again at the next step, planning afresh (no warm start) once the pixel is farther
            than ``hold_release_ratio`` times the tolerance. The robot's own estimate decides, never the simulator's (except for
            the ground-truth tracker, whose estimate it is). Without it a planner whose model
            under-predicts pushes keeps pushing a block that already reached its goal.
            ``None`` (default): plan at every replanning step until the episode ends, as
            paper Alg. 1.
        rest_action: ``[A]`` the action that holds the robot still (default zeros: the
            tabletop's actions are position deltas).
        hold_release_ratio: hysteresis of the hold: once holding, the controller plans again
            only when the estimate is farther than ``hold_release_ratio * hold_within_px``
            from the goal (>= 1). The gripper settles for a step after it stops and the
            registration estimate moves by a few tenths of a pixel with it, so without
            hysteresis (1.0) a hold at the tolerance's edge is released at once.
    """

    def __init__(
        self,
        predictor: Predictor,
        cost: Cost,
        optimizer: Optimizer,
        tracker: Tracker | None,
        action_dim: int,
        horizon: int = 13,
        replan_every: int = 1,
        warm_start: bool = True,
        sampler: Sampler | None = None,
        pixel_sigma: float = 0.0,
        record_predictions: bool = False,
        action_filter: Callable[[torch.Tensor, torch.Tensor | None], torch.Tensor] | None = None,
        hold_within_px: float | None = None,
        rest_action: list[float] | None = None,
        hold_release_ratio: float = 2.0,
    ) -> None:
        if not hold_release_ratio >= 1.0:
            raise ValueError(f"hold_release_ratio must be >= 1 (the release distance is at least the hold tolerance); got {hold_release_ratio!r}")
        if hold_within_px is not None and not hold_within_px > 0:
            raise ValueError(f"hold_within_px must be > 0 (pixels) or None; got {hold_within_px!r}")
        if rest_action is not None and len(rest_action) != action_dim:
            raise ValueError(f"rest_action must have action_dim={action_dim} entries; got {list(rest_action)!r}")
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1; got {horizon}")
        if not 1 <= replan_every <= horizon:
            raise ValueError(f"replan_every must be in [1, horizon={horizon}]; got {replan_every}")
        self.predictor = predictor
        self.cost = cost
        self.optimizer = optimizer
        self.tracker = tracker
        self.action_dim = action_dim
        self.horizon = horizon
        self.replan_every = replan_every
        self.warm_start = warm_start
        self.sampler = sampler
        self.pixel_sigma = pixel_sigma
        self.record_predictions = record_predictions
        self.action_filter = action_filter
        self.hold_within_px = hold_within_px
        self.hold_release_ratio = hold_release_ratio
        self.holding = False
        self.rest_action = torch.zeros(action_dim) if rest_action is None else torch.as_tensor(rest_action, dtype=torch.float32)
        self.plan: torch.Tensor | None = None
        self._started = False

    # ------------------------------------------------------------------ episode
    def reset(
        self,
        observation: Observation,
        designated_pixels: torch.Tensor | None,
        goal_pixels: torch.Tensor | None,
        goal_images: torch.Tensor | None = None,
        designated_objects: list[int] | None = None,
        seed: int = 0,
        goal_examples: torch.Tensor | None = None,
    ) -> None:
        """Start an episode.

        Args:
            observation: the first real observation.
            designated_pixels: ``[V, P, 2]`` the user's designated pixels in the first frame.
            goal_pixels: ``[V, P, 2]`` where they should go.
            goal_images: ``[V, C, Hh, Ww]`` goal images (registration / image costs), or ``None``.
            designated_objects: object index per designated pixel (oracles only).
            seed: seed of the planner's random stream for this episode.
            goal_examples: ``[K, V, C, Hh, Ww]`` positive examples (classifier cost), or ``None``.
        """
        if (designated_pixels is None) != (goal_pixels is None):
            raise ValueError("give both designated_pixels and goal_pixels, or neither")
        if designated_pixels is not None and (designated_pixels.shape != goal_pixels.shape or designated_pixels.dim() != 3):
            raise ValueError(
                f"designated_pixels and goal_pixels must both be [V, P, 2]; got "
                f"{tuple(designated_pixels.shape)} and {tuple(goal_pixels.shape)}"
            )
        if designated_pixels is not None and self.tracker is None:
            raise ValueError("designated pixels need a tracker; this controller has none")
        self.goal_pixels = None if goal_pixels is None else goal_pixels.float()
        self.goal_examples = goal_examples
        self.goal_images = goal_images
        self.start_images = observation.images
        self.camera_matrices = observation.camera_matrices
        self.designated_objects = designated_objects
        self.generator = torch.Generator().manual_seed(int(seed))
        self.frames = [observation.images.float()]
        self.states = [observation.state] if observation.state is not None else []
        self.executed: list[torch.Tensor] = []
        self.estimate = None
        self.tracked: list[torch.Tensor] = []
        if designated_pixels is not None:
            takes_sigma = "pixel_sigma" in inspect.signature(self.tracker.reset).parameters
            kwargs = {"pixel_sigma": self.pixel_sigma} if takes_sigma else {}
            self.estimate = self.tracker.reset(observation, designated_pixels.float(), self.goal_pixels, goal_images, **kwargs)
            self.tracked.append(estimate_points(self.estimate, self.goal_pixels.shape[1]))
        if hasattr(self.predictor, "reset_episode"):  # an adaptive predictor starts from its trained weights
            self.predictor.reset_episode()
        self.result: OptimizationResult | None = None
        self.plan = None
        self.steps_since_plan = 0
        self.previous_context: PlanningContext | None = None
        self.holding = False
        self._started = True

    def _context(self, sim_state: Any) -> PlanningContext:
        """The last ``Tc`` real frames; before ``Tc`` frames exist, the first is repeated at rest."""
        return PlanningContext.from_history(
            self.frames,
            self.states,
            self.executed,
            int(getattr(self.predictor, "context_frames", 1)),
            self.action_dim,
            sim_state,
            self.designated_objects,
            self.camera_matrices,
        )

    def _goal(self, estimate: TrackEstimate | None) -> Goal:
        return Goal(
            goal_pixels=self.goal_pixels,
            goal_images=self.goal_images,
            designated_pixels=None if estimate is None else estimate.pixels,
            start_images=self.start_images,
            pixel_weights=None if estimate is None else estimate.weights,
            goal_examples=self.goal_examples,
        )

    def _distributions(self, estimate: TrackEstimate | None) -> torch.Tensor | None:
        if estimate is None:
            return None
        if estimate.distributions is not None:
            return estimate.distributions
        h, w = self.frames[0].shape[-2:]
        return points_to_distributions(estimate.pixels, h, w, self.pixel_sigma)

    # ------------------------------------------------------------------ one step
    def act(self, observation: Observation, sim_state: Any = None) -> tuple[np.ndarray, PlanInfo]:
        """The action ``[A]`` to execute now, given the current real observation.

        Args:
            observation: the current observation (after the previous action).
            sim_state: the simulator snapshot (only the simulator-as-model predictor uses it).
        """
        if not self._started:
            raise RuntimeError("VisualMPC.act called before reset")
        if self.previous_context is not None:  # not the first step: record and track
            self.frames.append(observation.images.float())
            if observation.camera_matrices is not None:
                self.camera_matrices = observation.camera_matrices
            if observation.state is not None:
                self.states.append(observation.state)
            if self.estimate is not None:
                self.estimate = self.tracker.update(observation, self.previous_context, self.executed[-1].unsqueeze(0))
                self.tracked.append(estimate_points(self.estimate, self.goal_pixels.shape[1]))
        context = self._context(sim_state)
        replan = self.result is None or self.steps_since_plan >= self.replan_every
        if replan and self._at_goal():
            return self._hold(context)
        self.holding = False
        seconds = cpu_seconds = 0.0
        diagnostics: dict[str, list] = {}
        adaptation: dict[str, float] = {}
        if replan and hasattr(self.predictor, "adapt"):  # learn from the episode so far, then plan
            adaptation = self.predictor.adapt(self._history())
            seconds += adaptation.get("seconds", 0.0)
            cpu_seconds += adaptation.get("cpu_seconds", 0.0)
        if replan:
            initial_mean = initial_std = None
            if self.warm_start and self.result is not None and hasattr(self.optimizer, "warm_start"):
                initial_mean, initial_std = self.optimizer.warm_start(self.result, shift=self.steps_since_plan)
            fn = objective(self.predictor, self.cost, context, self._distributions(self.estimate), self._goal(self.estimate), diagnostics)
            state = torch.as_tensor(observation.state, dtype=torch.float32) if observation.state is not None else None
            if self.action_filter is not None:
                fn = _filtered(fn, self.action_filter, state)
            kwargs = {"state": state} if "state" in inspect.signature(self.optimizer.optimize).parameters else {}
            start, cpu_start = time.perf_counter(), time.process_time()
            self.result = self.optimizer.optimize(
                fn,
                self.horizon,
                self.action_dim,
                initial_mean=initial_mean,
                initial_std=initial_std,
                sampler=self.sampler,
                generator=self.generator,
                **kwargs,
            )
            seconds += time.perf_counter() - start
            cpu_seconds += time.process_time() - cpu_start
            self.steps_since_plan = 0
            self.plan = self.result.best_actions
            if self.action_filter is not None:  # execute what the model was shown
                self.plan = self.action_filter(self.plan.unsqueeze(0), state)[0]
        plan = self.plan
        action = plan[self.steps_since_plan].detach().cpu().float()
        predicted = None
        if replan and self.record_predictions:
            predicted = self.predictor.rollout(context, plan.unsqueeze(0), self._distributions(self.estimate))
        self.steps_since_plan += 1
        self.executed.append(action)
        self.previous_context = context
        info = PlanInfo(
            replanned=replan,
            planning_seconds=seconds,
            planning_cpu_seconds=cpu_seconds,
            best_cost=float(self.result.best_cost),
            plan=plan.clone(),
            estimate=self.estimate,
            predicted=predicted,
            history=list(self.result.history) if replan else [],
            max_pixel_motion=list(diagnostics.get("max_pixel_motion", [])),
            cost_terms=list(diagnostics.get("cost_terms", [])),
            adaptation=adaptation,
        )
        return action.numpy(), info

    def _history(self) -> EpisodeHistory:
        """The episode so far for :meth:`AdaptivePredictor.adapt` (frames, actions, states, tracked pixels)."""
        return stack_history(self.frames, self.executed, self.states, self.tracked if self.estimate is not None else None, self.camera_matrices)

    def _at_goal(self) -> bool:
        if self.hold_within_px is None or self.estimate is None or self.goal_pixels is None:
            return False
        tolerance = self.hold_within_px * (self.hold_release_ratio if self.holding else 1.0)
        return tracked_goal_distance(self.estimate, self.goal_pixels) <= tolerance

    def _hold(self, context: PlanningContext) -> tuple[np.ndarray, PlanInfo]:
        """Execute the rest action; the next step asks again (``result`` cleared: no warm start)."""
        self.result = None
        self.holding = True
        self.plan = self.rest_action.unsqueeze(0).expand(self.horizon, -1).clone()
        self.steps_since_plan = 1
        action = self.rest_action.clone()
        self.executed.append(action)
        self.previous_context = context
        info = PlanInfo(replanned=False, planning_seconds=0.0, best_cost=float("nan"), plan=self.plan.clone(), estimate=self.estimate, held=True)
        return action.numpy(), info


def _filtered(
    fn: Callable[[torch.Tensor], torch.Tensor],
    action_filter: Callable[[torch.Tensor, torch.Tensor | None], torch.Tensor],
    state: torch.Tensor | None,
) -> Callable[[torch.Tensor], torch.Tensor]:
    """``fn`` on the filtered candidates."""

    def evaluate(actions: torch.Tensor) -> torch.Tensor:
        return fn(action_filter(actions, state))

    return evaluate
