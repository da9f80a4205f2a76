"""Benchmark task specs for the tabletop: five families, goals in pixels and images, metrics.

A task spec (:class:`TaskSpec`) is what the paper gives the planner (§4-5): an initial scene
(seeded), **designated pixels** per view (where chosen points are now), **goal pixels** per
view (where they should be), and a **goal image** per view rendered by placing the objects at
their goal poses (for registration and goal-image costs). The simulator's world-space goal
stays with the spec for scoring only.

Families (``make_task(family, env, seed)``):

``push``
    one object to a goal displaced 0.2-0.25 of the arena width in a random direction (the
    original benchmark). Success: final xy distance of its reference point < ``threshold``.
``multiobj``
    move object 0 like ``push`` while object 1 stays (its goal = its start). Success: both
    within ``threshold``.
``relative``
    put object 0 in compass direction ``d`` of object 1 (E, NE, N, NW, W, SW, S, SE; E = +x,
    N = +y = away from the front camera); the goal pose lies ``relative_distance`` away, or
    up to ``relative_max_distance`` where object 0 at its goal pose would otherwise touch
    object 1 (its footprint keeps ``DEFAULT_MIN_GAP`` from object 1's).
    Success: the pair's direction falls in ``d``'s 45 degree sector and the two are 0.05-0.2 m
    apart (paper: "correctly positioned relative to the other").
``lift``
    grasp object 0 and hold it at a 3D goal (xy displaced like ``push``, 6-12 cm up): needs
    ``action_space="xyz_yaw_grasp"`` and benefits from two views. Success: 3D distance <
    ``threshold``.
``cloth_fold``
    fold the cloth in half: the midpoint of one edge onto the opposite edge's midpoint
    (``cloth_points="corners"``: its two corners onto the opposite corners). The goal image
    shows the sheet folded. Success: every designated point within ``threshold``.

Metrics (:meth:`TaskSpec.evaluate`): world distances (m) and the same in pixels of the first
camera scaled to a 64-pixel-wide image (``pixel_distance``), so results compare with the
paper's "closer than 15 pixels" criterion; ``threshold_pixels`` is the world threshold
expressed that way at the goal.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from typing import Any

import dm_env
import numpy as np

from vf_lightning.envs import cameras as cams
from vf_lightning.envs.arrangements import DEFAULT_MIN_GAP, DIRECTIONS, place_arrangement
from vf_lightning.envs.objects import lblock_footprint_gap, lblock_outline_distance
from vf_lightning.envs.scripted import CalibratedCameraBaseline, grasp_yaw
from vf_lightning.envs.tabletop import CLOTH_POINT_NAMES, SimState, TabletopEnv

__all__ = [
    "DIRECTIONS",
    "FAMILIES",
    "TaskSpec",
    "direction_sector",
    "make_task",
    "push_start_geometry",
    "scripted_baseline",
    "scripted_plan",
]

FAMILIES = ("push", "multiobj", "relative", "lift", "cloth_fold")

#: the default band (m) of the pair's distance in which a ``relative`` task succeeds
RELATIVE_SUCCESS_RANGE = (0.05, 0.2)

#: the :func:`make_task` options each family reads (another one would be accepted and ignored)
FAMILY_OPTIONS: dict[str, tuple[str, ...]] = {
    "push": ("threshold", "displacement"),
    "multiobj": ("threshold", "displacement"),
    "lift": ("threshold", "displacement", "lift_height"),
    "relative": ("relative_distance", "relative_max_distance", "num_goal_examples", "example_distance_range",
                 "relative_success_range"),
    "cloth_fold": ("threshold", "cloth_points"),
}


def direction_sector(offset_xy: np.ndarray) -> int:
    """Index into :data:`DIRECTIONS` of the 45 degree sector containing ``offset_xy``."""
    angle = float(np.arctan2(offset_xy[1], offset_xy[0]))
    return int(np.round(angle / (np.pi / 4))) % 8


@dataclass
class TaskSpec:
    """One benchmark task. ``V`` views, ``P`` designated points.

    Attributes:
        family: one of :data:`FAMILIES`.
        seed: the scene seed (``env.reset(seed=seed)`` rebuilds the initial scene).
        timestep: the initial ``dm_env.TimeStep`` (its observation is the start image).
        initial_state: :class:`SimState` at the start (``env.set_sim_state`` restores it).
        designated_objects: ``[P]`` indices into ``GroundTruth.point_pixels`` /
            ``point_positions`` (objects first, then cloth points) of the designated points;
            for rigid families these are object indices (``GroundTruth.object_pixels``).
        designated_pixels: ``[V, P, 2]`` float (row, col) of those points at the start.
        goal_pixels: ``[V, P, 2]`` float where they should end up.
        goal_positions: ``[P, 3]`` world goals of the points (scoring only).
        moving: ``[P]`` bool, False for points that must stay where they are.
        goal_images: ``[V, H, W, 3]`` uint8, the scene with the objects at their goal poses
            (same layout as observations).
        threshold: success distance (m).
        threshold_pixels: ``threshold`` in first-camera pixels at 64-px width.
        planar: distances in x, y only (True) or in 3D.
        direction: ``relative`` only: index into :data:`DIRECTIONS`.
        info: family-specific extras (e.g. grasp yaw, the folded edge).
        goal_examples: ``[K, V, H, W, 3]`` uint8 or ``None``: a few images of success other
            than the goal image, for goal costs that learn the goal from examples (the
            classifier, the DSAE distance). ``relative`` tasks: the task's own pair in the
            task's direction at random absolute positions, yaws and arm poses (paper §VII-C:
            five positive examples); ``None`` for the other families.
    """

    family: str
    seed: int
    timestep: dm_env.TimeStep
    initial_state: SimState
    designated_objects: list[int]
    designated_pixels: np.ndarray
    goal_pixels: np.ndarray
    goal_positions: np.ndarray
    moving: np.ndarray
    goal_images: np.ndarray
    threshold: float
    threshold_pixels: float
    planar: bool = True
    direction: int | None = None
    info: dict[str, Any] = field(default_factory=dict)
    goal_examples: np.ndarray | None = None

    @property
    def start_images(self) -> np.ndarray:
        """``[V, H, W, 3]`` uint8 first observation."""
        return self.timestep.observation["images"]

    def identity(self) -> str:
        """16 hex digits of a sha256 over what the task is: its family and seed, the start
        state (simulator state and images), the goal (images, pixels, world positions, which
        points move, threshold) and the success examples. Two builds of one task agree; a
        change of code or settings that changes the task changes it."""
        h = hashlib.sha256(f"{self.family}:{self.seed}:{self.threshold!r}:{self.direction!r}".encode())
        for name, value in (
            ("physics", self.initial_state.physics),
            ("start_images", self.start_images),
            ("goal_images", self.goal_images),
            ("designated_objects", np.asarray(self.designated_objects, dtype=np.int64)),
            ("designated_pixels", self.designated_pixels),
            ("goal_pixels", self.goal_pixels),
            ("goal_positions", self.goal_positions),
            ("moving", self.moving),
            ("goal_examples", self.goal_examples),
        ):
            h.update(name.encode())
            if value is not None:
                array = np.ascontiguousarray(value)
                h.update(f"{array.dtype.str}{array.shape}".encode())
                h.update(array.tobytes())
        return h.hexdigest()[:16]

    def evaluate(self, env: TabletopEnv) -> dict[str, Any]:
        """Score the env's current state against the goal.

        Returns a dict with ``success`` (bool, world criterion), ``distance`` (mean world
        distance of the designated points to their goals, m), ``pixel_distance`` (mean
        first-camera pixel distance at 64-px width), ``success_pixels`` (every point within
        ``threshold_pixels``), ``distances`` ``[P]``, ``pixel_distances`` ``[V, P]`` (64-px
        scale) and, for ``relative``, ``direction_reached`` and ``pair_distance``.
        """
        gt = env.ground_truth()
        pos = gt.point_positions[self.designated_objects]
        diff = pos - self.goal_positions
        if self.planar:
            diff = diff[:, :2]
        distances = np.linalg.norm(diff, axis=-1)
        pix = gt.point_pixels[self.designated_objects].transpose(1, 0, 2)  # [V, P, 2]
        scale = 64.0 / env.config.image_width
        pixel_distances = np.linalg.norm(pix - self.goal_pixels, axis=-1) * scale
        out: dict[str, Any] = {
            "distance": float(distances.mean()),
            "distances": distances,
            "pixel_distance": float(pixel_distances[0].mean()),
            "pixel_distances": pixel_distances,
            "success_pixels": bool(np.all(pixel_distances[0] < self.threshold_pixels)),
        }
        if self.family == "relative":
            a, b = self.info["pair"]
            offset = gt.object_positions[a, :2] - gt.object_positions[b, :2]
            pair = float(np.linalg.norm(offset))
            reached = direction_sector(offset)
            out["direction_reached"] = reached
            out["pair_distance"] = pair
            lo, hi = self.info.get("success_range", RELATIVE_SUCCESS_RANGE)
            out["success"] = bool(reached == self.direction and lo <= pair <= hi)
        else:
            out["success"] = bool(np.all(distances < self.threshold))
        return out


# ---------------------------------------------------------------------------------- helpers
def _check_env(env: TabletopEnv, family: str, min_objects: int, **needs: Any) -> None:
    cfg = env.config
    if family not in FAMILIES:
        raise ValueError(f"unknown task family {family!r}; choose one of {list(FAMILIES)}")
    if cfg.num_objects < min_objects:
        raise ValueError(
            f"task family {family!r} needs num_objects >= {min_objects}, the env has "
            f"num_objects={cfg.num_objects}"
        )
    for key, value in needs.items():
        if getattr(cfg, key) != value:
            raise ValueError(
                f"task family {family!r} needs {key}={value!r}, the env has "
                f"{key}={getattr(cfg, key)!r}"
            )


def _displaced_goal(
    env: TabletopEnv,
    rng: np.random.RandomState,
    start_xy: np.ndarray,
    others_xy: np.ndarray,
    fraction: tuple[float, float],
) -> np.ndarray:
    """A goal ``fraction`` of the arena width away from ``start_xy``, inside the object region
    and clear of the other objects."""
    cfg = env.config
    (x0, y0), (x1, y1) = cfg.object_region
    for _ in range(500):
        dist = rng.uniform(*fraction) * cfg.arena
        angle = rng.uniform(-np.pi, np.pi)
        goal = start_xy + dist * np.array([np.cos(angle), np.sin(angle)])
        if not (x0 <= goal[0] <= x1 and y0 <= goal[1] <= y1):
            continue
        if (
            len(others_xy)
            and np.min(np.linalg.norm(others_xy - goal, axis=1)) < 0.75 * cfg.min_spacing
        ):
            continue
        return goal
    raise ValueError(
        f"no goal {fraction} x arena ({cfg.arena} m) away from {start_xy.round(3).tolist()} fits "
        f"in the object region x=[{x0}, {x1}], y=[{y0}, {y1}]"
    )


def _threshold_pixels(
    env: TabletopEnv, matrix: np.ndarray, goal: np.ndarray, threshold: float
) -> float:
    """Mean first-camera pixel length (64-px scale) of ``threshold`` metres around ``goal``."""
    centre, _ = cams.project(goal, matrix)
    lengths = []
    for angle in np.linspace(0, np.pi, 4, endpoint=False):
        p = goal + threshold * np.array([np.cos(angle), np.sin(angle), 0.0])
        px, _ = cams.project(p, matrix)
        lengths.append(np.linalg.norm(px - centre))
    return float(np.mean(lengths) * 64.0 / env.config.image_width)


def _render_goal(env: TabletopEnv, place) -> np.ndarray:
    """Render with ``place(env)`` applied, then restore the exact simulator state."""
    saved = env.get_sim_state()
    place(env)
    env.physics.forward()
    images = env.render()
    env.set_sim_state(saved)
    return images


def _render_examples(
    env: TabletopEnv, direction: int, seed: int, count: int, distance_range: tuple[float, float],
    success_range: tuple[float, float] = RELATIVE_SUCCESS_RANGE,
) -> tuple[np.ndarray, np.ndarray]:
    """``[count, V, H, W, 3]`` renders of the pair in ``direction`` (random poses and arm) and
    the pair's reference points ``[count, 2, 2]`` in them, then the exact simulator state
    restored. Both blocks are visible in the first camera."""
    lo, hi = (float(v) for v in distance_range)
    band_lo, band_hi = success_range
    if not band_lo <= lo <= hi <= band_hi:
        raise ValueError(
            f"example_distance_range must satisfy {band_lo:g} <= min <= max <= {band_hi:g} m (the relative "
            f"family's success band), got {tuple(distance_range)!r}"
        )
    saved = env.get_sim_state()
    rng = np.random.RandomState([int(seed) % (2**32), 104729])
    images, points = [], []
    try:
        for _ in range(int(count)):
            points.append(place_arrangement(env, direction, rng, distance_range=(lo, hi))["object_xy"])
            images.append(env.render())
    finally:
        env.set_sim_state(saved)
    return np.stack(images), np.stack(points)


def _fold_vertices(vertices: np.ndarray, n: int, edge: str, radius: float) -> np.ndarray:
    """Cloth vertices folded in half: the ``edge`` half mirrored onto the other half, on top."""
    grid = vertices.reshape(n, n, 3).copy()
    if edge in ("j0", "j1"):
        grid = grid.transpose(1, 0, 2)
    if edge in ("i1", "j1"):
        grid = grid[::-1]
    out = grid.copy()
    for i in range(n // 2 + (n % 2)):
        mirror = n - 1 - i
        if i == mirror:
            out[i, :, 2] = grid[i, :, 2] + radius  # the fold line
            continue
        out[i] = grid[mirror]
        out[i, :, 2] = grid[mirror, :, 2] + 2.0 * radius
    if edge in ("i1", "j1"):
        out = out[::-1]
    if edge in ("j0", "j1"):
        out = out.transpose(1, 0, 2)
    return out.reshape(-1, 3)


# ------------------------------------------------------------------------------------- main
def make_task(
    family: str,
    env: TabletopEnv,
    seed: int,
    threshold: float | None = None,
    displacement: tuple[float, float] = (0.2, 0.25),
    relative_distance: float = 0.12,
    lift_height: tuple[float, float] = (0.06, 0.12),
    cloth_points: str = "edge",
    num_goal_examples: int = 5,
    example_distance_range: tuple[float, float] = (0.1, 0.18),
    relative_max_distance: float = 0.18,
    relative_success_range: tuple[float, float] = RELATIVE_SUCCESS_RANGE,
) -> TaskSpec:
    """Reset ``env`` to the scene of ``seed`` and build a task of ``family`` on it.

    The env is left at the task's initial state (``spec.timestep``). Goal randomness comes
    from ``seed`` too, so ``make_task(f, env, s)`` is deterministic.

    Args:
        family: one of :data:`FAMILIES`.
        env: a :class:`TabletopEnv` whose config suits the family (checked; the error names
            the setting).
        seed: scene and goal seed.
        threshold: success distance (m); default 0.05 (0.04 for ``cloth_fold``).
        displacement: goal displacement as a fraction of the arena width (push/multiobj/lift).
        relative_distance: distance of the ``relative`` goal pose from the anchor (m).
        relative_max_distance: ``relative`` only: where object 0 at ``relative_distance``
            (with its current yaw) would come within ``DEFAULT_MIN_GAP`` of object 1's
            footprint, the goal moves out in 0.01 m steps up to this distance (m); a direction
            whose goal still touches object 1 or leaves the object region is not chosen.
        lift_height: range of the ``lift`` goal's reference-point height (m).
        cloth_points: ``cloth_fold`` designations: ``"edge"`` (the folded edge's midpoint to
            the opposite edge's midpoint, P = 1) or ``"corners"`` (its two corners onto the
            opposite corners, P = 2).
        num_goal_examples: ``relative`` only: positive examples rendered into
            ``TaskSpec.goal_examples`` (paper: 5; 0 = none).
        example_distance_range: ``relative`` only: (min, max) distance of the pair in those
            examples (m); inside the success band.
        relative_success_range: ``relative`` only: (min, max) distance of the pair (m) within
            which the task succeeds (with A in the direction's 45 degree sector of B); the goal
            distances (``relative_distance`` to ``relative_max_distance``) must lie in it.
    """
    if family not in FAMILIES:
        raise ValueError(f"unknown task family {family!r}; choose one of {list(FAMILIES)}")
    if int(num_goal_examples) < 0:
        raise ValueError(f"num_goal_examples must be >= 0, got {num_goal_examples!r}")
    band = tuple(float(v) for v in relative_success_range)
    if len(band) != 2 or not all(np.isfinite(band)) or not 0.0 <= band[0] < band[1]:
        raise ValueError(f"relative_success_range must be (min, max) metres with 0 <= min < max, got {relative_success_range!r}")
    if family == "relative" and not band[0] <= relative_distance <= max(relative_distance, relative_max_distance) <= band[1]:
        raise ValueError(
            f"the relative goal distances {relative_distance}-{max(relative_distance, relative_max_distance)} m must lie in "
            f"relative_success_range {band}: a goal outside it would not count as success"
        )
    if family == "cloth_fold":
        _check_env(env, family, 0, cloth=True)
    elif family == "lift":
        _check_env(env, family, 1, action_space="xyz_yaw_grasp")
    elif family in ("multiobj", "relative"):
        _check_env(env, family, 2)
    else:
        _check_env(env, family, 1)
    threshold = float(
        threshold if threshold is not None else (0.04 if family == "cloth_fold" else 0.05)
    )
    timestep = env.reset(seed=seed)
    initial_state = env.get_sim_state()
    gt = env.ground_truth()
    rng = np.random.RandomState([int(seed) % (2**32), 7919])
    cfg = env.config
    task = env.task
    obj_xy = gt.object_positions[:, :2]
    info: dict[str, Any] = {}
    direction = None
    planar = True

    if family in ("push", "multiobj", "lift"):
        others = np.delete(obj_xy, 0, axis=0)
        goal_xy = _displaced_goal(env, rng, obj_xy[0], others, displacement)
        if family == "lift":
            planar = False
            height = rng.uniform(*lift_height)
            goals = np.array([[goal_xy[0], goal_xy[1], height]])
        else:
            goals = np.array([[goal_xy[0], goal_xy[1], gt.object_positions[0, 2]]])
        designated = [0]
        moving = [True]
        if family == "multiobj":
            designated.append(1)
            moving.append(False)
            goals = np.concatenate([goals, gt.object_positions[1:2]])
        yaw0 = float(gt.object_yaws[0])
        info["grasp_yaw"] = grasp_yaw(yaw0, cfg.yaw_range)

        def place(e: TabletopEnv) -> None:
            e.task.set_object_pose(e.physics, 0, goals[0], yaw0)
            if family == "lift":
                # The gripper holds the object at the goal, as it would on success.
                fingertip = goals[0, 2] - task.scene.blocks[0].height / 2 + 0.008
                e.physics.set_gripper(
                    np.array([goals[0, 0], goals[0, 1], fingertip]), info["grasp_yaw"], True
                )

    elif family == "relative":
        (x0, y0), (x1, y1) = cfg.object_region

        yaw0, yaw1 = float(gt.object_yaws[0]), float(gt.object_yaws[1])
        blocks = task.scene.blocks
        reach = np.arange(
            relative_distance, max(relative_distance, relative_max_distance) + 1e-9, 0.01
        )

        def goal_for(k: int) -> np.ndarray | None:
            """The nearest goal in direction ``k`` inside the object region whose footprint
            (object 0 at its current yaw) clears object 1's; ``None`` if there is none."""
            angle = k * np.pi / 4
            for dist in reach:
                goal = obj_xy[1] + dist * np.array([np.cos(angle), np.sin(angle)])
                if not (x0 <= goal[0] <= x1 and y0 <= goal[1] <= y1):
                    return None  # farther out stays outside
                gap = lblock_footprint_gap(blocks[0], goal, yaw0, blocks[1], obj_xy[1], yaw1)
                if gap >= DEFAULT_MIN_GAP:
                    return goal
            return None

        # Directions whose goal pose lies inside the object region (an anchor near a side
        # rules some out) and clears object 1; the goal is never clipped, so reaching it
        # satisfies the task.
        goals_by_direction = {k: goal_for(k) for k in range(8)}
        feasible = [k for k, g in goals_by_direction.items() if g is not None]
        if not feasible:
            raise ValueError(
                f"no direction puts object 0 {relative_distance}-{relative_max_distance} m from "
                f"object 1 at {obj_xy[1].round(3).tolist()} inside the object region with its "
                "footprint clear of object 1's; lower relative_distance or raise "
                "relative_max_distance"
            )
        direction = int(feasible[rng.randint(len(feasible))])
        goal_xy = goals_by_direction[direction]
        goals = np.array(
            [[goal_xy[0], goal_xy[1], gt.object_positions[0, 2]], gt.object_positions[1]]
        )
        designated, moving = [0, 1], [True, False]
        info["pair"] = (0, 1)
        info["success_range"] = band
        info["direction_name"] = DIRECTIONS[direction]
        info["goal_distance"] = float(np.linalg.norm(goal_xy - obj_xy[1]))

        def place(e: TabletopEnv) -> None:
            e.task.set_object_pose(e.physics, 0, goals[0], yaw0)

    else:  # cloth_fold
        planar = False
        n = cfg.cloth_count
        num_objects = len(gt.object_positions)
        names = list(CLOTH_POINT_NAMES)
        opposite = {"i0": "i1", "i1": "i0", "j0": "j1", "j1": "j0"}
        edge = ("i0", "i1", "j0", "j1")[int(rng.randint(4))]
        other = opposite[edge]
        if cloth_points == "edge":
            src = [names.index(f"edge_{edge}")]
            dst = [names.index(f"edge_{other}")]
        elif cloth_points == "corners":
            ends = ("j0", "j1") if edge[0] == "i" else ("i0", "i1")

            def corner(e: str, end: str) -> int:
                i, j = (e, end) if e[0] == "i" else (end, e)
                return names.index(f"corner_{i}_{j}")

            src = [corner(edge, end) for end in ends]
            dst = [corner(other, end) for end in ends]
        else:
            raise ValueError(f"cloth_points={cloth_points!r} must be 'edge' or 'corners'")
        designated = [num_objects + k for k in src]
        moving = [True] * len(src)
        goals = gt.cloth_points[dst].copy()
        radius = float(env.physics.model.ptr.flex_radius[0])
        goals[:, 2] += 2 * radius
        info["edge"] = edge
        vertices = task.cloth_vertices(env.physics)
        folded = _fold_vertices(vertices, n, edge, radius)

        def place(e: TabletopEnv) -> None:
            e.task.set_cloth_vertices(e.physics, folded)

    goal_images = _render_goal(env, place)
    goal_examples = None
    if family == "relative" and num_goal_examples > 0:
        goal_examples, example_xy = _render_examples(env, direction, seed, num_goal_examples, example_distance_range, band)
        info["goal_example_object_xy"] = example_xy  # [K, 2, 2]: A and B in each example (m)
    mats = gt.camera_matrices
    designated_pixels = gt.point_pixels[designated].transpose(1, 0, 2).copy()
    goal_pixels = np.stack([cams.project(goals, mats[v])[0] for v in range(len(mats))])
    moved_goal = goals[int(np.flatnonzero(moving)[0])]
    return TaskSpec(
        family=family,
        seed=int(seed),
        timestep=timestep,
        initial_state=initial_state,
        designated_objects=list(designated),
        designated_pixels=designated_pixels,
        goal_pixels=goal_pixels,
        goal_positions=goals,
        moving=np.array(moving, dtype=bool),
        goal_images=goal_images,
        threshold=threshold,
        threshold_pixels=_threshold_pixels(env, mats[0], moved_goal, threshold),
        planar=planar,
        direction=direction,
        info=info,
        goal_examples=goal_examples,
    )


def push_start_geometry(env: TabletopEnv, task: TaskSpec) -> dict[str, float]:
    """Where the gripper is relative to the first designated block and its goal, now.

    Returns ``gripper_gap`` (m, table plane: from the gripper's centre to the block's outline,
    0 when over it), ``goal_side_cosine`` (cosine between block→gripper and block→goal: +1
    with the gripper on the goal side, where pushing the block moves it *away* from the goal,
    -1 behind it) and ``goal_distance`` (m, block reference point to goal). For rigid families.
    """
    k = int(task.designated_objects[0])
    if k >= len(env.task.scene.blocks):
        raise ValueError(f"push_start_geometry needs a designated block; the task designates point {k}")
    gt = env.ground_truth()
    block = gt.object_positions[k, :2]
    gripper = gt.gripper[:2]
    goal = np.asarray(task.goal_positions[0, :2], dtype=float)
    to_gripper, to_goal = gripper - block, goal - block
    norms = float(np.linalg.norm(to_gripper) * np.linalg.norm(to_goal))
    return {
        "gripper_gap": lblock_outline_distance(env.task.scene.blocks[k], block, float(gt.object_yaws[k]), gripper),
        "goal_side_cosine": float(np.dot(to_gripper, to_goal) / norms) if norms > 0 else 0.0,
        "goal_distance": float(np.linalg.norm(to_goal)),
    }


def scripted_baseline(
    env: TabletopEnv,
    task: TaskSpec,
    max_steps: int | None = None,
    orientation: str = "ground_truth",
    **baseline_options: Any,
) -> list[dm_env.TimeStep]:
    """Run the calibrated-camera baseline (paper §7) open loop on ``task`` from the current state.

    Executes :func:`scripted_plan` (same arguments) and returns the time steps it produced.
    """
    return [env.step(a) for a in scripted_plan(env, task, max_steps, orientation, **baseline_options)]


def scripted_plan(
    env: TabletopEnv,
    task: TaskSpec,
    max_steps: int | None = None,
    orientation: str = "ground_truth",
    **baseline_options: Any,
) -> np.ndarray:
    """The calibrated-camera baseline's (paper §7) open-loop actions ``[N, A]`` for ``task`` from the current state.

    Uses the first moving designated point: its designated pixel and goal pixel in every view
    (triangulated with several views, else deprojected onto the object plane), the exact
    camera matrices, and the object's yaw from ground truth to orient the grasp (cloth: the
    edge's direction). With ``"xy"``/``"xyz"`` action spaces it pushes instead of carrying.
    Steps after ``max_steps`` are dropped; if the plan is shorter the gripper then holds still.

    Args:
        orientation: ``"ground_truth"`` (grasp yaw from the object's true yaw / the cloth edge)
            or ``"fixed"`` (yaw 0, what a pixel-only controller knows).
        baseline_options: fields of :class:`CalibratedCameraBaseline` (heights, steps).

    Returns the actions; nothing is executed. With ``max_steps`` there are exactly that many
    (the plan cut, or padded with hold actions).
    """
    if orientation not in ("ground_truth", "fixed"):
        raise ValueError(f"orientation={orientation!r} must be 'ground_truth' or 'fixed'")
    k = int(np.flatnonzero(task.moving)[0])
    moving = np.flatnonzero(task.moving)
    pick_pixels = task.designated_pixels[:, moving].mean(axis=1)  # [V, 2]
    goal_pixels = task.goal_pixels[:, moving].mean(axis=1)
    gt = env.ground_truth()
    mats = gt.camera_matrices
    options = dict(baseline_options)
    if task.family == "cloth_fold":
        # Deproject onto the sheet's plane; the fingers close across the folded edge.
        options.setdefault("object_height", float(gt.cloth_points[:, 2].mean()))
        options.setdefault("grasp_height", env.config.workspace_low[2])
        edge = task.info["edge"]
        ends = ("j0", "j1") if edge[0] == "i" else ("i0", "i1")
        names = list(CLOTH_POINT_NAMES)

        def corner(end: str) -> np.ndarray:
            i, j = (edge, end) if edge[0] == "i" else (end, edge)
            return gt.cloth_points[names.index(f"corner_{i}_{j}")]

        edge_vec = corner(ends[1]) - corner(ends[0])
        # fingers (gripper y axis) close across the edge, i.e. perpendicular to it
        yaw = float(np.arctan2(edge_vec[1], edge_vec[0]))
        options.setdefault("hover_height", 0.05)
        goal_height = None
    else:
        obj = task.designated_objects[k]
        yaw = float(gt.object_yaws[obj])
        goal_height = float(task.goal_positions[k, 2]) if task.family == "lift" else None
    if orientation == "fixed":
        yaw = 0.0
    baseline = CalibratedCameraBaseline(env.config, **options)
    if task.family == "lift" or task.family == "cloth_fold" or len(mats) < 2:
        views = slice(None) if len(mats) >= 2 else slice(0, 1)
    else:
        views = slice(0, 1)  # planar goals: deproject onto the table plane (exact height)
    actions = baseline.plan(
        env.physics.targets,
        pick_pixels[views],
        goal_pixels[views],
        mats[views],
        object_yaw=yaw,
        goal_height=goal_height,
    )
    if task.family == "lift":
        actions = actions[: _hold_index(actions, env)]
    if max_steps is None:
        return actions
    actions = actions[:max_steps]
    hold = np.zeros(env.config.action_dim)
    if "grasp" in env.config.action_names and task.family == "lift":
        hold[-1] = 1.0
    elif "grasp" in env.config.action_names:
        hold[-1] = -1.0
    return np.concatenate([actions, np.tile(hold, (max_steps - len(actions), 1))]).reshape(max_steps, -1)


def _hold_index(actions: np.ndarray, env: TabletopEnv) -> int:
    """For lift tasks the object is held at the goal: cut the plan before it opens there."""
    names = env.config.action_names
    g = names.index("grasp")
    closed = np.flatnonzero(actions[:, g] > 0)
    return int(closed[-1]) + 1 if len(closed) else len(actions)
