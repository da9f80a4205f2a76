"""The dm_control tabletop: a Cartesian two-finger gripper, L-blocks, distractors and cloth.

Suite style (``dm_control.suite``): :class:`TabletopPhysics` is a ``dm_control.mujoco.Physics``
built from MJCF generated in code (:func:`build_xml`), :class:`TabletopTask` is a
``dm_control.rl.control.base.Task`` and :class:`TabletopEnv` is a
``dm_control.rl.control.Environment`` (so it is a ``dm_env.Environment``).

Robot (after the original "cartgripper"): one carriage body on x/y/z slide joints and a yaw
hinge, each driven by a position actuator (gravity-compensated), carrying a palm and two
fingers on slide joints driven by force actuators. An action is a bounded *delta* of the
position targets plus a grasp command; the targets move linearly over the ``substeps`` physics
steps of one control period (the interpolation state lives in ``mjData.userdata`` so it is
part of every saved/restored simulator state).

Ground truth (object poses, reference points projected to pixels with visibility, cloth
points) is available from :meth:`TabletopEnv.ground_truth` and never enters the observation.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass, field

# Must run before dm_control is imported: see cameras.prepare_gl (Mesa EGL + triton segfault).
from vf_lightning.envs import cameras as cams

cams.prepare_gl()

import dm_env  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from dm_control import mujoco as dm_mujoco  # noqa: E402
from dm_control.rl import control  # noqa: E402
from dm_control.suite import base  # noqa: E402
from dm_env import specs  # noqa: E402

from vf_lightning.envs.config import TabletopConfig  # noqa: E402
from vf_lightning.envs.objects import (  # noqa: E402
    CLOTH_NAME,
    TWO_TONE_SHADE,
    SceneParams,
    lblock_boxes,
    lblock_footprint_gap,
    lblock_inertia,
    lblock_outline_distance,
    sample_distractor,
    sample_lblock,
)

__all__ = [
    "CLOTH_POINT_NAMES",
    "STATE_NAMES",
    "GroundTruth",
    "SimState",
    "TabletopEnv",
    "TabletopPhysics",
    "TabletopTask",
    "build_xml",
    "cloth_point_vertices",
    "make_env",
]

#: Components of the observation's ``state`` vector.
STATE_NAMES = ("x", "y", "z", "yaw", "opening")

# Gripper geometry (metres). Fingertips are at the carriage origin's height, so the z joint
# position *is* the fingertip height above the table.
_FINGER_HALF = (0.008, 0.008, 0.03)  # finger box half-sizes (x, y, z)
_FINGER_TRAVEL = 0.04  # each finger closes by this much from fully open
_FINGER_CLOSED_TARGET = _FINGER_TRAVEL + 0.01  # position target of a closing finger
_OPEN_GAP = 0.08  # inner-face distance when fully open
_PALM_HALF = (0.012, 0.055, 0.008)
_PAD_HALF_Y = (
    0.002  # finger pads: thin boxes on the inner faces, the only finger part cloth touches
)
_CLOTH_RADIUS = 0.005  # flex vertex radius: the sheet is 1 cm thick, so fingers can pinch it

_SETTLED_SPEED = 1e-3  # m/s or rad/s: every joint slower than this counts as at rest
_CLOSED_FINGER_REACH = 0.02  # closed fingers' reach from the gripper's centre in the table plane
_PLACEMENT_TRIES = 1000  # whole placements drawn at reset before placement_gap gives up

# userdata layout: [0:4] interpolation start (x, y, z, yaw), [4:8] target, [8] finger command.
_UD_START, _UD_TARGET, _UD_FINGER, _NUSERDATA = slice(0, 4), slice(4, 8), 8, 9


def _fmt(values) -> str:
    return " ".join(f"{float(v):.6g}" for v in np.atleast_1d(values))


def _grey(level: float) -> str:
    """An MJCF RGB triple of one grey level."""
    return _fmt([level] * 3)


def _finger_xml(side: str, sign: int) -> str:
    """One finger body: ``sign`` +1 sits at +y (closes towards -y), -1 the mirror image.

    The finger box collides with rigid bodies; a thin pad on its inner face is the only part
    the cloth touches (collision bit 2).
    """
    fx, fy, fz = _FINGER_HALF
    return f"""      <body name="finger_{side}" pos="0 {sign * (_OPEN_GAP / 2 + fy):g} 0" gravcomp="1">
        <joint name="finger_{side}" type="slide" axis="0 {-sign} 0" range="0 {_FINGER_TRAVEL:g}"
               damping="60" armature="0.01" solreflimit="0.01 1"/>
        <geom name="finger_{side}" class="finger" pos="0 0 {fz:g}" size="{_fmt(_FINGER_HALF)}"
              mass="0.02"/>
        <geom name="finger_{side}_pad" class="finger" pos="0 {-sign * (fy - _PAD_HALF_Y):g} {fz:g}"
              size="{fx:g} {_PAD_HALF_Y:g} {fz:g}" contype="2" conaffinity="2" mass="0"
              group="3"/>
      </body>"""


def build_xml(config: TabletopConfig) -> str:
    """MJCF of the scene for a configuration (object bodies with placeholder shapes).

    Block shapes, colours, masses and poses are written per episode by
    :meth:`TabletopTask.initialize_episode`.
    """
    lo, hi = np.asarray(config.workspace_low), np.asarray(config.workspace_high)
    slack = 0.02
    fz = _FINGER_HALF[2]
    objects = []
    for i in range(config.num_objects):
        objects.append(
            f"""
    <body name="object{i}" pos="0 0 0.02">
      <freejoint name="object{i}"/>
      <geom name="object{i}_long" class="object" size="0.03 0.014 0.02"/>
      <geom name="object{i}_short" class="object" size="0.014 0.02 0.02" pos="0.016 0.034 0"/>
    </body>"""
        )
    for i in range(config.num_distractors):
        objects.append(
            f"""
    <body name="distractor{i}" pos="0 0 0.02">
      <freejoint name="distractor{i}"/>
      <geom name="distractor{i}" class="object" type="cylinder" size="0.02 0.02"/>
    </body>"""
        )
    cloth = ""
    if config.cloth:
        n, s = config.cloth_count, config.cloth_spacing
        # A sheet of triangles inflated by the vertex radius, with stretch-stiff edges (edge
        # equality). Collision bits: the cloth (2) touches the table, the objects and the
        # finger *pads* only, never the finger bodies, so it cannot drape over a finger and
        # stay hooked on it after the fingers open.
        cloth = f"""
    <flexcomp name="{CLOTH_NAME}" type="grid" count="{n} {n} 1" spacing="{s} {s} {s}"
              pos="0 0 {_CLOTH_RADIUS + 0.001:g}" radius="{_CLOTH_RADIUS:g}" dim="2" mass="0.1" rgba="0.85 0.85 0.9 1">
      <edge equality="true" damping="0.002"/>
      <contact condim="4" friction="{_fmt(config.cloth_friction)}" solref="0.01 1" selfcollide="none"
               contype="2" conaffinity="2"/>
    </flexcomp>"""
    camera_xml = "\n    ".join(cams.camera_xml(name, config.camera_placement(name)) for name in cams.CAMERAS)
    fingers = "\n".join(_finger_xml(side, sign) for side, sign in (("left", 1), ("right", -1)))
    opt_w = max(config.image_width, 64)
    opt_h = max(config.image_height, 48)
    kp_xyz, kv_xyz = 1500.0, 60.0
    kp_yaw, kv_yaw = 2.0, 0.12
    # Finger position actuators aim past fully closed, so a grasp squeezes with the saturated
    # force (finger_force) whatever the object's width; open aims at the open limit exactly.
    kp_f = config.finger_force / (_FINGER_CLOSED_TARGET - _FINGER_TRAVEL)
    return f"""
<mujoco model="vf_tabletop">
  <compiler angle="radian" autolimits="true"/>
  <size nuserdata="{_NUSERDATA}"/>
  <option timestep="{config.physics_timestep:g}" integrator="implicitfast" cone="elliptic"
          impratio="10">
    <flag midphase="disable"/>
  </option>
  <visual>
    <quality shadowsize="0" offsamples="0"/>
    <global offwidth="{opt_w}" offheight="{opt_h}"/>
    <headlight ambient="{_grey(config.headlight_ambient)}" diffuse="{_grey(config.headlight_diffuse)}" specular="0 0 0"/>
    <map znear="0.02" zfar="5"/>
  </visual>
  <default>
    <geom solref="0.01 1" solimp="0.95 0.99 0.001"/>
    <default class="object">
      <geom type="box" condim="4" friction="{_fmt(config.object_friction)}" density="{config.object_density:g}"
            contype="1" conaffinity="3"/>
    </default>
    <default class="finger">
      <geom type="box" condim="4" friction="{_fmt(config.finger_friction)}" rgba="0.25 0.25 0.28 1"/>
    </default>
  </default>
  <worldbody>
    <light name="sun" directional="true" pos="0 0 2" dir="0.2 0.3 -1" diffuse="{_grey(config.light_diffuse)}"
           specular="0 0 0" castshadow="false"/>
    <geom name="table" type="plane" size="1.5 1.5 0.5" rgba="0.55 0.5 0.45 1" condim="3"
          contype="1" conaffinity="3"
          friction="{_fmt(config.table_friction)}"/>
    {camera_xml}
    <body name="gripper" gravcomp="1">
      <inertial pos="0 0 0.05" mass="0.5" diaginertia="0.002 0.002 0.002"/>
      <joint name="gripper_x" type="slide" axis="1 0 0" range="{lo[0] - slack:g} {hi[0] + slack:g}"
             armature="0.01"/>
      <joint name="gripper_y" type="slide" axis="0 1 0" range="{lo[1] - slack:g} {hi[1] + slack:g}"
             armature="0.01"/>
      <joint name="gripper_z" type="slide" axis="0 0 1" range="0 {hi[2] + slack:g}" armature="0.01"/>
      <joint name="gripper_yaw" type="hinge" axis="0 0 1"
             range="{-config.yaw_range - 0.1:g} {config.yaw_range + 0.1:g}" armature="0.002"/>
      <geom name="palm" type="box" pos="0 0 {2 * fz + _PALM_HALF[2]:g}" size="{_fmt(_PALM_HALF)}"
            rgba="0.3 0.3 0.33 1" condim="3"/>
      <geom name="wrist" type="cylinder" pos="0 0 {2 * fz + 0.1:g}" size="0.012 0.09"
            rgba="0.35 0.35 0.38 1" contype="0" conaffinity="0" mass="0"/>
{fingers}
    </body>{"".join(objects)}{cloth}
  </worldbody>
  <contact>
    <exclude body1="finger_left" body2="finger_right"/>
  </contact>
  <actuator>
    <position name="gripper_x" joint="gripper_x" kp="{kp_xyz:g}" kv="{kv_xyz:g}"
              ctrlrange="{lo[0]:g} {hi[0]:g}" forcerange="-40 40"/>
    <position name="gripper_y" joint="gripper_y" kp="{kp_xyz:g}" kv="{kv_xyz:g}"
              ctrlrange="{lo[1]:g} {hi[1]:g}" forcerange="-40 40"/>
    <position name="gripper_z" joint="gripper_z" kp="{kp_xyz:g}" kv="{kv_xyz:g}"
              ctrlrange="{lo[2]:g} {hi[2]:g}" forcerange="-40 40"/>
    <position name="gripper_yaw" joint="gripper_yaw" kp="{kp_yaw:g}" kv="{kv_yaw:g}"
              ctrlrange="{-config.yaw_range:g} {config.yaw_range:g}" forcerange="-2 2"/>
    <position name="finger_left" joint="finger_left" kp="{kp_f:g}" ctrlrange="0 {_FINGER_CLOSED_TARGET:g}"
              forcerange="{-config.finger_force:g} {config.finger_force:g}"/>
    <position name="finger_right" joint="finger_right" kp="{kp_f:g}" ctrlrange="0 {_FINGER_CLOSED_TARGET:g}"
              forcerange="{-config.finger_force:g} {config.finger_force:g}"/>
  </actuator>
</mujoco>
"""


@dataclass
class SimState:
    """Everything needed to put the simulator back exactly where it was.

    Attributes:
        physics: ``mj_getState(..., mjSTATE_INTEGRATION)``: time, qpos, qvel, activations,
            warm-start accelerations, controls and the interpolation targets (userdata).
        scene: the episode's block and distractor shapes/colours (they live in the model).
        step_count: control steps taken in the episode so far (``dm_control``'s counter,
            which ends the episode at ``time_limit``); ``None`` leaves the counter as it is.
    """

    physics: np.ndarray
    scene: SceneParams
    step_count: int | None = None

    def copy(self) -> SimState:
        return SimState(physics=self.physics.copy(), scene=self.scene, step_count=self.step_count)


@dataclass
class GroundTruth:
    """Simulator ground truth for oracles and scoring; never part of the observation.

    ``N`` = objects + distractors (task objects first), ``V`` cameras, ``K`` cloth points.

    Attributes:
        object_positions: ``[N, 3]`` reference points (body origins) in the world (m).
        object_quaternions: ``[N, 4]`` orientations (w, x, y, z).
        object_yaws: ``[N]`` rotation about world z (rad).
        is_distractor: ``[N]`` bool.
        object_pixels: ``[N, V, 2]`` reference points projected to ``(row, col)`` floats.
        object_visible: ``[N, V]`` in frame and not occluded.
        gripper: ``[5]`` x, y, z, yaw, opening (same as the observed ``state``).
        camera_matrices: ``[V, 3, 4]`` pinhole matrices (:func:`cameras.camera_matrix`).
        cloth_points: ``[K, 3]`` cloth points named by ``CLOTH_POINT_NAMES`` (4 corners, 4
            edge midpoints, centre); ``K = 0`` without cloth.
        cloth_pixels: ``[K, V, 2]``; ``cloth_visible``: ``[K, V]`` (in frame only; MuJoCo's
            ray casting ignores flex occluders).
    """

    object_positions: np.ndarray
    object_quaternions: np.ndarray
    object_yaws: np.ndarray
    is_distractor: np.ndarray
    object_pixels: np.ndarray
    object_visible: np.ndarray
    gripper: np.ndarray
    camera_matrices: np.ndarray
    cloth_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    cloth_pixels: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 2)))
    cloth_visible: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), dtype=bool))

    @property
    def point_pixels(self) -> np.ndarray:
        """``[N + K, V, 2]``: object reference points, then cloth points (task designations)."""
        return np.concatenate(
            [self.object_pixels, self.cloth_pixels.reshape(-1, *self.object_pixels.shape[1:])]
        )

    @property
    def point_positions(self) -> np.ndarray:
        """``[N + K, 3]``: object reference points, then cloth points."""
        return np.concatenate([self.object_positions, self.cloth_points.reshape(-1, 3)])

    @property
    def point_visible(self) -> np.ndarray:
        """``[N + K, V]``."""
        return np.concatenate(
            [self.object_visible, self.cloth_visible.reshape(-1, self.object_visible.shape[1])]
        )

    def as_dict(self) -> dict[str, np.ndarray]:
        """Plain ``{name: array}`` (for storage)."""
        return {k: np.asarray(v) for k, v in self.__dict__.items()}


#: Names of the cloth ground-truth points, in ``GroundTruth.cloth_points`` order. Vertex
#: ``i * n + j`` is grid cell (i, j), with i along world x and j along world y.
CLOTH_POINT_NAMES = (
    "corner_i0_j0",
    "corner_i0_j1",
    "corner_i1_j0",
    "corner_i1_j1",
    "edge_i0",
    "edge_i1",
    "edge_j0",
    "edge_j1",
    "centre",
)


def cloth_point_vertices(n: int) -> list[int]:
    """Vertex indices of :data:`CLOTH_POINT_NAMES` in an ``n x n`` grid (edge midpoints and
    the centre are the middle vertices, exact for odd ``n``)."""
    h = n // 2
    return [0, n - 1, n * (n - 1), n * n - 1, h, (n - 1) * n + h, h * n, h * n + n - 1, h * n + h]


class TabletopPhysics(dm_mujoco.Physics):
    """``dm_control`` physics of the tabletop with named accessors and interpolated control."""

    def step(self, nstep: int = 1) -> None:
        """Advance ``nstep`` physics steps, moving the position targets linearly.

        Over these steps the x/y/z/yaw actuator targets go from ``userdata[0:4]`` to
        ``userdata[4:8]``; the fingers get ``userdata[8]``. Afterwards the start is set to the
        target (holding still until the next action) and position-dependent quantities
        (kinematics, cameras, flex vertices) are brought up to date for rendering and ground
        truth.
        """
        m, d = self.model.ptr, self.data.ptr
        ud = d.userdata
        start = ud[_UD_START].copy()
        delta = ud[_UD_TARGET] - start
        with self.check_invalid_state():
            d.ctrl[4:6] = _FINGER_CLOSED_TARGET if ud[_UD_FINGER] > 0 else 0.0
            for k in range(nstep):
                d.ctrl[0:4] = start + ((k + 1) / nstep) * delta
                mujoco.mj_step(m, d)
            ud[_UD_START] = ud[_UD_TARGET]
            mujoco.mj_fwdPosition(m, d)

    # ------------------------------------------------------------------ named state
    def gripper_state(self) -> np.ndarray:
        """``[5]`` fingertip x, y, z (m), yaw (rad), finger opening (m)."""
        q = self.data.qpos
        opening = _OPEN_GAP - q[self._finger_qadr[0]] - q[self._finger_qadr[1]]
        # Squeezing the closed limits compresses them by a few mm: report 0, not a negative gap.
        return np.array([q[0], q[1], q[2], q[3], min(max(opening, 0.0), _OPEN_GAP)])

    def set_gripper(self, xyz: np.ndarray, yaw: float, closed: bool) -> None:
        """Teleport the gripper and its targets (used at reset and for rendering goals)."""
        q = self.data.qpos
        q[0:3] = xyz
        q[3] = yaw
        travel = _FINGER_TRAVEL if closed else 0.0
        q[self._finger_qadr[0]] = travel
        q[self._finger_qadr[1]] = travel
        self.data.qvel[:] = 0.0
        ud = self.data.userdata
        ud[_UD_START] = [*xyz, yaw]
        ud[_UD_TARGET] = [*xyz, yaw]
        ud[_UD_FINGER] = 1.0 if closed else -1.0
        self.data.ctrl[0:4] = ud[_UD_TARGET]
        self.data.ctrl[4:6] = _FINGER_CLOSED_TARGET if closed else 0.0

    @property
    def targets(self) -> np.ndarray:
        """``[4]`` current x, y, z, yaw position targets."""
        return self.data.userdata[_UD_TARGET].copy()

    def set_targets(self, target: np.ndarray, finger: float) -> None:
        """Set the targets reached at the end of the next control period."""
        ud = self.data.userdata
        ud[_UD_TARGET] = target
        ud[_UD_FINGER] = finger

    @property
    def _finger_qadr(self) -> tuple[int, int]:
        cached = getattr(self, "_finger_qadr_cache", None)
        if cached is None:
            m = self.model.ptr
            cached = (
                int(m.jnt_qposadr[m.joint("finger_left").id]),
                int(m.jnt_qposadr[m.joint("finger_right").id]),
            )
            self._finger_qadr_cache = cached
        return cached


class TabletopTask(base.Task):
    """Play task of the tabletop: random scene at reset, no reward (reward hooks for goals).

    Args:
        config: the environment configuration (validated).
        random: seed or ``np.random.RandomState`` for scene sampling.
    """

    def __init__(self, config: TabletopConfig, random=None):
        super().__init__(random=random)
        self.config = config
        self.scene = SceneParams()
        self._renderer: cams.MultiCameraRenderer | None = None
        self._ids: dict | None = None
        #: Optional ``callable(physics) -> float`` used as reward (set by task specs).
        self.reward_fn = None

    # ------------------------------------------------------------------ model indices
    def _indices(self, physics: TabletopPhysics) -> dict:
        if self._ids is None:
            m = physics.model.ptr
            cfg = self.config
            ids: dict = {"object_body": [], "object_geoms": [], "object_qadr": []}
            for i in range(cfg.num_objects):
                b = m.body(f"object{i}").id
                ids["object_body"].append(b)
                ids["object_geoms"].append(
                    (m.geom(f"object{i}_long").id, m.geom(f"object{i}_short").id)
                )
                ids["object_qadr"].append(int(m.jnt_qposadr[m.joint(f"object{i}").id]))
            for i in range(cfg.num_distractors):
                b = m.body(f"distractor{i}").id
                ids["object_body"].append(b)
                ids["object_geoms"].append((m.geom(f"distractor{i}").id,))
                ids["object_qadr"].append(int(m.jnt_qposadr[m.joint(f"distractor{i}").id]))
            ids["camera"] = [m.camera(name).id for name in cfg.cameras]
            if cfg.cloth:
                fid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_FLEX, CLOTH_NAME)
                adr, num = int(m.flex_vertadr[fid]), int(m.flex_vertnum[fid])
                n = cfg.cloth_count
                ids["cloth_vert"] = (adr, num)
                ids["cloth_points"] = [adr + k for k in cloth_point_vertices(n)]
                bodies = m.flex_vertbodyid[adr : adr + num]
                qadr, dofadr = [], []
                for body in bodies:
                    jnt0, nj = int(m.body_jntadr[body]), int(m.body_jntnum[body])
                    qadr.append([int(m.jnt_qposadr[j]) for j in range(jnt0, jnt0 + nj)])
                    dofadr.append([int(m.jnt_dofadr[j]) for j in range(jnt0, jnt0 + nj)])
                ids["cloth_qadr"], ids["cloth_dofadr"] = qadr, dofadr
            self._ids = ids
        return self._ids

    @property
    def num_bodies(self) -> int:
        return self.config.num_objects + self.config.num_distractors

    # ------------------------------------------------------------------ direct pose access
    def set_object_pose(
        self, physics: TabletopPhysics, index: int, position, yaw: float | None = None
    ) -> None:
        """Teleport object ``index`` (task objects first, then distractors) to a pose.

        ``position`` is the reference point ``[3]`` (``[2]``: resting on the table); ``yaw``
        about world z (``None``: keep the current orientation). Velocities of the object are
        zeroed. Call ``physics.forward()`` before rendering / ground truth.
        """
        adr = self._indices(physics)["object_qadr"][index]
        q = physics.data.qpos
        p = np.asarray(position, dtype=np.float64)
        if p.shape == (2,):
            heights = [b.height for b in self.scene.blocks] + [
                d.height for d in self.scene.distractors
            ]
            p = np.array([p[0], p[1], heights[index] / 2])
        q[adr : adr + 3] = p
        if yaw is not None:
            q[adr + 3 : adr + 7] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
        m = physics.model.ptr
        dof = m.jnt_dofadr[m.body_jntadr[self._indices(physics)["object_body"][index]]]
        physics.data.qvel[dof : dof + 6] = 0.0

    def cloth_vertices(self, physics: TabletopPhysics) -> np.ndarray:
        """``[n * n, 3]`` cloth vertex positions; vertex ``i * n + j`` is grid cell (i, j)."""
        adr, num = self._indices(physics)["cloth_vert"]
        return physics.data.flexvert_xpos[adr : adr + num].copy()

    def set_cloth_vertices(self, physics: TabletopPhysics, positions: np.ndarray) -> None:
        """Teleport every cloth vertex (``[n * n, 3]`` world positions), zeroing velocities."""
        ids = self._indices(physics)
        current = self.cloth_vertices(physics)
        q, qvel = physics.data.qpos, physics.data.qvel
        for k, (qadr, dofadr) in enumerate(zip(ids["cloth_qadr"], ids["cloth_dofadr"])):
            for axis, (a, v) in enumerate(zip(qadr[:3], dofadr[:3])):
                q[a] += positions[k, axis] - current[k, axis]
                qvel[v] = 0.0

    # ------------------------------------------------------------------ episode
    def initialize_episode(self, physics: TabletopPhysics) -> None:
        """Draw shapes, colours and poses, write them into the model, settle the scene."""
        cfg = self.config
        rng = self.random
        scene = SceneParams(
            blocks=[
                sample_lblock(rng, cfg.object_split, cfg.object_scale)
                for _ in range(cfg.num_objects)
            ],
            distractors=[sample_distractor(rng) for _ in range(cfg.num_distractors)],
        )
        self.apply_scene(physics, scene)

        lo, hi = np.asarray(cfg.workspace_low), np.asarray(cfg.workspace_high)
        # (no draw when near_object_start is 0: uniform-start episodes are bit-identical to
        # those collected before the option existed)
        near = cfg.near_object_start > 0 and rng.uniform() < cfg.near_object_start
        gxy = None if near else rng.uniform(lo[:2] + 0.03, hi[:2] - 0.03)
        low_start = cfg.action_space == "xy"
        gz = cfg.push_height if low_start else cfg.start_height
        closed = cfg.action_space != "xyz_yaw_grasp"

        cloth_offset = np.zeros(2)
        if cfg.cloth:
            cloth_offset = rng.uniform(-0.04, 0.04, size=2)

        radii = [b.radius for b in scene.blocks] + [d.radius for d in scene.distractors]
        fixed_gripper = gxy if low_start else None  # the gripper is an obstacle at push height
        xy = self._sample_positions(rng, radii, fixed_gripper, cloth_offset)
        yaws = rng.uniform(-np.pi, np.pi, size=self.num_bodies)
        if cfg.placement_gap is not None:
            # Rejection: a placement whose footprints come closer than placement_gap is drawn
            # again, whole (positions and yaws), so the accepted ones are uniform over the valid
            # set; a placement that is clear draws nothing more (the scene it gave before).
            for _attempt in range(_PLACEMENT_TRIES):
                if self._placement_clear(scene, xy, yaws, fixed_gripper):
                    break
                xy = self._sample_positions(rng, radii, fixed_gripper, cloth_offset)
                yaws = rng.uniform(-np.pi, np.pi, size=self.num_bodies)
            else:
                raise ValueError(
                    f"could not place {len(scene.blocks)} blocks and {len(scene.distractors)} "
                    f"distractors with placement_gap={cfg.placement_gap} m between their footprints "
                    f"after {_PLACEMENT_TRIES} tries; lower placement_gap or the counts, or raise "
                    "min_spacing"
                )
        if near:
            gxy = self._near_object_start(rng, scene, xy, yaws)

        physics.set_gripper(np.array([gxy[0], gxy[1], gz]), 0.0, closed)
        ids = self._indices(physics)
        q = physics.data.qpos
        heights = [b.height for b in scene.blocks] + [d.height for d in scene.distractors]
        for i, adr in enumerate(ids["object_qadr"]):
            q[adr : adr + 3] = [xy[i, 0], xy[i, 1], heights[i] / 2]
            q[adr + 3 : adr + 7] = [np.cos(yaws[i] / 2), 0.0, 0.0, np.sin(yaws[i] / 2)]
        if cfg.cloth:
            for qadr in ids["cloth_qadr"]:
                if len(qadr) >= 2:
                    q[qadr[0]] += cloth_offset[0]
                    q[qadr[1]] += cloth_offset[1]
        physics.data.qvel[:] = 0.0
        physics.forward()
        # Settle: up to settle_steps control periods, stopping once nothing moves (objects are
        # placed at their resting height, so this usually takes a few periods).
        for k in range(cfg.settle_steps):
            physics.step(cfg.substeps)
            if k >= 1 and float(np.max(np.abs(physics.data.qvel))) < _SETTLED_SPEED:
                break

    def _placement_clear(self, scene: SceneParams, xy: np.ndarray, yaws: np.ndarray, gripper_xy) -> bool:
        """Every pair of placed footprints at least ``placement_gap`` apart: blocks' L outlines,
        distractor discs and, at a push-height start (``gripper_xy`` given), the closed
        fingers' disc of radius :data:`_CLOSED_FINGER_REACH`."""
        gap = float(self.config.placement_gap)
        nb = len(scene.blocks)
        discs = [(xy[nb + k], d.radius) for k, d in enumerate(scene.distractors)]
        if gripper_xy is not None:
            discs.append((np.asarray(gripper_xy, dtype=float), _CLOSED_FINGER_REACH))
        for i in range(nb):
            for j in range(i + 1, nb):
                if lblock_footprint_gap(scene.blocks[i], xy[i], float(yaws[i]), scene.blocks[j], xy[j], float(yaws[j])) < gap:
                    return False
            for centre, radius in discs:
                if lblock_outline_distance(scene.blocks[i], xy[i], float(yaws[i]), centre) - radius < gap:
                    return False
        for a in range(len(discs)):
            for b in range(a + 1, len(discs)):
                if np.linalg.norm(discs[a][0] - discs[b][0]) - discs[a][1] - discs[b][1] < gap:
                    return False
        return True

    def _near_object_start(self, rng, scene: SceneParams, xy: np.ndarray, yaws: np.ndarray) -> np.ndarray:
        """A gripper start next to a random task block (``near_object_start``).

        A point is drawn uniformly in the disc around the chosen block that reaches
        ``near_object_gap[1]`` past its bounding radius, and kept when its distance to that
        block's outline lies in ``near_object_gap``, every other body is at least
        ``near_object_gap[0]`` away, and it is inside the gripper's start region.
        """
        cfg = self.config
        g_lo, g_hi = (float(g) for g in cfg.near_object_gap)
        lo = np.asarray(cfg.workspace_low[:2], dtype=float) + 0.03
        hi = np.asarray(cfg.workspace_high[:2], dtype=float) - 0.03
        nb = len(scene.blocks)

        def distance(p: np.ndarray, k: int) -> float:
            if k >= nb:  # distractor cylinder
                return float(np.linalg.norm(p - xy[k])) - scene.distractors[k - nb].radius
            return lblock_outline_distance(scene.blocks[k], xy[k], float(yaws[k]), p)

        for _attempt in range(2000):
            i = int(rng.randint(nb))
            reach = scene.blocks[i].radius + g_hi
            r = reach * np.sqrt(rng.uniform())
            angle = rng.uniform(-np.pi, np.pi)
            p = xy[i] + r * np.array([np.cos(angle), np.sin(angle)])
            if np.any(p < lo) or np.any(p > hi):
                continue
            if not g_lo <= distance(p, i) <= g_hi:
                continue
            if all(distance(p, k) >= g_lo for k in range(len(xy)) if k != i):
                return p
        raise ValueError(
            f"could not start the gripper next to a block with near_object_gap={cfg.near_object_gap} "
            f"m among {nb} blocks and {len(scene.distractors)} distractors after 2000 tries; "
            "widen near_object_gap or lower near_object_start"
        )

    def _sample_positions(self, rng, radii, gripper_xy, cloth_offset) -> np.ndarray:
        cfg = self.config
        (x0, y0), (x1, y1) = cfg.object_region
        n = len(radii)
        placed: list[np.ndarray] = []
        fixed: list[np.ndarray] = [] if gripper_xy is None else [np.asarray(gripper_xy)]
        half_cloth = (cfg.cloth_count - 1) * cfg.cloth_spacing / 2 if cfg.cloth else 0.0
        for i in range(n):
            for _attempt in range(2000):
                p = rng.uniform([x0, y0], [x1, y1])
                if any(np.linalg.norm(p - o) < cfg.min_spacing for o in placed + fixed):
                    continue
                if cfg.cloth and np.all(np.abs(p - cloth_offset) < half_cloth + radii[i] + 0.01):
                    continue
                placed.append(p)
                break
            else:
                raise ValueError(
                    f"could not place object {i} of {n} with min_spacing={cfg.min_spacing} m in "
                    f"the object region x=[{x0:.3f}, {x1:.3f}], y=[{y0:.3f}, {y1:.3f}]"
                    + (f" around a {2 * half_cloth:.3f} m cloth" if cfg.cloth else "")
                    + " after 2000 tries; lower min_spacing or num_objects/num_distractors"
                )
        return np.array(placed).reshape(n, 2)

    def apply_scene(self, physics: TabletopPhysics, scene: SceneParams) -> None:
        """Write block/distractor shapes, colours, masses and collision bounds into the model."""
        m = physics.model.ptr
        ids = self._indices(physics)
        density = self.config.object_density
        for i, block in enumerate(scene.blocks):
            body = ids["object_body"][i]
            ga, gb = ids["object_geoms"][i]
            size_a, pos_a, size_b, pos_b = lblock_boxes(block)
            shade_b = TWO_TONE_SHADE if self.config.object_two_tone else 1.0
            for g, size, pos, shade in ((ga, size_a, pos_a, 1.0), (gb, size_b, pos_b, shade_b)):
                m.geom_size[g] = size
                m.geom_pos[g] = pos
                m.geom_rgba[g] = np.concatenate([block.rgba[:3] * shade, block.rgba[3:]])
                m.geom_rbound[g] = float(np.linalg.norm(size))
                m.geom_aabb[g] = np.concatenate([np.zeros(3), size])
            mass, com, inertia, quat = lblock_inertia(block, density)
            m.body_mass[body] = mass
            m.body_ipos[body] = com
            m.body_iquat[body] = quat
            m.body_inertia[body] = inertia
        for j, dis in enumerate(scene.distractors):
            i = len(scene.blocks) + j
            body = ids["object_body"][i]
            (g,) = ids["object_geoms"][i]
            r, h2 = dis.radius, dis.height / 2
            m.geom_size[g] = [r, h2, 0.0]
            m.geom_rgba[g] = dis.rgba
            m.geom_rbound[g] = float(np.hypot(r, h2))
            m.geom_aabb[g] = [0.0, 0.0, 0.0, r, r, h2]
            mass = density * np.pi * r * r * 2 * h2
            m.body_mass[body] = mass
            m.body_ipos[body] = 0.0
            m.body_iquat[body] = [1.0, 0.0, 0.0, 0.0]
            m.body_inertia[body] = [
                mass * (3 * r * r + 4 * h2 * h2) / 12,
                mass * (3 * r * r + 4 * h2 * h2) / 12,
                mass * r * r / 2,
            ]
        mujoco.mj_setConst(m, physics.data.ptr)
        self.scene = scene

    # ------------------------------------------------------------------ control
    def action_spec(self, physics: TabletopPhysics) -> specs.BoundedArray:
        cfg = self.config
        bounds = {
            "dx": cfg.max_delta_xy,
            "dy": cfg.max_delta_xy,
            "dz": cfg.max_delta_z,
            "dyaw": cfg.max_delta_yaw,
            "grasp": 1.0,
        }
        high = np.array([bounds[n] for n in cfg.action_names], dtype=np.float64)
        return specs.BoundedArray(
            shape=(cfg.action_dim,),
            dtype=np.float64,
            minimum=-high,
            maximum=high,
            name=",".join(cfg.action_names),
        )

    def check_action(self, action) -> np.ndarray:
        """Validate an action (shape, finiteness, bounds) and return it clipped, as float64.

        Raises:
            ValueError: wrong shape, NaN/inf, or (with ``clip_actions=False``) out of bounds;
                the message names the offending values.
        """
        cfg = self.config
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (cfg.action_dim,):
            raise ValueError(
                f"action has shape {a.shape}, expected ({cfg.action_dim},) "
                f"{cfg.action_names} for action_space={cfg.action_space!r}; got {action!r}"
            )
        bad = ~np.isfinite(a)
        if bad.any():
            where = ", ".join(f"{cfg.action_names[i]}={a[i]}" for i in np.flatnonzero(bad))
            raise ValueError(f"action has non-finite values ({where}): {a.tolist()}")
        high = self.action_spec(None).maximum
        if not cfg.clip_actions and np.any(np.abs(a) > high + 1e-9):
            idx = np.flatnonzero(np.abs(a) > high + 1e-9)
            where = ", ".join(
                f"{cfg.action_names[i]}={a[i]} not in [{-high[i]}, {high[i]}]" for i in idx
            )
            raise ValueError(f"action out of bounds ({where}) and clip_actions=False")
        return np.clip(a, -high, high)

    def before_step(self, action, physics: TabletopPhysics) -> None:
        """Turn a delta action into new position targets (clipped to the workspace)."""
        cfg = self.config
        a = self.check_action(action)
        full = dict(zip(cfg.action_names, a))
        target = physics.data.userdata[_UD_TARGET].copy()
        target[0] += full["dx"]
        target[1] += full["dy"]
        if cfg.action_space == "xy":
            target[2] = cfg.push_height
        else:
            target[2] += full["dz"]
        target[3] += full.get("dyaw", 0.0)
        target[0:3] = np.clip(target[0:3], cfg.workspace_low, cfg.workspace_high)
        target[3] = np.clip(target[3], -cfg.yaw_range, cfg.yaw_range)
        if "grasp" in full:
            finger = 1.0 if full["grasp"] > 0 else -1.0
        else:
            finger = 1.0
        physics.set_targets(target, finger)

    # ------------------------------------------------------------------ observation
    def renderer(self, physics: TabletopPhysics) -> cams.MultiCameraRenderer:
        if self._renderer is None:
            cfg = self.config
            self._renderer = cams.MultiCameraRenderer(
                physics.model.ptr, cfg.image_height, cfg.image_width, cfg.cameras
            )
        return self._renderer

    def render(self, physics: TabletopPhysics) -> np.ndarray:
        """``[V, H, W, 3]`` uint8 images of the current state."""
        return self.renderer(physics).render(physics.data.ptr)

    def get_observation(self, physics: TabletopPhysics) -> collections.OrderedDict:
        return collections.OrderedDict(
            images=self.render(physics),
            state=physics.gripper_state().astype(np.float32),
        )

    def observation_spec(self, physics: TabletopPhysics) -> collections.OrderedDict:
        cfg = self.config
        return collections.OrderedDict(
            images=specs.BoundedArray(
                shape=(cfg.num_cameras, cfg.image_height, cfg.image_width, 3),
                dtype=np.uint8,
                minimum=0,
                maximum=255,
                name="images",
            ),
            state=specs.Array(shape=(len(STATE_NAMES),), dtype=np.float32, name="state"),
        )

    def get_reward(self, physics: TabletopPhysics) -> float:
        return 0.0 if self.reward_fn is None else float(self.reward_fn(physics))

    # ------------------------------------------------------------------ ground truth
    def ground_truth(self, physics: TabletopPhysics) -> GroundTruth:
        """Object poses and their pixels in every camera (see :class:`GroundTruth`)."""
        cfg = self.config
        m, d = physics.model.ptr, physics.data.ptr
        ids = self._indices(physics)
        bodies = ids["object_body"]
        pos = d.xpos[bodies].copy()
        quat = d.xquat[bodies].copy()
        yaw = np.arctan2(
            2 * (quat[:, 0] * quat[:, 3] + quat[:, 1] * quat[:, 2]),
            1 - 2 * (quat[:, 2] ** 2 + quat[:, 3] ** 2),
        )
        V = cfg.num_cameras
        mats = np.stack(
            [cams.camera_matrix(m, d, c, cfg.image_height, cfg.image_width) for c in ids["camera"]]
        )
        pix = np.zeros((len(bodies), V, 2))
        vis = np.zeros((len(bodies), V), dtype=bool)
        for v, cam in enumerate(ids["camera"]):
            px, depth = cams.project(pos, mats[v])
            pix[:, v] = px
            vis[:, v] = cams.visible(
                m, d, cam, pos, px, depth, bodies, cfg.image_height, cfg.image_width
            )
        gt = GroundTruth(
            object_positions=pos,
            object_quaternions=quat,
            object_yaws=yaw,
            is_distractor=np.array(
                [False] * cfg.num_objects + [True] * cfg.num_distractors, dtype=bool
            ),
            object_pixels=pix,
            object_visible=vis,
            gripper=physics.gripper_state(),
            camera_matrices=mats,
        )
        if cfg.cloth:
            pts = d.flexvert_xpos[ids["cloth_points"]].copy()
            cpix = np.zeros((len(pts), V, 2))
            cvis = np.zeros((len(pts), V), dtype=bool)
            for v in range(V):
                px, depth = cams.project(pts, mats[v])
                cpix[:, v] = px
                cvis[:, v] = cams.in_image(px, depth, cfg.image_height, cfg.image_width)
            gt.cloth_points, gt.cloth_pixels, gt.cloth_visible = pts, cpix, cvis
        return gt


class TabletopEnv(control.Environment):
    """The tabletop as a ``dm_control`` / ``dm_env`` environment.

    Args:
        config: :class:`TabletopConfig` (defaults if ``None``); validated here.
        seed: seed of the scene stream; ``reset(seed=...)`` reseeds it for one episode.

    Observations: ``images`` ``[V, H, W, 3]`` uint8 and ``state`` ``[5]`` float32
    (:data:`STATE_NAMES`). Actions: see :meth:`TabletopTask.action_spec`.
    """

    def __init__(self, config: TabletopConfig | None = None, seed: int | None = None):
        config = TabletopConfig() if config is None else config
        config.validate()
        self.config = config
        physics = TabletopPhysics.from_xml_string(build_xml(config))
        task = TabletopTask(config, random=seed)
        super().__init__(
            physics,
            task,
            time_limit=config.time_limit,
            n_sub_steps=config.substeps,
            legacy_step=False,
        )

    # ------------------------------------------------------------------ dm_env
    def reset(self, seed: int | None = None) -> dm_env.TimeStep:
        """Start an episode; with ``seed`` the scene is drawn from ``RandomState(seed)``."""
        if seed is not None:
            self.task.random.seed(int(seed))
        return super().reset()

    # ------------------------------------------------------------------ extras
    def render(self) -> np.ndarray:
        """``[V, H, W, 3]`` uint8 images of the current state, without stepping."""
        return self.task.render(self.physics)

    def ground_truth(self) -> GroundTruth:
        """Ground truth of the current state (see :class:`GroundTruth`)."""
        return self.task.ground_truth(self.physics)

    def camera_matrices(self) -> np.ndarray:
        """``[V, 3, 4]`` the cameras' calibration (:func:`cameras.camera_matrix`), as a
        calibrated robot knows it; the same as ``ground_truth().camera_matrices``."""
        cfg, physics = self.task.config, self.physics
        ids = self.task._indices(physics)
        m, d = physics.model.ptr, physics.data.ptr
        return np.stack([cams.camera_matrix(m, d, c, cfg.image_height, cfg.image_width) for c in ids["camera"]])

    def get_sim_state(self) -> SimState:
        """Snapshot of the simulator (physics integration state + episode shapes)."""
        m, d = self.physics.model.ptr, self.physics.data.ptr
        sig = mujoco.mjtState.mjSTATE_INTEGRATION
        buf = np.empty(mujoco.mj_stateSize(m, sig))
        mujoco.mj_getState(m, d, buf, sig)
        return SimState(physics=buf, scene=self.task.scene, step_count=int(self._step_count))

    def set_sim_state(self, state: SimState) -> None:
        """Restore a :meth:`get_sim_state` snapshot exactly (same future under same actions).

        The episode's step counter is restored too, so with a finite ``time_limit`` the episode
        ends after as many further steps as it would have from the snapshot (rollouts from a
        restored state do not use up the episode's time).
        """
        m, d = self.physics.model.ptr, self.physics.data.ptr
        if state.scene is not self.task.scene:
            self.task.apply_scene(self.physics, state.scene)
        mujoco.mj_setState(m, d, state.physics, mujoco.mjtState.mjSTATE_INTEGRATION)
        mujoco.mj_forward(m, d)
        if state.step_count is not None:
            self._step_count = int(state.step_count)
        # An episode in progress continues from here (no automatic reset on the next step).
        self._reset_next_step = False

    @property
    def state_names(self) -> tuple[str, ...]:
        return STATE_NAMES

    @property
    def control_timestep_s(self) -> float:
        return self.config.control_timestep

    def close(self) -> None:
        if self.task._renderer is not None:
            self.task._renderer.close()
        super().close()


def make_env(
    config: TabletopConfig | None = None, seed: int | None = None, **overrides
) -> TabletopEnv:
    """Build a :class:`TabletopEnv`; keyword ``overrides`` replace config fields.

    Example::

        env = make_env(num_objects=2, action_space="xyz_yaw_grasp", seed=0)
        ts = env.reset()
        ts.observation["images"].shape  # (2, 48, 64, 3)
    """
    from dataclasses import replace

    config = TabletopConfig() if config is None else config
    if overrides:
        config = replace(config, **overrides)
    return TabletopEnv(config, seed=seed)
