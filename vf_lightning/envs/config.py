"""Configuration of the tabletop environment: every knob, typed and documented.

A :class:`TabletopConfig` is a plain dataclass so that jsonargparse / LightningCLI can build it
from YAML (``env: {num_objects: 2, action_space: xyz_yaw_grasp}``). :meth:`TabletopConfig.validate`
is called by the environment and raises ``ValueError`` naming the offending values.

Units: metres, radians, seconds. The table top is the plane ``z = 0``; the gripper's ``z`` is
the height of its fingertips above the table.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import Any, Literal

import numpy as np

__all__ = [
    "ACTION_SPACES",
    "CAMERA_NAMES",
    "APPEARANCE_FIELDS",
    "ActionSpace",
    "CAMERAS",
    "CameraPlacement",
    "ObjectSplit",
    "TabletopConfig",
    "action_dim",
    "appearance_differences",
    "max_objects_for_spacing",
    "RECORDED_UNLESS_NONE",
    "RECORDED_WHEN_SET",
    "IMAGE_FIELDS",
    "SCENE_FIELDS",
    "scene_differences",
]

ActionSpace = Literal["xy", "xyz", "xyz_yaw_grasp"]
ObjectSplit = Literal["train", "heldout"]

#: Action components per action space, in order.
ACTION_SPACES: dict[str, tuple[str, ...]] = {
    "xy": ("dx", "dy"),
    "xyz": ("dx", "dy", "dz"),
    "xyz_yaw_grasp": ("dx", "dy", "dz", "dyaw", "grasp"),
}

@dataclass(frozen=True)
class CameraPlacement:
    """A fixed camera looking from ``position`` at ``target`` (world frame, metres).

    Attributes:
        position: the camera's centre ``(x, y, z)`` (m).
        target: the point it looks at ``(x, y, z)`` (m); the image's up is the world's ``+z``
            (``+y`` when looking straight down).
        fovy: vertical field of view (degrees, in (0, 180)).
    """

    position: tuple[float, float, float]
    target: tuple[float, float, float]
    fovy: float  # degrees

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", tuple(float(v) for v in self.position))
        object.__setattr__(self, "target", tuple(float(v) for v in self.target))
        object.__setattr__(self, "fovy", float(self.fovy))

    def validate(self, where: str = "camera") -> None:
        """Raise ``ValueError`` naming an impossible placement."""
        for name in ("position", "target"):
            value = getattr(self, name)
            if len(value) != 3 or not all(math.isfinite(v) for v in value):
                raise ValueError(f"{where}.{name}={list(value)} must be 3 finite numbers (x, y, z in m)")
        if math.dist(self.position, self.target) < 1e-6:
            raise ValueError(f"{where}: position={list(self.position)} equals target; the camera needs a direction")
        if not (math.isfinite(self.fovy) and 0.0 < self.fovy < 180.0):
            raise ValueError(f"{where}.fovy={self.fovy} must be in (0, 180) degrees")

    def xyaxes(self) -> np.ndarray:
        """MJCF ``xyaxes`` (camera x and y axes in world coordinates) for a level look-at."""
        pos = np.asarray(self.position, dtype=np.float64)
        forward = np.asarray(self.target, dtype=np.float64) - pos
        forward /= np.linalg.norm(forward)
        up = np.array([0.0, 0.0, 1.0])
        x = np.cross(forward, up)
        if np.linalg.norm(x) < 1e-9:  # looking straight down: image top = +y of the world
            x = np.array([1.0, 0.0, 0.0])
        x /= np.linalg.norm(x)
        y = np.cross(x, forward)
        return np.concatenate([x, y])

    def as_json(self) -> dict[str, Any]:
        return {"position": list(self.position), "target": list(self.target), "fovy": self.fovy}


#: The scene's default cameras. ``front`` looks at the table from the front (-y) and above,
#: the view of the original single-camera benchmark; ``side`` looks from +x at a shallow angle,
#: so that heights are visible (lift/place tasks need both); ``top`` looks straight down.
#: ``TabletopConfig.camera_placements`` replaces any of them.
CAMERAS: dict[str, CameraPlacement] = {
    "front": CameraPlacement(position=(0.0, -0.5, 0.56), target=(0.0, 0.0, 0.0), fovy=40.0),
    "side": CameraPlacement(position=(0.68, 0.0, 0.3), target=(0.0, 0.0, 0.02), fovy=42.0),
    "top": CameraPlacement(position=(0.0, 0.0, 0.85), target=(0.0, 0.0, 0.0), fovy=40.0),
}

#: Cameras the scene defines (see :mod:`vf_lightning.envs.cameras`).
CAMERA_NAMES: tuple[str, ...] = tuple(CAMERAS)

#: MuJoCo friction triples ``(sliding, torsional, rolling)`` of the scene's materials. A contact
#: uses the larger of its two geoms' values in each component, so the table and block values
#: decide a block's sliding and the finger value a pinch.
_FRICTION_FIELDS: tuple[str, ...] = ("table_friction", "object_friction", "finger_friction", "cloth_friction")

#: The scene fields that change how the scene looks from its cameras or how its objects slide,
#: for the same camera names and image shapes (what mixed data sets compare).
APPEARANCE_FIELDS: tuple[str, ...] = (
    "camera_placements",
    "headlight_ambient",
    "headlight_diffuse",
    "light_diffuse",
    *_FRICTION_FIELDS,
)


#: Settings that change what a model trained on play data sees or what its actions do; a
#: benchmark scene that differs from the training scene in any of them is a different domain.
#: (Object counts, cameras, splits and time limits are task choices and may differ; a cloth
#: is not: its dynamics are another material's.)
SCENE_FIELDS: tuple[str, ...] = (
    "cloth",
    "object_scale",
    "object_two_tone",
    "image_height",
    "image_width",
    "action_space",
    "max_delta_xy",
    "max_delta_z",
    "max_delta_yaw",
    "physics_timestep",
    "substeps",
    "push_height",
    "object_density",
    "finger_force",
    *APPEARANCE_FIELDS,
)

#: The :data:`SCENE_FIELDS` that change what a still image of a scene looks like: what a model
#: trained on rendered images alone (the goal classifier, the DSAE) is compared on. The others
#: change how the scene moves, which a still image does not show.
IMAGE_FIELDS: tuple[str, ...] = (
    "cloth",
    "object_scale",
    "object_two_tone",
    "image_height",
    "image_width",
    "camera_placements",
    "headlight_ambient",
    "headlight_diffuse",
    "light_diffuse",
)

#: Fields whose ``None`` is the behaviour before they existed (and not their default): a
#: collection spec names them unless ``None``, so data collected before them reads as ``None``
#: and is refused for extension at the new default, whose scenes differ.
RECORDED_UNLESS_NONE: tuple[str, ...] = ("placement_gap",)

#: Fields added after play data was first recorded whose default is the scene before them: a
#: collection spec names them only when they differ from the default, so data collected before
#: they existed (and any collected at the defaults since) keeps the same specification.
RECORDED_WHEN_SET: tuple[str, ...] = APPEARANCE_FIELDS


#: What the scene was before a field existed (data collected then does not name it); the
#: :data:`RECORDED_WHEN_SET` fields were their defaults (filled in by :func:`scene_differences`).
_BEFORE_FIELD: dict[str, object] = {"object_scale": 1.0, "object_two_tone": False, "cloth": False}


def _scene_value(name: str, value: Any, cameras: tuple[str, ...] | None = None) -> Any:
    """A scene field's value in a comparable form: sequences as tuples, and camera placements
    resolved against the defaults for the cameras that render (all of them by default)."""
    if name == "camera_placements":
        placements = _placements(value or {}, "camera_placements")
        names = cameras if cameras is not None else CAMERA_NAMES
        return {n: placements.get(n, CAMERAS.get(n)) for n in names}
    if isinstance(value, list | tuple):
        return tuple(float(v) for v in value)
    return value


def _placements(value: Any, where: str) -> dict[str, CameraPlacement]:
    """``{name: CameraPlacement}`` from placements or their JSON/YAML mappings."""
    if not isinstance(value, Mapping):
        raise ValueError(
            f"{where}={value!r} must map camera names to {{position, target, fovy}}"
        )
    out = {}
    for name, placement in value.items():
        if isinstance(placement, CameraPlacement):
            out[name] = placement
            continue
        if not isinstance(placement, Mapping) or set(placement) != {"position", "target", "fovy"}:
            raise ValueError(
                f"{where}.{name}={placement!r} must be a mapping with exactly position, target "
                "and fovy"
            )
        try:
            out[name] = CameraPlacement(**placement)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{where}.{name}={dict(placement)!r}: {exc}") from exc
    return out


def scene_differences(
    trained: dict, used: TabletopConfig, names: Sequence[str] = SCENE_FIELDS, cameras: Sequence[str] | None = None
) -> list[str]:
    """``["field: trained=... used=..."]`` for each of ``names`` (by default every
    :data:`SCENE_FIELDS` entry) that differs; camera placements of ``cameras`` (by default
    every camera ``used`` renders).

    ``trained`` is the ``env`` section of a play-data collection spec (a dict). A field it
    lacks was collected before the field existed (or, for :data:`RECORDED_WHEN_SET`, at its
    default): it counts as :data:`_BEFORE_FIELD`'s value or that default, and is skipped when
    neither is known.
    """
    out = []
    defaults = {f.name: getattr(TabletopConfig(), f.name) for f in fields(TabletopConfig) if f.name in RECORDED_WHEN_SET}
    for name in names:
        if name not in SCENE_FIELDS:
            raise ValueError(f"{name!r} is not a scene field; expected one of {list(SCENE_FIELDS)}")
        if name not in trained and name not in _BEFORE_FIELD and name not in defaults:
            continue
        before = _BEFORE_FIELD[name] if name in _BEFORE_FIELD else defaults.get(name)
        compared = tuple(used.cameras if cameras is None else cameras)
        line = _difference(name, trained.get(name, before), getattr(used, name), compared, ("trained", "used"))
        if line:
            out.append(line)
    return out


def _difference(name: str, a: Any, b: Any, cameras: tuple[str, ...], labels: tuple[str, str]) -> str | None:
    """``"name: A=... B=..."`` where a scene field's two values differ, else ``None``: floats
    and sequences to 1e-9 relative, camera placements for ``cameras`` (those that differ)."""
    va, vb = _scene_value(name, a, cameras), _scene_value(name, b, cameras)
    if name == "camera_placements":
        moved = [n for n in cameras if va[n] != vb[n]]
        if not moved:
            return None
        va, vb = ({n: v[n].as_json() for n in moved} for v in (va, vb))
        return f"{name}: {labels[0]}={va} {labels[1]}={vb}"
    if isinstance(vb, float):
        same = math.isclose(float(va), vb, rel_tol=1e-9)
    elif isinstance(vb, tuple) and isinstance(va, tuple) and len(va) == len(vb):
        same = all(math.isclose(x, y, rel_tol=1e-9) for x, y in zip(va, vb))
    else:
        same = va == vb
    return None if same else f"{name}: {labels[0]}={va!r} {labels[1]}={vb!r}"


def appearance_differences(a: Mapping[str, Any], b: Mapping[str, Any]) -> list[str]:
    """``["field: a=... b=..."]`` for each :data:`APPEARANCE_FIELDS` entry in which two
    collection specs' ``env`` sections differ (a field a spec lacks is the default)."""
    default = TabletopConfig()
    cameras = tuple(a.get("cameras") or default.cameras)
    lines = (_difference(n, a.get(n, getattr(default, n)), b.get(n, getattr(default, n)), cameras, ("a", "b")) for n in APPEARANCE_FIELDS)
    return [line for line in lines if line]


def action_dim(action_space: str) -> int:
    """Number of action dimensions of an action space name."""
    return len(ACTION_SPACES[action_space])


def max_objects_for_spacing(region_size: tuple[float, float], min_spacing: float) -> int:
    """Upper bound on how many points fit in a rectangle with pairwise distance ``>= min_spacing``.

    Disks of radius ``min_spacing / 2`` centred in the rectangle lie inside the rectangle grown
    by ``min_spacing / 2`` on each side; hexagonal packing (density pi / sqrt(12)) bounds
    their number. Used to refuse impossible configurations before any sampling.
    """
    w, h = region_size
    if min_spacing <= 0:
        return 10**9
    area = (w + min_spacing) * (h + min_spacing)
    disk = math.pi * (min_spacing / 2) ** 2
    return int(math.floor(area * (math.pi / math.sqrt(12.0)) / disk))


@dataclass
class TabletopConfig:
    """All settings of :class:`~vf_lightning.envs.tabletop.TabletopEnv`.

    Attributes:
        num_objects: task objects (L-shaped blocks), 0-4 (0 only with ``cloth``).
        num_distractors: extra cylinders that no task refers to, 0-4.
        object_split: ``"train"`` or ``"heldout"``: disjoint ranges of L-block sizes and
            colours; training data must only use ``"train"`` (generalisation tests use
            ``"heldout"``).
        object_scale: multiplies the L-blocks' arm lengths and width (not their height) in
            both splits, so the splits stay disjoint. At 48x64 a 1.0 block is 2-3 px wide in
            the front view; see docs/DESIGN.md for the measurement behind the default.
        object_two_tone: the short arm is drawn in a darker shade of the block's colour
            (factor 0.6), so a block has an edge inside it for registration and prediction
            to lock onto; ``False`` = one flat colour.
        cloth: add a graspable MuJoCo ``flexcomp`` cloth sheet.
        cloth_count: cloth grid vertices per side (``count="n n 1"``).
        cloth_spacing: distance between neighbouring cloth vertices (m).
        image_height: rendered image height in pixels (H).
        image_width: rendered image width in pixels (W).
        cameras: camera names, in the order of the ``V`` axis of ``images``; any of
            ``"front"`` (front-top), ``"side"``, ``"top"``.
        action_space: ``"xy"`` (push: gripper at ``push_height``, fingers closed), ``"xyz"``
            (fingers closed), or ``"xyz_yaw_grasp"`` (``dx, dy, dz, dyaw, grasp``; grasp > 0
            closes the fingers, <= 0 opens them).
        max_delta_xy: bound on ``|dx|``, ``|dy|`` per step (m).
        max_delta_z: bound on ``|dz|`` per step (m).
        max_delta_yaw: bound on ``|dyaw|`` per step (rad).
        clip_actions: finite actions outside the bounds are clipped (True) or raise (False).
        physics_timestep: MuJoCo integration step (s).
        substeps: physics steps per action; the position targets are linearly interpolated
            over them. Control period = ``physics_timestep * substeps``.
        settle_steps: at most this many control periods are simulated after placing the
            objects at reset (orig: 40); settling stops early once every joint is at rest.
        workspace_low: lower bound of the gripper's ``(x, y, z)`` target (m).
        workspace_high: upper bound of the gripper's ``(x, y, z)`` target (m).
        yaw_range: symmetric bound of the gripper yaw target (rad).
        push_height: fingertip height in the ``"xy"`` action space (m).
        start_height: fingertip height at reset in the ``xyz*`` action spaces (m).
        object_margin: objects are placed at least this far inside the x/y workspace (m).
        min_spacing: minimum distance between object centres at reset (m); the gripper's
            start position counts as an object when it starts at ``push_height`` (unless the
            episode starts next to an object, see ``near_object_start``).
        near_object_start: probability that an episode starts with the gripper next to a task
            object instead of anywhere in the workspace: 0 (default) never, 1 always. Play data
            with more contact: from a uniform start the gripper begins >= ``min_spacing`` from
            every object and ~7.7 % of the push data's (step, object) pairs move; at 1,
            10.4 % (session 18, benchmarks/planning_results.md).
        near_object_gap: ``(low, high)`` distance (m) from the gripper's centre to the nearest
            point of the chosen block's outline in the table plane, for a near-object start
            (the start is uniform over that band around the block); every other body keeps
            at least ``low``. Closed fingers reach ~0.02 m from the centre, so ``low`` below
            that starts them touching the block.
        finger_force: closing/opening force of each finger (N).
        object_density: L-block density (kg/m^3).
        arena_width: side of the square arena used to scale goals (m); defaults to the
            workspace's x extent.
        time_limit: episode length in seconds, > 0 (``inf``: episodes end when the caller
            stops). dm_control resets the scene on the step after the limit, so play data
            needs ``time_limit >= (trajectory_length - 1) * control_timestep``.
        placement_gap: smallest distance (m, > 0) at reset between the footprints in the table
            plane of the placed bodies: the blocks' L outlines, the distractors' discs and, at
            a push-height start, the closed fingers (a 2 cm disc); a placement that breaks it
            is drawn again. ``None``: only ``min_spacing`` between reference points, the
            placement before session 46, under which the blocks of 5.7 % of two-block push
            resets intersected (1.0 % still did after settling). Recorded in collection specs
            unless ``None``.
        camera_placements: ``{camera name: {position, target, fovy}}`` replacing the default
            placement (:data:`CAMERAS`) of any of ``front``, ``side``, ``top``; ``{}`` = the
            defaults. Camera matrices, designated pixels and the calibrated baseline follow
            the placement, since they read the compiled model's cameras.
        headlight_ambient: grey level (0-1) of the headlight's ambient light, which lights
            every surface evenly.
        headlight_diffuse: grey level (0-1) of the headlight's diffuse light (from each camera).
        light_diffuse: grey level (0-1) of the directional overhead light.
        table_friction: MuJoCo ``friction`` ``(sliding, torsional, rolling)`` of the table.
        object_friction: the same for the blocks and distractors.
        finger_friction: the same for the gripper's fingers.
        cloth_friction: the same for the cloth (``cloth=True``).

    The last eight are scene settings a model trained on play data depends on
    (:data:`SCENE_FIELDS`); collection specs record them only when set
    (:data:`RECORDED_WHEN_SET`).
    """

    num_objects: int = 1
    num_distractors: int = 0
    object_split: ObjectSplit = "train"
    object_scale: float = 1.5
    object_two_tone: bool = True
    cloth: bool = False
    cloth_count: int = 9
    cloth_spacing: float = 0.025
    image_height: int = 48
    image_width: int = 64
    cameras: tuple[str, ...] = ("front", "side")
    action_space: ActionSpace = "xy"
    max_delta_xy: float = 0.05
    max_delta_z: float = 0.05
    max_delta_yaw: float = math.pi / 8
    clip_actions: bool = True
    physics_timestep: float = 0.005
    substeps: int = 10
    settle_steps: int = 40
    workspace_low: tuple[float, float, float] = (-0.25, -0.25, 0.002)
    workspace_high: tuple[float, float, float] = (0.25, 0.25, 0.2)
    yaw_range: float = math.pi / 2
    push_height: float = 0.01
    start_height: float = 0.12
    object_margin: float = 0.05
    min_spacing: float = 0.12
    near_object_start: float = 0.0
    near_object_gap: tuple[float, float] = (0.03, 0.08)
    placement_gap: float | None = 0.005
    finger_force: float = 15.0
    object_density: float = 400.0
    arena_width: float | None = None
    time_limit: float = float("inf")
    camera_placements: dict[str, CameraPlacement] = field(default_factory=dict)
    headlight_ambient: float = 0.45
    headlight_diffuse: float = 0.5
    light_diffuse: float = 0.35
    table_friction: tuple[float, float, float] = (0.6, 0.005, 0.0001)
    object_friction: tuple[float, float, float] = (0.6, 0.005, 0.0001)
    finger_friction: tuple[float, float, float] = (1.0, 0.03, 0.0001)
    cloth_friction: tuple[float, float, float] = (1.5, 0.02, 0.0001)

    def __post_init__(self) -> None:
        # YAML and JSON give mappings and lists: placements as CameraPlacement, triples as tuples
        if isinstance(self.camera_placements, Mapping):
            self.camera_placements = _placements(self.camera_placements, "camera_placements")
        for name in _FRICTION_FIELDS:
            value = getattr(self, name)
            if isinstance(value, list):
                setattr(self, name, tuple(value))

    def camera_placement(self, name: str) -> CameraPlacement:
        """Where camera ``name`` is: its ``camera_placements`` entry, else the default."""
        return self.camera_placements.get(name, CAMERAS[name])

    @property
    def control_timestep(self) -> float:
        """Seconds per action."""
        return self.physics_timestep * self.substeps

    @property
    def action_names(self) -> tuple[str, ...]:
        return ACTION_SPACES[self.action_space]

    @property
    def action_dim(self) -> int:
        return len(self.action_names)

    @property
    def num_cameras(self) -> int:
        return len(self.cameras)

    @property
    def arena(self) -> float:
        """Arena width used to scale goal displacements (m)."""
        if self.arena_width is not None:
            return float(self.arena_width)
        return float(self.workspace_high[0] - self.workspace_low[0])

    @property
    def object_region(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """``((x_lo, y_lo), (x_hi, y_hi))`` where object centres are placed."""
        m = self.object_margin
        return (
            (self.workspace_low[0] + m, self.workspace_low[1] + m),
            (self.workspace_high[0] - m, self.workspace_high[1] - m),
        )

    def validate(self) -> None:
        """Raise ``ValueError`` naming the values of an impossible configuration."""
        if self.action_space not in ACTION_SPACES:
            raise ValueError(
                f"action_space={self.action_space!r} is unknown; choose one of "
                f"{sorted(ACTION_SPACES)}"
            )
        if self.object_split not in ("train", "heldout"):
            raise ValueError(
                f"object_split={self.object_split!r} is unknown; choose 'train' or 'heldout'"
            )
        if not 0 <= self.num_objects <= 4:
            raise ValueError(f"num_objects={self.num_objects} must be in 0..4")
        if not (math.isfinite(self.object_scale) and 0.25 <= self.object_scale <= 3.0):
            raise ValueError(f"object_scale={self.object_scale} must be in [0.25, 3.0]")
        if self.num_objects == 0 and not self.cloth:
            raise ValueError("num_objects=0 needs cloth=True (an empty scene has no task)")
        if not 0 <= self.num_distractors <= 4:
            raise ValueError(f"num_distractors={self.num_distractors} must be in 0..4")
        if self.image_height < 8 or self.image_width < 8:
            raise ValueError(
                f"image size {self.image_height}x{self.image_width} is too small (min 8x8)"
            )
        if not self.cameras:
            raise ValueError("cameras=() must name at least one camera")
        unknown = [c for c in self.cameras if c not in CAMERA_NAMES]
        if unknown:
            raise ValueError(
                f"cameras={list(self.cameras)} has unknown {unknown}; known: {list(CAMERA_NAMES)}"
            )
        if len(set(self.cameras)) != len(self.cameras):
            raise ValueError(f"cameras={list(self.cameras)} repeats a camera")
        if self.substeps < 1 or self.physics_timestep <= 0:
            raise ValueError(
                f"substeps={self.substeps} and physics_timestep={self.physics_timestep} "
                "must be positive"
            )
        if self.settle_steps < 0:
            raise ValueError(f"settle_steps={self.settle_steps} must be >= 0")
        lo, hi = self.workspace_low, self.workspace_high
        if len(lo) != 3 or len(hi) != 3 or any(a >= b for a, b in zip(lo, hi)):
            raise ValueError(f"workspace_low={lo} must be below workspace_high={hi} in x, y, z")
        if lo[2] < 0:
            raise ValueError(f"workspace_low z={lo[2]} is below the table (z=0)")
        for name in ("push_height", "start_height"):
            z = getattr(self, name)
            if not lo[2] <= z <= hi[2]:
                raise ValueError(
                    f"{name}={z} lies outside the workspace z range [{lo[2]}, {hi[2]}]"
                )
        (x0, y0), (x1, y1) = self.object_region
        if x1 <= x0 or y1 <= y0:
            raise ValueError(
                f"object_margin={self.object_margin} leaves no room inside the workspace "
                f"{lo[:2]}..{hi[:2]}"
            )
        n_bodies = self.num_objects + self.num_distractors + (1 if self.action_space == "xy" else 0)
        capacity = max_objects_for_spacing((x1 - x0, y1 - y0), self.min_spacing)
        if n_bodies > capacity:
            raise ValueError(
                f"cannot place num_objects={self.num_objects} + num_distractors="
                f"{self.num_distractors}"
                + (" + the gripper (action_space='xy')" if self.action_space == "xy" else "")
                + f" = {n_bodies} items with min_spacing={self.min_spacing} m in the "
                f"{x1 - x0:.3f} x {y1 - y0:.3f} m object region (at most {capacity} fit); "
                "lower min_spacing or the counts, or enlarge the workspace"
            )
        if not (math.isfinite(self.near_object_start) and 0.0 <= self.near_object_start <= 1.0):
            raise ValueError(
                f"near_object_start={self.near_object_start} must be a probability in [0, 1]"
            )
        if self.near_object_start > 0 and self.num_objects == 0:
            raise ValueError(
                f"near_object_start={self.near_object_start} needs a task object (num_objects=0)"
            )
        gap = tuple(self.near_object_gap)
        if len(gap) != 2 or not all(math.isfinite(g) for g in gap) or not 0 <= gap[0] <= gap[1]:
            raise ValueError(
                f"near_object_gap={self.near_object_gap} must be (low, high) with 0 <= low <= high (m)"
            )
        # > 0: the footprint distances are 0 for touching and for intersecting shapes alike
        if self.placement_gap is not None and not (
            isinstance(self.placement_gap, int | float) and math.isfinite(self.placement_gap) and self.placement_gap > 0
        ):
            raise ValueError(
                f"placement_gap={self.placement_gap!r} must be a distance > 0 (m) between footprints at "
                "reset, or None for the centre spacing alone"
            )
        if self.cloth and self.cloth_count < 3:
            raise ValueError(f"cloth_count={self.cloth_count} must be >= 3")
        if self.finger_force <= 0:
            raise ValueError(f"finger_force={self.finger_force} must be positive")
        for name in ("max_delta_xy", "max_delta_z", "max_delta_yaw"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name}={getattr(self, name)} must be positive")
        # Caught here rather than as a MuJoCo compile error that does not name the field
        # (density, cloth spacing) or as a silently pinned yaw / a wall-less workspace.
        for name, unit in (
            ("object_density", "kg/m^3"),
            ("cloth_spacing", "m"),
            ("yaw_range", "rad"),
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name}={value} must be a positive finite number ({unit})")
        if not (math.isfinite(self.object_margin) and self.object_margin >= 0):
            raise ValueError(
                f"object_margin={self.object_margin} must be >= 0 (m inside the workspace)"
            )
        if self.arena_width is not None and not (
            math.isfinite(self.arena_width) and self.arena_width > 0
        ):
            raise ValueError(
                f"arena_width={self.arena_width} must be a positive finite number (m), or None "
                "for the workspace's x extent"
            )
        if not self.time_limit > 0:  # also refuses NaN; inf = no limit
            raise ValueError(
                f"time_limit={self.time_limit} must be > 0 seconds (inf: no limit)"
            )
        placements = _placements(self.camera_placements, "camera_placements")
        unknown = sorted(set(placements) - set(CAMERA_NAMES))
        if unknown:
            raise ValueError(
                f"camera_placements names unknown cameras {unknown}; known: {list(CAMERA_NAMES)}"
            )
        for name, placement in placements.items():
            placement.validate(f"camera_placements.{name}")
        for name in ("headlight_ambient", "headlight_diffuse", "light_diffuse"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and 0.0 <= value <= 1.0):
                raise ValueError(f"{name}={value!r} must be a grey level in [0, 1]")
        for name in _FRICTION_FIELDS:
            value = getattr(self, name)
            if (
                not isinstance(value, tuple | list)
                or len(value) != 3
                or not all(isinstance(v, int | float) and math.isfinite(v) and v >= 0 for v in value)
                or not value[0] > 0
            ):
                raise ValueError(
                    f"{name}={value!r} must be (sliding, torsional, rolling): 3 finite numbers "
                    ">= 0 with sliding > 0"
                )

    def recorded_settings(self) -> dict[str, Any]:
        """The fields a collection spec records: all but the :data:`RECORDED_WHEN_SET` ones
        left at their defaults and the :data:`RECORDED_UNLESS_NONE` ones set to ``None`` (so
        such specs equal those written before the fields existed)."""
        default = TabletopConfig()
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in RECORDED_WHEN_SET and _scene_value(f.name, value) == _scene_value(f.name, getattr(default, f.name)):
                continue
            if f.name in RECORDED_UNLESS_NONE and value is None:
                continue
            if f.name == "camera_placements":  # the moved cameras only: {side: moved} == {front: default, side: moved}
                value = {n: p.as_json() for n, p in sorted(value.items()) if p != CAMERAS[n]}
            out[f.name] = value
        return out
