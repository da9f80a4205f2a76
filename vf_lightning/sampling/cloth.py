"""Cloth-folding sampler: the grasp reflex plus reduced lateral motion near the table.

Paper appendix "Improved Action Sampling Distributions for Data Collection": with plain
Gaussian or reflex actions, cloth gets tangled when the closed gripper drags it sideways along
the table. This sampler keeps the reflex of
:class:`~vf_lightning.sampling.grasp_reflex.GraspReflexSampler` and, whenever the wrist is
below ``near_table_height`` at the start of a step, scales that step's lateral movement
(``dx``, ``dy``) by ``lateral_scale``. The gripper therefore mostly goes straight down, grasps,
lifts, and moves the cloth while it is lifted, which folds it over rather than rolling it up.
In planning the same rule uses the cumulative predicted height from the start state.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from vf_lightning.sampling.gaussian import DEFAULT_STD
from vf_lightning.sampling.grasp_reflex import GraspReflexSampler

__all__ = ["ClothSampler"]


class ClothSampler(GraspReflexSampler):
    """Grasp reflex + lateral motion scaled by ``lateral_scale`` below ``near_table_height``.

    Args:
        std: per-dimension std of the movement ``[dx, dy, dz, dyaw]``.
        mean: movement mean; default 0.
        action_repeat: consecutive steps sharing one drawn movement.
        low: movement lower bound(s); ``None`` = unbounded.
        high: movement upper bound(s); ``None`` = unbounded.
        z_threshold: wrist height below which the gripper closes.
        release_probability: per-step release probability of a closed gripper above the
            threshold.
        near_table_height: wrist height below which lateral motion is reduced; must be
            >= ``z_threshold``.
        lateral_scale: factor in [0, 1] applied to ``dx`` and ``dy`` near the table.
        lateral_indices: movement dimensions that count as lateral.
        height_index: index of the wrist height in the state and of ``dz`` in the movement.
        opening_index: index of the gripper opening in the state.
        closed_opening_below: start-of-plan gripper counts as closed below this opening.
        z_limits: ``(low, high)`` clamp of the cumulative predicted height in planning.
        open_command: gripper-dimension value that opens.
        close_command: gripper-dimension value that closes.
        empty_opening_below: in collection, reopen a closed, lifted gripper holding nothing.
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
        near_table_height: float = 0.06,
        lateral_scale: float = 0.25,
        lateral_indices: Sequence[int] = (0, 1),
        height_index: int = 2,
        opening_index: int = 4,
        closed_opening_below: float | None = None,
        z_limits: tuple[float, float] | None = None,
        open_command: float = -1.0,
        close_command: float = 1.0,
        empty_opening_below: float | None = None,
    ) -> None:
        super().__init__(
            std=std,
            mean=mean,
            action_repeat=action_repeat,
            low=low,
            high=high,
            z_threshold=z_threshold,
            release_probability=release_probability,
            height_index=height_index,
            opening_index=opening_index,
            closed_opening_below=closed_opening_below,
            z_limits=z_limits,
            open_command=open_command,
            close_command=close_command,
            empty_opening_below=empty_opening_below,
        )
        if not 0.0 <= lateral_scale <= 1.0:
            raise ValueError(f"lateral_scale must be in [0, 1], got {lateral_scale!r}")
        if near_table_height < z_threshold:
            raise ValueError(
                f"near_table_height ({near_table_height!r}) must be >= z_threshold ({z_threshold!r})"
            )
        indices = [int(i) for i in lateral_indices]
        bad = [i for i in indices if not 0 <= i < self.movement_dim or i == self.height_index]
        if bad:
            raise ValueError(
                f"lateral_indices {bad} are not lateral movement dimensions (0..{self.movement_dim - 1}, "
                f"excluding the height index {self.height_index})"
            )
        self.near_table_height = float(near_table_height)
        self.lateral_scale = float(lateral_scale)
        self.lateral_indices = indices
        self._scale = np.ones(self.movement_dim)
        self._scale[indices] = self.lateral_scale

    def _shape_movement(self, movement: np.ndarray, height: float) -> np.ndarray:
        if height < self.near_table_height:
            movement = movement * self._scale
        return np.clip(movement, self.low, self.high)

    def _shape_movement_batch(self, movement_t: torch.Tensor, height: torch.Tensor) -> torch.Tensor:
        scale = torch.as_tensor(self._scale, dtype=movement_t.dtype, device=movement_t.device)
        near = (height < self.near_table_height)[:, None]
        low = torch.as_tensor(self.low, dtype=movement_t.dtype, device=movement_t.device)
        high = torch.as_tensor(self.high, dtype=movement_t.dtype, device=movement_t.device)
        return torch.clamp(torch.where(near, movement_t * scale, movement_t), min=low, max=high)
