"""Scripted controllers: the paper's "calibrated camera" baseline and a waypoint follower.

Paper §7 (multi-task comparison): "a simple trajectory generator to perform a grasp at the
location of the initial designated pixel, lift the arm, and bring it to the position of the
goal pixel. Camera calibration was performed to carry out the necessary conversions between
image-space and robot work-space coordinates [...] the baseline controller executes in open
loop." :class:`CalibratedCameraBaseline` does exactly that with the simulator's exact camera
matrices (the ground-truth calibration): it deprojects the designated pixel and the goal pixel
onto the plane of the object's reference point (or triangulates them when several views are
given), and plans the whole action sequence up front.

:func:`waypoint_actions` turns a list of :class:`Waypoint` into bounded delta actions for any
action space; it is what the baseline uses and is handy for tests and demos.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from vf_lightning.envs import cameras as cams
from vf_lightning.envs.config import TabletopConfig

__all__ = [
    "CalibratedCameraBaseline",
    "Waypoint",
    "grasp_yaw",
    "waypoint_actions",
]


@dataclass
class Waypoint:
    """A pose to reach, then hold.

    Attributes:
        xyz: fingertip target ``[3]`` (m); clipped to the workspace.
        yaw: gripper yaw target (rad).
        grasp: +1 closed, -1 open while moving to and holding this waypoint.
        hold: extra control steps to wait once there (e.g. for the fingers to close).
    """

    xyz: Sequence[float]
    yaw: float = 0.0
    grasp: float = -1.0
    hold: int = 0


def grasp_yaw(object_yaw: float, yaw_range: float = np.pi / 2) -> float:
    """Gripper yaw that closes the fingers across an L-block's long arm.

    The fingers close along the gripper's y axis, the long arm's width is along the block's y
    axis, so the yaws must agree modulo pi; the result lies in ``[-pi/2, pi/2]``.
    """
    y = (float(object_yaw) + np.pi / 2) % np.pi - np.pi / 2
    return float(np.clip(y, -yaw_range, yaw_range))


def waypoint_actions(
    config: TabletopConfig,
    start: np.ndarray,
    waypoints: Sequence[Waypoint],
) -> np.ndarray:
    """Open-loop delta actions ``[T, A]`` that move the targets through ``waypoints``.

    Args:
        config: the environment configuration (bounds, action space, workspace).
        start: ``[4]`` current x, y, z, yaw targets (``env.physics.targets``) or the observed
            state's first four entries.
        waypoints: poses to visit in order.

    Each step moves every coordinate by at most its bound, so the number of steps per
    waypoint is set by the largest remaining distance; components the action space lacks are
    ignored (e.g. ``"xy"`` moves only x, y).
    """
    names = config.action_names
    bounds = np.array(
        [config.max_delta_xy, config.max_delta_xy, config.max_delta_z, config.max_delta_yaw]
    )
    lo = np.array([*config.workspace_low, -config.yaw_range])
    hi = np.array([*config.workspace_high, config.yaw_range])
    pose = np.asarray(start, dtype=np.float64)[:4].copy()
    free = np.array(["dx" in names, "dy" in names, "dz" in names, "dyaw" in names])
    actions: list[np.ndarray] = []
    for wp in waypoints:
        goal = np.clip(np.array([*wp.xyz, wp.yaw], dtype=np.float64), lo, hi)
        goal = np.where(free, goal, pose)
        n = int(np.ceil(np.max(np.abs(goal - pose) / bounds) - 1e-9))
        for k in range(n + wp.hold):
            step = np.clip(goal - pose, -bounds, bounds) if k < n else np.zeros(4)
            pose = pose + step
            full = {"dx": step[0], "dy": step[1], "dz": step[2], "dyaw": step[3], "grasp": wp.grasp}
            actions.append(np.array([full[name] for name in names]))
    if not actions:
        return np.zeros((0, config.action_dim))
    return np.stack(actions)


@dataclass
class CalibratedCameraBaseline:
    """Open-loop pick-carry-place from a designated pixel to a goal pixel (paper §7 baseline).

    Attributes:
        config: environment configuration (needs ``action_space="xyz_yaw_grasp"`` to grasp;
            with ``"xy"``/``"xyz"`` it pushes the object along the straight line instead).
        hover_height: fingertip height for travelling (m).
        grasp_height: fingertip height when closing on an object (m).
        object_height: assumed height of the reference point above the table when
            deprojecting from a single view (m; blocks are 3-4.5 cm tall, so ~2 cm).
        close_steps: control steps to wait for the fingers to close / open.
    """

    config: TabletopConfig
    hover_height: float = 0.1
    grasp_height: float = 0.008
    object_height: float = 0.02
    close_steps: int = 4

    def locate(self, pixels: np.ndarray, camera_matrices: np.ndarray) -> np.ndarray:
        """World point ``[3]`` from ``pixels [V, 2]`` (V = 1: plane deprojection; V >= 2: DLT)."""
        pixels = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        if len(pixels) == 1:
            return cams.deproject_to_plane(pixels[0], camera_matrices[0], self.object_height)
        return cams.triangulate(pixels, camera_matrices[: len(pixels)])

    def plan(
        self,
        start_targets: np.ndarray,
        designated_pixels: np.ndarray,
        goal_pixels: np.ndarray,
        camera_matrices: np.ndarray,
        object_yaw: float = 0.0,
        goal_height: float | None = None,
    ) -> np.ndarray:
        """The whole open-loop action sequence ``[T, A]``.

        Args:
            start_targets: ``[4]`` current targets (``env.physics.targets``) or ``state[:4]``.
            designated_pixels: ``[V, 2]`` (or ``[2]``) the object's pixel per view.
            goal_pixels: ``[V, 2]`` (or ``[2]``) where it should go.
            camera_matrices: ``[V, 3, 4]`` (ground-truth calibration).
            object_yaw: grasp orientation (rad) - from ground truth; 0 if unknown.
            goal_height: reference-point height to place at (m); ``None``: triangulated
                height with several views, else the table (place on the table).
        """
        cfg = self.config
        pick = self.locate(designated_pixels, camera_matrices)
        goal = self.locate(goal_pixels, camera_matrices)
        yaw = grasp_yaw(object_yaw, cfg.yaw_range)
        if cfg.action_space != "xyz_yaw_grasp":
            return self._push_plan(start_targets, pick, goal)
        lift = self.hover_height
        if goal_height is None:
            place_z = max(goal[2] - self.object_height, 0.0) + self.grasp_height
        else:
            place_z = max(goal_height - self.object_height, 0.0) + self.grasp_height
        carry_z = max(lift, place_z + 0.03)
        waypoints = [
            Waypoint((start_targets[0], start_targets[1], lift), yaw, -1.0),
            Waypoint((pick[0], pick[1], lift), yaw, -1.0),
            Waypoint((pick[0], pick[1], self.grasp_height), yaw, -1.0, hold=1),
            Waypoint((pick[0], pick[1], self.grasp_height), yaw, 1.0, hold=self.close_steps),
            Waypoint((pick[0], pick[1], carry_z), yaw, 1.0),
            Waypoint((goal[0], goal[1], carry_z), yaw, 1.0),
            Waypoint((goal[0], goal[1], place_z), yaw, 1.0, hold=1),
            Waypoint((goal[0], goal[1], place_z), yaw, -1.0, hold=self.close_steps),
            Waypoint((goal[0], goal[1], lift), yaw, -1.0),
        ]
        return waypoint_actions(cfg, start_targets, waypoints)

    def _push_plan(self, start: np.ndarray, pick: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Push along the pick->goal line: approach from behind, push the centre to the goal."""
        cfg = self.config
        direction = goal[:2] - pick[:2]
        dist = float(np.linalg.norm(direction))
        if dist < 1e-6:
            return np.zeros((0, cfg.action_dim))
        u = direction / dist
        back = 0.07  # stand-off behind the object's reference point (m)
        z = cfg.push_height
        hover = cfg.start_height if cfg.action_space == "xyz" else z
        behind = pick[:2] - back * u
        # the fingertips stop half a finger short so the object centre reaches the goal
        end = goal[:2] - (back - 0.045) * u
        waypoints = [Waypoint((start[0], start[1], hover))]
        if cfg.action_space == "xy":
            # The pusher cannot lift: go around the object, not through it.
            waypoints += [Waypoint((*p, z)) for p in _detour(start[:2], behind, pick[:2], 0.08)]
        waypoints += [
            Waypoint((behind[0], behind[1], hover)),
            Waypoint((behind[0], behind[1], z)),
            Waypoint((end[0], end[1], z)),
        ]
        return waypoint_actions(cfg, start, waypoints)


def _detour(start: np.ndarray, end: np.ndarray, obstacle: np.ndarray, clearance: float) -> list:
    """Via points so that the straight path start -> end keeps ``clearance`` from ``obstacle``."""
    seg = end - start
    length = float(np.linalg.norm(seg))
    if length < 1e-9:
        return []
    u = seg / length
    t = float(np.clip(np.dot(obstacle - start, u), 0.0, length))
    closest = start + t * u
    if np.linalg.norm(obstacle - closest) >= clearance:
        return []
    normal = np.array([-u[1], u[0]])
    side = 1.0 if np.dot(closest - obstacle, normal) >= 0 else -1.0
    via = obstacle + side * clearance * 1.2 * normal
    return [via - clearance * u, via + clearance * u]
