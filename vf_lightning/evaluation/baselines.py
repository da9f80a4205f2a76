"""Non-planning rows of the benchmark: random actions and the calibrated-camera baseline.

* :func:`run_random_actions` — the play-data sampler's own actions (the "random" row: what the
  robot does without a goal; the floor every planner must clear).
* :func:`run_calibrated_camera` — the paper's hand-engineered baseline (§7.5): with the
  simulator's exact camera matrices it deprojects the designated and goal pixels into the
  workspace and executes a pick-carry-place (or, without a gripper, a straight push) open
  loop (:func:`vf_lightning.envs.tasks.scripted_baseline`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vf_lightning.base import Sampler

__all__ = ["run_calibrated_camera", "run_random_actions"]


def run_random_actions(env: Any, timestep: Any, sampler: Sampler, max_steps: int, seed: int) -> Any:
    """Execute ``max_steps`` actions of ``sampler`` (reset with ``seed``); return the last timestep.

    As in data collection (:func:`vf_lightning.data.collect.collect_trajectory`), a sampler
    with its own :meth:`~vf_lightning.base.Sampler.observe` (``object_push`` steers toward
    the blocks) is given the simulator's ground truth before every action; samplers that keep
    the base class's no-op are not (their actions do not depend on it).
    """
    observe = getattr(type(sampler), "observe", None)
    observes = observe is not None and observe is not Sampler.observe
    sampler.reset(seed)
    for _ in range(max_steps):
        if observes:
            sampler.observe(env.ground_truth().as_dict())
        timestep = env.step(sampler.act(np.asarray(timestep.observation["state"])))
    return timestep


def run_calibrated_camera(env: Any, task: Any, max_steps: int, **options: Any) -> Any:
    """The calibrated-camera baseline on ``task`` from its start, ``max_steps`` steps in all.

    Delegates to :func:`vf_lightning.envs.tasks.scripted_baseline` (the environment owns the
    camera calibration and the family-specific grasp/push plans); ``options`` are fields of
    :class:`~vf_lightning.envs.scripted.CalibratedCameraBaseline`. Returns the last timestep.
    """
    from vf_lightning.envs.tasks import scripted_baseline

    steps = scripted_baseline(env, task, max_steps=max_steps, **options)
    return steps[-1] if steps else task.timestep
