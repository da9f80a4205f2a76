"""vf_lightning.envs: the dm_control tabletop (issue 3; DESIGN.md §4).

Public API (stable: extended, never renamed)
============================================

Configuration
-------------
``TabletopConfig`` (dataclass, :mod:`vf_lightning.envs.config`): every knob typed and
documented; buildable from YAML by jsonargparse. Main fields: ``num_objects`` (0-4),
``num_distractors``, ``object_split`` (``"train"``/``"heldout"``), ``cloth``,
``image_height=48``, ``image_width=64``, ``cameras=("front", "side")``, ``action_space`` in
``{"xy", "xyz", "xyz_yaw_grasp"}``, ``max_delta_xy/z/yaw``, ``physics_timestep``,
``substeps``, ``settle_steps=40``, ``workspace_low/high``, ``min_spacing``. ``validate()``
raises ``ValueError`` naming impossible values (e.g. too many objects for the spacing).

Environment
-----------
``make_env(config=None, seed=None, **overrides) -> TabletopEnv`` and
``TabletopEnv(config, seed)``, a real ``dm_control.rl.control.Environment`` (dm_env) whose task
is ``TabletopTask(dm_control.suite.base.Task)`` on ``TabletopPhysics(dm_control.mujoco.Physics)``.

* ``env.reset(seed=None) -> TimeStep``: new random scene (seeded: same seed, same scene, same
  images, same ground truth); the scene is settled for ``settle_steps`` control periods.
* ``env.step(action) -> TimeStep``. ``action`` is ``[A]`` deltas, bounds in
  ``env.action_spec()`` (a ``BoundedArray``):

  - ``"xy"``: ``(dx, dy)``; gripper at ``push_height``, fingers closed (a pusher);
  - ``"xyz"``: ``(dx, dy, dz)``; fingers closed;
  - ``"xyz_yaw_grasp"``: ``(dx, dy, dz, dyaw, grasp)``; ``grasp > 0`` closes, ``<= 0`` opens.

  Targets move linearly over ``substeps`` physics steps and are clipped to the workspace.
  Finite out-of-bound values are clipped (``clip_actions=True``) or raise; NaN/inf or a wrong
  shape raise ``ValueError`` naming the values.
* ``TimeStep.observation``: ``images`` ``[V, H, W, 3]`` uint8 (V = ``len(cameras)``, in that
  order) and ``state`` ``[5]`` float32 = ``STATE_NAMES`` = (x, y, z, yaw, opening): fingertip
  position (m, z above the table), yaw (rad), finger gap (m). Reward is 0 for play data.
* ``env.render() -> [V, H, W, 3]`` uint8 of the current state without stepping.
* ``env.ground_truth() -> GroundTruth`` (never in the observation): ``object_positions``
  ``[N, 3]`` (reference points = block body origins), ``object_quaternions`` ``[N, 4]``,
  ``object_yaws`` ``[N]``, ``is_distractor`` ``[N]``, ``object_pixels`` ``[N, V, 2]``
  (row, col) floats, ``object_visible`` ``[N, V]`` (in frame, not occluded),
  ``gripper`` ``[5]``, ``camera_matrices`` ``[V, 3, 4]``, ``cloth_points/pixels/visible``.
  ``N = num_objects + num_distractors``, task objects first. ``.as_dict()`` for storage.
* ``env.get_sim_state() -> SimState`` / ``env.set_sim_state(state)``: exact clone/restore of
  the simulator (for the simulator-as-model oracle); restoring and replaying the same actions
  reproduces the same images and ground truth.
* ``env.physics`` / ``env.task``: the dm_control objects (``task.check_action(a)`` validates).

Pixel convention everywhere: ``(row, col)``, origin top-left, pixel centres at integers
(:mod:`vf_lightning.envs.cameras`, which also has ``camera_matrix``, ``project``,
``deproject_to_plane`` and ``triangulate``).

Rendering is lean (``shadowsize="0"``, ``offsamples="0"``, one ``mujoco.Renderer`` for all
cameras, created lazily so an env built before a fork renders in the child). ``MUJOCO_GL``
defaults to ``egl`` in ``vf_lightning/__init__.py``: import ``vf_lightning`` before
``mujoco``/``dm_control``. Importing :mod:`vf_lightning.envs.tabletop` (or using any of its
names from this package, which imports it lazily) first loads triton's native library when
triton is installed (``cameras.prepare_gl``): with Mesa's software EGL, loading triton
(``import lightning`` does) *after* dm_control/a GL context segfaults the process.

Direct scene access (for data generators that write poses, e.g. the classifier data)
---------------------------------------------------------------------------------------
``env.task.set_object_pose(physics, i, position[3 or 2], yaw=None)``,
``env.task.cloth_vertices(physics) -> [n*n, 3]`` (vertex ``i*n + j`` = grid cell (i, j), i along
x), ``env.task.set_cloth_vertices(physics, positions)``,
``env.physics.set_gripper(xyz, yaw, closed)``, ``env.physics.targets`` (``[4]`` x, y, z, yaw
position targets), ``env.task.scene`` (the episode's ``SceneParams``: ``blocks`` with sizes,
``radius`` and ``rgba``; ``distractors``). Call ``env.physics.forward()`` before rendering.
``GroundTruth.point_pixels`` / ``point_positions`` / ``point_visible`` concatenate object
reference points and cloth points (``CLOTH_POINT_NAMES``: 4 corners, 4 edge midpoints, centre).

Tasks and baselines
-------------------
:mod:`vf_lightning.envs.tasks`:

* ``FAMILIES = ("push", "multiobj", "relative", "lift", "cloth_fold")``, ``DIRECTIONS``.
* ``make_task(family, env, seed, threshold=None, ...) -> TaskSpec``: resets ``env`` to the
  scene of ``seed``, leaves it at the initial state. ``TaskSpec`` fields: ``timestep``
  (initial TimeStep), ``initial_state`` (SimState), ``designated_objects`` ``[P]`` (indices
  into ``GroundTruth.point_pixels``; object indices for rigid families),
  ``designated_pixels`` / ``goal_pixels`` ``[V, P, 2]``, ``goal_positions`` ``[P, 3]``,
  ``moving`` ``[P]``, ``goal_images`` ``[V, H, W, 3]`` uint8 (objects at goal poses; same
  layout as observations, convert like them), ``threshold`` (m), ``threshold_pixels``
  (64-px width), ``direction`` (relative), ``info``.
* ``spec.evaluate(env) -> dict``: ``success``, ``distance`` (m, mean over points),
  ``pixel_distance`` (first camera, 64-px width; compare with the paper's 15 px),
  ``success_pixels``, ``distances``, ``pixel_distances``.
* ``scripted_baseline(env, spec, max_steps=None, orientation="ground_truth")``: the paper's
  calibrated-camera open-loop pick-carry-place baseline (:mod:`vf_lightning.envs.scripted`:
  ``CalibratedCameraBaseline``, ``waypoint_actions``, ``Waypoint``, ``grasp_yaw``).
"""

from vf_lightning.envs.config import ACTION_SPACES, CAMERA_NAMES, TabletopConfig

__all__ = [
    "ACTION_SPACES",
    "CLOTH_POINT_NAMES",
    "CAMERA_NAMES",
    "STATE_NAMES",
    "GroundTruth",
    "SimState",
    "TabletopConfig",
    "TabletopEnv",
    "TabletopPhysics",
    "TabletopTask",
    "build_xml",
    "make_env",
]

#: the names served by :mod:`vf_lightning.envs.tabletop`, imported on first use (module
#: ``__getattr__``), so that importing the package or its config (the data module and the
#: training CLI do, through ``data.collect``) loads neither mujoco nor dm_control. Training
#: on stored data then runs where the simulator is not installed (e.g. a bare GPU machine).
_LAZY = frozenset(__all__) - {"ACTION_SPACES", "CAMERA_NAMES", "TabletopConfig"}


def __getattr__(name: str):
    if name in _LAZY:
        from vf_lightning.envs import tabletop  # runs cameras.prepare_gl() before dm_control

        return getattr(tabletop, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
