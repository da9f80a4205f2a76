"""Object-directed pushes mixed into Gaussian play: more contact per trajectory.

Random Gaussian play rarely touches a block: in the push data set (2 blocks, 29 actions per
trajectory) an object moves in about 8-13 % of the (step, object) pairs, so a video predictor
trained on it sees few pushes per gradient step, and the planner's failures are pushes it
gets wrong (benchmarks/planning_results.md, sessions 10, 18, 34). This sampler keeps the
Gaussian play of :class:`~vf_lightning.sampling.gaussian.GaussianSampler` ("wander") and, at
each decision (every ``action_repeat`` steps) of wandering, starts with probability
``push_probability`` a straight poke at a block:

* the push line starts at the gripper and points at the block's reference point, turned by an
  angle drawn uniformly from ``[-max_angle, max_angle]``, so pushes hit the block centrally,
  off centre (the block turns) or miss it narrowly (nothing moves): the model sees both
  sides of the contact boundary;
* the gripper moves along that line at a speed drawn from ``speed`` (m per step) until it has
  gone the distance to the block plus an overshoot drawn from ``overshoot`` (m), rounded up to
  whole decisions; then it wanders again.

The block positions come from the simulator: collection calls :meth:`observe` with the
ground truth of the current state before every :meth:`act`. This is a data-collection device
of the simulator (like the grasp reflex's touch condition, it uses what a real robot would get
from a detector). In planning there are no block positions, and :meth:`sample` draws the
wander Gaussian, the distribution the planner's first iteration explores.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from vf_lightning.sampling.gaussian import GaussianSampler

__all__ = ["ObjectPushSampler"]


def _range(name: str, value: Sequence[float], low_bound: float) -> tuple[float, float]:
    """``(low, high)`` floats with ``low_bound <= low <= high``, or a ValueError naming ``name``."""
    try:
        low, high = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be two numbers [low, high], got {value!r}") from None
    if not (math.isfinite(low) and math.isfinite(high)) or low < low_bound or low > high:
        raise ValueError(f"{name} must be [low, high] with {low_bound} <= low <= high, got {[low, high]}")
    return low, high


class ObjectPushSampler(GaussianSampler):
    """Gaussian play with straight pokes at the blocks (collection); the Gaussian in planning.

    Args:
        std: per-dimension std of the wander Gaussian (its length sets ``A``), as
            :class:`GaussianSampler`; the push data set's is ``[0.05, 0.05]``.
        mean: wander mean (a number or ``A`` numbers); default 0.
        action_repeat: consecutive steps sharing one decision; pushes start and end on
            decision boundaries.
        low: per-dimension lower action bound (a push's step is shrunk along its line to fit).
        high: per-dimension upper action bound.
        push_probability: chance in [0, 1] that a wander decision starts a push instead.
        speed: ``[low, high]`` gripper speed along the push line (m per step), drawn per push.
        max_angle: the push line is the gripper-to-block bearing turned by U(-max_angle,
            max_angle) radians, ``0 <= max_angle <= pi``.
        overshoot: ``[low, high]`` distance (m) the push goes past the block's reference point.
        xy_indices: the action dimensions that are ``dx`` and ``dy``.
        state_xy_indices: the entries of the robot state that are the gripper's ``x`` and ``y``.
        include_distractors: also push distractor objects (default: task objects only).
    """

    def __init__(
        self,
        std: Sequence[float] = (0.05, 0.05),
        mean: Sequence[float] | float | None = None,
        action_repeat: int = 3,
        low: Sequence[float] | float | None = (-0.05, -0.05),
        high: Sequence[float] | float | None = (0.05, 0.05),
        push_probability: float = 0.5,
        speed: Sequence[float] = (0.02, 0.05),
        max_angle: float = 0.5,
        overshoot: Sequence[float] = (0.02, 0.08),
        xy_indices: Sequence[int] = (0, 1),
        state_xy_indices: Sequence[int] = (0, 1),
        include_distractors: bool = False,
    ) -> None:
        super().__init__(std=std, mean=mean, action_repeat=action_repeat, low=low, high=high)
        if isinstance(push_probability, bool) or not 0.0 <= float(push_probability) <= 1.0:
            raise ValueError(f"push_probability must be a number in [0, 1], got {push_probability!r}")
        if not 0.0 <= float(max_angle) <= math.pi:
            raise ValueError(f"max_angle must be in [0, pi] radians, got {max_angle!r}")
        self.speed = _range("speed", speed, 0.0)
        if self.speed[1] <= 0.0:
            raise ValueError(f"speed must allow a positive speed, got {list(self.speed)}")
        self.overshoot = _range("overshoot", overshoot, 0.0)
        xy = [int(i) for i in xy_indices]
        if len(xy) != 2 or len(set(xy)) != 2 or not all(0 <= i < self.movement_dim for i in xy):
            raise ValueError(
                f"xy_indices must be two different action dimensions in 0..{self.movement_dim - 1}, got {list(xy_indices)}"
            )
        sxy = [int(i) for i in state_xy_indices]
        if len(sxy) != 2 or len(set(sxy)) != 2 or min(sxy) < 0:
            raise ValueError(f"state_xy_indices must be two different state entries >= 0, got {list(state_xy_indices)}")
        self.push_probability = float(push_probability)
        self.max_angle = float(max_angle)
        self.xy_indices = xy
        self.state_xy_indices = sxy
        self.include_distractors = bool(include_distractors)
        self.reset()

    # ------------------------------------------------------------------ collection
    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self._objects: np.ndarray | None = None  # [N, 2] xy of the pushable objects
        self._push_steps_left = 0
        self._push_action = np.zeros(self.movement_dim)
        self.pushing = False  #: whether the last :meth:`act` was part of a push

    def observe(self, ground_truth: Mapping[str, np.ndarray]) -> None:
        """Take the objects' positions from the simulator's ground truth of the current state
        (``object_positions`` ``[N, 3]``; ``is_distractor`` ``[N]`` if present)."""
        if "object_positions" not in ground_truth:
            raise ValueError(
                f"ObjectPushSampler.observe needs the ground truth's 'object_positions', got keys {sorted(ground_truth)}"
            )
        positions = np.asarray(ground_truth["object_positions"], dtype=np.float64).reshape(-1, 3)[:, :2]
        if not self.include_distractors and "is_distractor" in ground_truth:
            positions = positions[~np.asarray(ground_truth["is_distractor"], dtype=bool).reshape(-1)]
        self._objects = positions

    def _fit_to_bounds(self, movement: np.ndarray) -> np.ndarray:
        """Shrink the push's x/y step until it is inside the action bounds (keeping its direction,
        which per-dimension clipping would turn), then clip the other dimensions."""
        scale = 1.0
        for i in self.xy_indices:
            if movement[i] > self.high[i]:
                scale = min(scale, max(self.high[i], 0.0) / movement[i])
            elif movement[i] < self.low[i]:
                scale = min(scale, min(self.low[i], 0.0) / movement[i])
        movement = movement.copy()
        movement[self.xy_indices] *= scale
        return np.clip(movement, self.low, self.high)

    def _start_push(self, gripper_xy: np.ndarray) -> np.ndarray:
        """Draw a push at one of the objects; return its per-step movement and set its length."""
        target = self._objects[self._rng.integers(len(self._objects))]
        offset = target - gripper_xy
        distance = float(np.hypot(*offset))
        bearing = math.atan2(offset[1], offset[0]) + self._rng.uniform(-self.max_angle, self.max_angle)
        speed = self._rng.uniform(*self.speed)
        movement = self.mean.copy()
        movement[self.xy_indices[0]] = speed * math.cos(bearing)
        movement[self.xy_indices[1]] = speed * math.sin(bearing)
        movement = self._fit_to_bounds(movement)
        along = float(np.hypot(movement[self.xy_indices[0]], movement[self.xy_indices[1]]))
        travel = distance + self._rng.uniform(*self.overshoot)
        steps = max(1, math.ceil(travel / max(along, 1e-9)))
        self._push_steps_left = self.action_repeat * math.ceil(steps / self.action_repeat)
        return movement

    def act(self, state: np.ndarray) -> np.ndarray:
        """One action ``[A]`` float32; :meth:`observe` must have been given the scene first."""
        if self._objects is None:
            raise ValueError(
                "ObjectPushSampler.act needs the object positions: call observe(ground_truth) first "
                "(collection does so before every step)"
            )
        state = np.asarray(state, dtype=np.float64).reshape(-1)
        if max(self.state_xy_indices) >= state.size:
            raise ValueError(
                f"state has {state.size} entries but state_xy_indices is {self.state_xy_indices}"
            )
        if self._push_steps_left == 0 and self._step % self.action_repeat == 0:
            if self.push_probability > 0 and len(self._objects) and self._rng.uniform() < self.push_probability:
                self._push_action = self._start_push(state[self.state_xy_indices])
        if self._push_steps_left > 0:
            self._push_steps_left -= 1
            self._step += 1
            self.pushing = True
            return self._push_action.astype(np.float32)
        self.pushing = False
        return self._next_movement().astype(np.float32)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(std={self.std.tolist()}, action_repeat={self.action_repeat}, "
            f"push_probability={self.push_probability}, speed={list(self.speed)}, max_angle={self.max_angle}, "
            f"overshoot={list(self.overshoot)})"
        )
