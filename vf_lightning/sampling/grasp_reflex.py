"""Gaussian movements plus the "palmar" grasp reflex (paper §5, "Grasping reflex").

The movement part of an action (``[dx, dy, dz, dyaw]``) is drawn exactly as by
:class:`~vf_lightning.sampling.gaussian.GaussianSampler`; one more dimension, the gripper
command, is set by a reflex instead of being sampled. With it, random play contains grasps
(the paper reports about 20% of trajectories with rigid objects) and planning can find them.

The reflex rule (the same in data collection and in planning):

* ``h_t`` is the wrist height the step moves to: the current height plus the step's ``dz``.
  In collection the current height is the measured ``state[height_index]``; in planning it is
  the *cumulative predicted* height ``z_0 + sum_{k<=t} dz_k`` from the given start state,
  clamped to ``z_limits`` (where the environment clips the wrist).
* **close**: whenever ``h_t < z_threshold`` the gripper command is "close".
* **hold**: once closed, the gripper stays closed while the wrist rises, so a grasped object is
  lifted and carried.
* **reopen**: at every step with the gripper closed and ``h_t >= z_threshold``, the reflex
  releases (command "open") with probability ``release_probability``; a carried object is put
  down or dropped at a random place, after on average ``1 / release_probability`` steps.
* **reopen when empty** (data collection only, like the original's touch-sensor condition):
  with ``empty_opening_below`` set, a closed gripper above the threshold whose measured
  opening ``state[opening_index]`` is below that value (fingers shut on nothing: the grasp
  missed) reopens at once instead of waiting for the random release. Planning cannot measure
  the future opening, so :meth:`GraspReflexSampler.sample` uses the random release only.
* At the start of a trajectory (``reset``) the gripper is open; at the start of planning it is
  taken as closed when ``state[opening_index] < closed_opening_below``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from vf_lightning.sampling.gaussian import DEFAULT_STD, GaussianSampler

__all__ = ["GraspReflexSampler"]


class GraspReflexSampler(GaussianSampler):
    """Gaussian Cartesian deltas plus a reflex gripper command; ``A = len(std) + 1``.

    Args:
        std: per-dimension std of the movement ``[dx, dy, dz, dyaw]`` (original defaults).
        mean: movement mean (a number or one per movement dimension); default 0.
        action_repeat: consecutive steps sharing one drawn movement (the gripper command is
            re-evaluated every step).
        low: movement lower bound(s); ``None`` = unbounded.
        high: movement upper bound(s); ``None`` = unbounded.
        z_threshold: wrist height (environment units, same frame as ``state[height_index]``)
            below which the gripper closes.
        release_probability: per-step probability that a closed gripper above the threshold
            reopens, in [0, 1]; 0 keeps it closed for the rest of the trajectory.
        height_index: index of the wrist height in the state and of ``dz`` in the movement.
        opening_index: index of the gripper opening in the state.
        closed_opening_below: at the start of planning the gripper counts as closed when
            ``state[opening_index]`` is below this; ``None`` = always start open.
        empty_opening_below: in collection, a closed gripper above the threshold with
            ``state[opening_index]`` below this holds nothing and reopens; ``None`` = off.
        z_limits: ``(low, high)`` wrist height range the cumulative predicted height is clamped
            to in planning (the environment's workspace); ``None`` = no clamping.
        open_command: value of the gripper dimension that opens the gripper.
        close_command: value of the gripper dimension that closes it.
    """

    def __init__(
        self,
        std: Sequence[float] = DEFAULT_STD,
        mean: Sequence[float] | float | None = None,
        action_repeat: int = 3,
        low: Sequence[float] | float | None = None,
        high: Sequence[float] | float | None = None,
        z_threshold: float = 0.03,
        release_probability: float = 0.1,
        height_index: int = 2,
        opening_index: int = 4,
        closed_opening_below: float | None = None,
        z_limits: tuple[float, float] | None = None,
        open_command: float = -1.0,
        close_command: float = 1.0,
        empty_opening_below: float | None = None,
    ) -> None:
        super().__init__(std=std, mean=mean, action_repeat=action_repeat, low=low, high=high)
        if not 0.0 <= release_probability <= 1.0:
            raise ValueError(f"release_probability must be in [0, 1], got {release_probability!r}")
        if not 0 <= height_index < self.movement_dim:
            raise ValueError(
                f"height_index {height_index!r} is not a movement dimension (0..{self.movement_dim - 1})"
            )
        if opening_index < 0:
            raise ValueError(f"opening_index must be >= 0, got {opening_index!r}")
        if z_limits is not None:
            z_limits = (float(z_limits[0]), float(z_limits[1]))
            if z_limits[0] > z_limits[1]:
                raise ValueError(f"z_limits must be (low, high) with low <= high, got {z_limits!r}")
        if open_command == close_command:
            raise ValueError(f"open_command and close_command must differ, both are {open_command!r}")
        self.z_threshold = float(z_threshold)
        self.release_probability = float(release_probability)
        self.height_index = int(height_index)
        self.opening_index = int(opening_index)
        self.closed_opening_below = None if closed_opening_below is None else float(closed_opening_below)
        self.empty_opening_below = None if empty_opening_below is None else float(empty_opening_below)
        self.z_limits = z_limits
        self.open_command = float(open_command)
        self.close_command = float(close_command)
        self.action_dim = self.movement_dim + 1
        self.reset()

    # ------------------------------------------------------------------ the rule
    def reflex_step(self, closed: np.ndarray, height: np.ndarray, uniform: np.ndarray) -> np.ndarray:
        """Apply the reflex rule for one step (numpy or torch booleans, any batch shape).

        Args:
            closed: gripper closed before this step.
            height: wrist height ``h_t`` this step moves to.
            uniform: U(0, 1) draws deciding the random release.

        Returns:
            Gripper closed after this step.
        """
        below = height < self.z_threshold
        release = closed & ~below & (uniform < self.release_probability)
        return below | (closed & ~release)

    def _command(self, closed):
        if isinstance(closed, torch.Tensor):
            return torch.where(closed, self.close_command, self.open_command).to(torch.float32)
        return np.where(closed, self.close_command, self.open_command)

    # ------------------------------------------------------------------ collection
    def reset(self, seed: int | None = None) -> None:
        """Start a trajectory: fresh random stream, gripper open."""
        super().reset(seed)
        self.closed = False

    def _shape_movement(self, movement: np.ndarray, height: float) -> np.ndarray:
        """Hook for subclasses: change this step's movement given the current wrist height."""
        return movement

    def _check_state(self, state: np.ndarray) -> np.ndarray:
        state = np.asarray(state, dtype=np.float64)
        if state.ndim != 1 or state.shape[0] <= self.height_index:
            raise ValueError(
                f"{type(self).__name__} needs the robot state [S] with the wrist height at index "
                f"{self.height_index}; got an array of shape {state.shape}"
            )
        return state

    def act(self, state: np.ndarray) -> np.ndarray:
        """One action ``[A]`` float32: a movement and the reflex gripper command.

        Args:
            state: ``[S]`` current robot state; ``state[height_index]`` is the wrist height.
        """
        state = self._check_state(state)
        height = float(state[self.height_index])
        movement = self._shape_movement(self._next_movement(), height)
        target = height + movement[self.height_index]
        uniform = float(self._rng.random())
        if (
            self.closed
            and self.empty_opening_below is not None
            and state.shape[0] > self.opening_index
            and state[self.opening_index] < self.empty_opening_below
        ):
            uniform = -1.0  # the grasp missed: release for sure (when above the threshold)
        self.closed = bool(self.reflex_step(np.bool_(self.closed), np.float64(target), np.float64(uniform)))
        return np.append(movement, self._command(np.bool_(self.closed))).astype(np.float32)

    # ------------------------------------------------------------------ planning
    def _shape_movement_batch(self, movement_t: torch.Tensor, height: torch.Tensor) -> torch.Tensor:
        """Batched :meth:`_shape_movement`: ``movement_t [M, d]``, ``height [M]``."""
        return movement_t

    def sample(
        self,
        num_samples: int,
        horizon: int,
        state: torch.Tensor | None = None,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """``[M, H, A]`` sequences; the last dimension is the reflex gripper command.

        Args:
            num_samples: ``M``.
            horizon: ``H``.
            state: ``[S]`` (or ``[M, S]``) robot state at the start of the plan; required,
                since the reflex acts on the cumulative height from ``state[height_index]``.
            generator: torch random generator for reproducible samples.
        """
        if state is None:
            raise ValueError(
                f"{type(self).__name__}.sample needs the current robot state [S]: the reflex is "
                f"applied to the cumulative predicted wrist height from state[{self.height_index}]"
            )
        state = torch.as_tensor(state, dtype=torch.float32)
        if state.ndim not in (1, 2) or state.shape[-1] <= self.height_index:
            raise ValueError(
                f"state must be [S] or [M, S] with the wrist height at index {self.height_index}; "
                f"got shape {tuple(state.shape)}"
            )
        device = state.device
        movement = self._sample_movement(num_samples, horizon, device, generator)
        gen_device = generator.device if generator is not None else device
        uniform = torch.rand(num_samples, horizon, generator=generator, device=gen_device).to(device)
        height = state[..., self.height_index].expand(num_samples).clone()
        closed = torch.zeros(num_samples, dtype=torch.bool, device=device)
        if self.closed_opening_below is not None and state.shape[-1] > self.opening_index:
            closed = (state[..., self.opening_index] < self.closed_opening_below).expand(num_samples).clone()
        steps, commands = [], []
        for t in range(horizon):
            move_t = self._shape_movement_batch(movement[:, t], height)
            height = height + move_t[:, self.height_index]
            if self.z_limits is not None:
                height = height.clamp(self.z_limits[0], self.z_limits[1])
            closed = self.reflex_step(closed, height, uniform[:, t])
            steps.append(move_t)
            commands.append(self._command(closed))
        return torch.cat([torch.stack(steps, dim=1), torch.stack(commands, dim=1)[..., None]], dim=-1)

    def apply_reflex(self, actions: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """The reflex as the robot's own gripper controller in planning: ``[M, H, A]`` -> ``[M, H, A]``.

        The sampler's reflex shapes only the first CEM iteration; the Gaussian refit that
        follows treats the gripper command as one more continuous dimension, so later
        iterations seldom close the gripper at the bottom of a descent and planning finds no
        grasp (measured: the simulator as the model lifted 1 of 10 blocks). The original
        planned with the reflex inside the robot's controller (its autograsp environments:
        4-d actions, the gripper closing below a height threshold). This is that rule applied
        to every candidate, so that the optimizer searches movements and the gripper follows:

        * at every step whose cumulative commanded height (from ``state[height_index]``,
          clamped to ``z_limits``) is below ``z_threshold``, the command is "close";
        * above it, a closed gripper holds while the candidate's own command is nearer
          ``close_command`` than ``open_command`` and opens otherwise (the plan can still put
          an object down); an open gripper stays open (nothing is caught in the air).

        The movement entries are returned unchanged; the gripper command is the last entry.
        """
        if actions.dim() != 3 or actions.shape[-1] != self.action_dim:
            raise ValueError(f"actions must be [M, H, A={self.action_dim}]; got {tuple(actions.shape)}")
        state = torch.as_tensor(state, dtype=torch.float32, device=actions.device)
        if state.ndim != 1 or state.shape[0] <= self.height_index:
            raise ValueError(f"state must be [S] with the wrist height at index {self.height_index}; got {tuple(state.shape)}")
        m, h = actions.shape[:2]
        height = state[self.height_index].expand(m).clone()
        closed = torch.zeros(m, dtype=torch.bool, device=actions.device)
        if self.closed_opening_below is not None and state.shape[0] > self.opening_index:
            closed[:] = bool(state[self.opening_index] < self.closed_opening_below)
        middle = 0.5 * (self.open_command + self.close_command)
        wants_closed = (actions[..., -1] > middle) if self.close_command > middle else (actions[..., -1] < middle)
        commands = []
        for t in range(h):
            height = height + actions[:, t, self.height_index].float()
            if self.z_limits is not None:
                height = height.clamp(self.z_limits[0], self.z_limits[1])
            closed = (height < self.z_threshold) | (closed & wants_closed[:, t])
            commands.append(self._command(closed))
        out = actions.clone()
        out[..., -1] = torch.stack(commands, dim=1).to(actions.dtype)
        return out

    def __repr__(self) -> str:
        return (
            f"{super().__repr__()[:-1]}, z_threshold={self.z_threshold}, "
            f"release_probability={self.release_probability})"
        )
