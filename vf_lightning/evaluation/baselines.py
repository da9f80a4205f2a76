"""Non-planning rows of the benchmark: random actions and the calibrated-camera baseline.

* :func:`run_random_actions` — the play-data sampler's own actions (the "random" row: what the
  robot does without a goal; the floor every planner must clear).
* :func:`run_calibrated_camera` — the paper's hand-engineered baseline (§7.5): with the
  simulator's exact camera matrices it deprojects the designated and goal pixels into the
  workspace and executes a pick-carry-place (or, without a gripper, a straight push) open
  loop (:class:`vf_lightning.envs.scripted.CalibratedCameraBaseline`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vf_lightning.base import Sampler

__all__ = ["run_calibrated_camera", "run_random_actions"]


def run_random_actions(env: Any, timestep: Any, sampler: Sampler, max_steps: int, seed: int) -> Any:
    """Execute ``max_steps`` actions of ``sampler`` (reset with ``seed``); return the last timestep."""
    sampler.reset(seed)
    for _ in range(max_steps):
        timestep = env.step(sampler.act(np.asarray(timestep.observation["state"])))
    return timestep


def run_calibrated_camera(
    env: Any,
    timestep: Any,
    designated_pixels: np.ndarray,
    goal_pixels: np.ndarray,
    designated_object: int,
    max_steps: int,
    goal_height: float | None = None,
    **options: Any,
) -> tuple[Any, int]:
    """Plan the open-loop baseline once from the first frame and execute it (at most ``max_steps``).

    Args:
        env: the :class:`~vf_lightning.envs.tabletop.TabletopEnv` at the task's start.
        timestep: its current timestep.
        designated_pixels: ``[V, P, 2]``; the first designated pixel (the object to move) is used.
        goal_pixels: ``[V, P, 2]``.
        designated_object: index of that object (its yaw orients the grasp: GT calibration).
        max_steps: the episode's action budget; a shorter plan is followed by rest actions.
        goal_height: placing height (3D tasks), or ``None``.
        **options: fields of :class:`~vf_lightning.envs.scripted.CalibratedCameraBaseline`.

    Returns:
        ``(last timestep, planned steps)``.
    """
    from vf_lightning.envs.scripted import CalibratedCameraBaseline

    gt = env.ground_truth()
    baseline = CalibratedCameraBaseline(env.config, **options)
    plan = baseline.plan(
        env.physics.targets,
        np.asarray(designated_pixels)[:, 0],
        np.asarray(goal_pixels)[:, 0],
        gt.camera_matrices,
        object_yaw=float(gt.object_yaws[designated_object]),
        goal_height=goal_height,
    )
    rest = np.zeros(env.config.action_dim)
    if "grasp" in env.config.action_names:  # rest with the fingers as the plan left them
        rest[env.config.action_names.index("grasp")] = plan[-1][env.config.action_names.index("grasp")] if len(plan) else -1.0
    for t in range(max_steps):
        timestep = env.step(plan[t] if t < len(plan) else rest)
    return timestep, len(plan)
