"""Posing an object pair in a compass arrangement ("A lies to the <direction> of B").

One function, :func:`place_arrangement`, writes a random configuration of the first two
blocks of a :class:`~vf_lightning.envs.tabletop.TabletopEnv` into its physics: A at a
given compass direction of B (the angle jittered, the distance drawn from a range), both at
random absolute positions and yaws, optional distractor cylinders, and the arm at a random
pose above the blocks. Nothing is stepped (``qpos`` + ``mj_forward``), so nothing moves, and
configurations where the two blocks' footprints come closer than ``min_gap`` (at the default
``object_scale`` 1.5 a block reaches up to ~0.15 m from its reference point, so a pair 0.12 m
apart can sit inside each other) or a block's reference point is out of frame or hidden in the
checked camera are redrawn.

Two users: the meta-training images of the few-shot goal classifier
(:mod:`vf_lightning.data.relative`) and the positive examples a ``relative`` benchmark task
hands to its goal costs (:func:`vf_lightning.envs.tasks.make_task`), so both show the same
kind of "image of success".
"""

from __future__ import annotations

import math

import numpy as np

from vf_lightning.envs.objects import lblock_footprint_gap

__all__ = ["DEFAULT_MIN_GAP", "DIRECTIONS", "place_arrangement"]

#: Default smallest distance (m) between the footprints of A and B in an arrangement.
DEFAULT_MIN_GAP = 0.01

#: Compass directions of object A relative to object B, counter-clockwise from +x (East).
DIRECTIONS: tuple[str, ...] = ("E", "NE", "N", "NW", "W", "SW", "S", "SE")

_HIDDEN_XY = (5.0, 5.0)  # where unused distractors are parked: far outside every camera


def _yaw_quat(yaw: float) -> list[float]:
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def place_arrangement(
    env,
    direction: int,
    rng: np.random.RandomState,
    *,
    distance_range: tuple[float, float] = (0.12, 0.2),
    angle_jitter_deg: float = 15.0,
    gripper_height_range: tuple[float, float] = (0.07, 0.15),
    max_distractors: int = 0,
    with_distractors: bool = False,
    visible_view: int = 0,
    max_tries: int = 1000,
    min_gap: float = DEFAULT_MIN_GAP,
) -> dict[str, np.ndarray]:
    """Draw one configuration of blocks 0 (A) and 1 (B) with A in ``direction`` of B; write it.

    Args:
        env: a ``TabletopEnv`` with at least two blocks (and ``max_distractors`` distractors
            when ``with_distractors``).
        direction: index into :data:`DIRECTIONS`.
        rng: the random source (every draw is taken from it, in a fixed order).
        distance_range: (min, max) distance between the blocks' reference points (m).
        angle_jitter_deg: the A−B angle is the direction's angle ± U(0, this) degrees.
        gripper_height_range: (min, max) fingertip height of the randomly posed arm (m).
        max_distractors: distractors per image are drawn from 1..max_distractors when
            ``with_distractors``.
        with_distractors: place distractor cylinders in this configuration.
        visible_view: camera index in which both blocks' reference points must be visible.
        max_tries: configurations drawn before giving up.
        min_gap: smallest distance (m) between A's and B's footprints in the table plane
            (:func:`~vf_lightning.envs.objects.lblock_footprint_gap`); closer configurations
            are redrawn. 0 = no check (the arrangements drawn before the check existed).

    Returns:
        ``object_xy [2, 2]``, ``object_yaw [2]``, ``distractor_xy [max_distractors, 2]`` (NaN
        where absent), ``num_distractors``, ``gripper [5]``, ``object_pixels [2, V, 2]``.

    Raises:
        ValueError: ``direction`` is not in ``0..7``, ``min_gap`` is negative, or the env has
            fewer than two blocks.
        RuntimeError: no visible, non-intersecting configuration in ``max_tries`` draws (the
            message names the distance range, ``min_gap`` and the object region).
    """
    if not 0 <= int(direction) < len(DIRECTIONS):
        raise ValueError(f"direction must be an index in 0..{len(DIRECTIONS) - 1}, got {direction!r}")
    if not min_gap >= 0:
        raise ValueError(f"min_gap must be >= 0 (m between the footprints), got {min_gap!r}")
    task, physics = env.task, env.physics
    cfg = env.config
    blocks = task.scene.blocks
    if len(blocks) < 2:
        raise ValueError(f"place_arrangement needs an env with >= 2 blocks, got {len(blocks)}")
    (x0, y0), (x1, y1) = cfg.object_region
    ids = task._indices(physics)  # body/joint addresses of the env (read-only use)
    for _attempt in range(max_tries):
        jitter = math.radians(angle_jitter_deg)
        angle = direction * math.pi / 4 + rng.uniform(-jitter, jitter)
        dist = rng.uniform(*distance_range)
        offset = dist * np.array([math.cos(angle), math.sin(angle)])
        b_lo = np.array([x0, y0]) - np.minimum(offset, 0)
        b_hi = np.array([x1, y1]) - np.maximum(offset, 0)
        if np.any(b_hi <= b_lo):
            continue
        b_xy = rng.uniform(b_lo, b_hi)
        a_xy = b_xy + offset
        yaws = rng.uniform(-np.pi, np.pi, size=2)
        if min_gap > 0 and lblock_footprint_gap(blocks[0], a_xy, yaws[0], blocks[1], b_xy, yaws[1]) < min_gap:
            continue  # the blocks would intersect (or touch)
        n_dis = int(rng.randint(1, max_distractors + 1)) if with_distractors else 0
        dis_xy = np.full((max_distractors, 2), np.nan)
        placed = [(a_xy, blocks[0].radius), (b_xy, blocks[1].radius)]
        ok = True
        for k in range(n_dis):
            r = task.scene.distractors[k].radius
            for _ in range(200):
                p = rng.uniform([x0, y0], [x1, y1])
                if all(np.linalg.norm(p - q) > r + rq + 0.01 for q, rq in placed):
                    break
            else:
                ok = False
                break
            dis_xy[k] = p
            placed.append((p, r))
        if not ok:
            continue
        lo, hi = np.asarray(cfg.workspace_low), np.asarray(cfg.workspace_high)
        g_xy = rng.uniform(lo[:2], hi[:2])
        g_z = rng.uniform(*gripper_height_range)
        g_yaw = rng.uniform(-cfg.yaw_range, cfg.yaw_range)
        physics.set_gripper(np.array([g_xy[0], g_xy[1], g_z]), float(g_yaw), closed=bool(rng.rand() < 0.5))
        q = physics.data.qpos
        heights = [b.height for b in blocks] + [d.height for d in task.scene.distractors]
        for i, adr in enumerate(ids["object_qadr"]):
            if i < 2:
                xy, yaw = (a_xy, b_xy)[i], yaws[i]
            else:
                k = i - 2
                xy = dis_xy[k] if k < n_dis else np.asarray(_HIDDEN_XY) + 0.2 * k
                yaw = 0.0
            q[adr : adr + 3] = [xy[0], xy[1], heights[i] / 2]
            q[adr + 3 : adr + 7] = _yaw_quat(float(yaw))
        physics.data.qvel[:] = 0.0
        physics.forward()
        gt = env.ground_truth()
        if not bool(gt.object_visible[:2, visible_view].all()):
            continue
        return {
            "object_xy": np.stack([a_xy, b_xy]).astype(np.float32),
            "object_yaw": yaws.astype(np.float32),
            "distractor_xy": dis_xy.astype(np.float32),
            "num_distractors": np.int8(n_dis),
            "gripper": gt.gripper.astype(np.float32),
            "object_pixels": gt.object_pixels[:2].astype(np.float32),
        }
    raise RuntimeError(
        f"could not place a visible pair in direction {DIRECTIONS[direction]} after {max_tries} tries "
        f"(distance_range={tuple(distance_range)}, min_gap={min_gap}, object region x=[{x0}, {x1}], y=[{y0}, {y1}])"
    )
