"""Tests of the dm_control tabletop (issue 3): determinism, specs, camera model, bad input."""

from __future__ import annotations

import os

import numpy as np
import pytest
from gl_helpers import needs_gl

import vf_lightning  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from vf_lightning.envs import TabletopConfig, make_env
from vf_lightning.envs import cameras as cams

render = pytest.mark.render


@pytest.fixture(scope="module")
def env2():
    env = make_env(num_objects=2, action_space="xyz_yaw_grasp", seed=3)
    yield env
    env.close()


def test_config_rejects_too_many_objects_for_spacing():
    cfg = TabletopConfig(num_objects=4, num_distractors=4, min_spacing=0.3)
    with pytest.raises(ValueError) as err:
        cfg.validate()
    msg = str(err.value)
    assert "num_objects=4" in msg and "num_distractors=4" in msg and "min_spacing=0.3" in msg


def test_config_rejects_unknown_names():
    with pytest.raises(ValueError, match="action_space='xyzw'"):
        TabletopConfig(action_space="xyzw").validate()
    with pytest.raises(ValueError, match="bogus"):
        TabletopConfig(cameras=("front", "bogus")).validate()


@render
@needs_gl
def test_specs_and_shapes(env2):
    ts = env2.reset()
    obs_spec = env2.observation_spec()
    assert obs_spec["images"].shape == (2, 48, 64, 3)
    assert ts.observation["images"].shape == (2, 48, 64, 3)
    assert ts.observation["images"].dtype == np.uint8
    assert ts.observation["state"].shape == (5,)
    spec = env2.action_spec()
    assert spec.shape == (5,)
    ts = env2.step(np.zeros(5))
    assert ts.observation["images"].shape == obs_spec["images"].shape
    gt = env2.ground_truth()
    assert gt.object_positions.shape == (2, 3)
    assert gt.object_pixels.shape == (2, 2, 2)
    assert gt.object_visible.shape == (2, 2)
    assert gt.camera_matrices.shape == (2, 3, 4)
    np.testing.assert_array_equal(env2.camera_matrices(), gt.camera_matrices)  # the calibration, without ground truth


@render
@needs_gl
def test_determinism_under_seed():
    runs = []
    for _ in range(2):
        env = make_env(num_objects=2, num_distractors=1, action_space="xyz_yaw_grasp", seed=11)
        ts = env.reset()
        rng = np.random.RandomState(0)
        frames = [ts.observation["images"]]
        for _ in range(5):
            a = rng.uniform(-1, 1, 5) * env.action_spec().maximum
            frames.append(env.step(a).observation["images"])
        runs.append((np.stack(frames), env.ground_truth()))
        env.close()
    (f0, g0), (f1, g1) = runs
    np.testing.assert_array_equal(f0, f1)
    np.testing.assert_array_equal(g0.object_positions, g1.object_positions)
    np.testing.assert_array_equal(g0.object_pixels, g1.object_pixels)


@render
@needs_gl
def test_reset_seed_reproduces_scene(env2):
    a = env2.reset(seed=5)
    ga = env2.ground_truth()
    env2.reset(seed=6)
    b = env2.reset(seed=5)
    gb = env2.ground_truth()
    np.testing.assert_array_equal(a.observation["images"], b.observation["images"])
    np.testing.assert_array_equal(ga.object_positions, gb.object_positions)


def test_bad_actions_raise_naming_the_value():
    env = make_env(num_objects=1, action_space="xyz", seed=0)
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        env.task.check_action(np.zeros(2))
    with pytest.raises(ValueError, match="dz=nan"):
        env.task.check_action(np.array([0.0, 0.0, np.nan]))
    strict = make_env(num_objects=1, action_space="xy", clip_actions=False, seed=0)
    with pytest.raises(ValueError, match="dx=0.5"):
        strict.task.check_action(np.array([0.5, 0.0]))


def test_projection_matches_camera_model_under_known_motion():
    """Moving an object by a known amount moves its GT pixel where the pinhole model says."""
    env = make_env(num_objects=1, cameras=("front", "side", "top"), seed=2)
    env.physics.reset()
    env.task.initialize_episode(env.physics)
    before = env.ground_truth()
    adr = env.task._indices(env.physics)["object_qadr"][0]
    shift = np.array([0.05, -0.03, 0.0])
    env.physics.data.qpos[adr : adr + 3] += shift
    env.physics.forward()
    after = env.ground_truth()
    np.testing.assert_allclose(after.object_positions[0], before.object_positions[0] + shift)
    cfg = env.config
    fovy = env.physics.model.cam_fovy
    for v, name in enumerate(cfg.cameras):
        cam = env.physics.model.camera(name).id
        # Independent pinhole computation from the camera pose (module docstring formula).
        pos = env.physics.data.cam_xpos[cam]
        rot = env.physics.data.cam_xmat[cam].reshape(3, 3)
        p_cam = rot.T @ (after.object_positions[0] - pos)
        f = 0.5 * cfg.image_height / np.tan(np.deg2rad(fovy[cam]) / 2)
        col = cfg.image_width / 2 + f * p_cam[0] / -p_cam[2] - 0.5
        row = cfg.image_height / 2 - f * p_cam[1] / -p_cam[2] - 0.5
        assert abs(after.object_pixels[0, v, 0] - row) < 1.0
        assert abs(after.object_pixels[0, v, 1] - col) < 1.0
        assert np.linalg.norm(after.object_pixels[0, v] - before.object_pixels[0, v]) > 1.0


def test_deproject_and_triangulate_invert_projection():
    env = make_env(num_objects=1, seed=0)
    env.physics.forward()
    gt = env.ground_truth()
    point = np.array([0.07, -0.04, 0.02])
    pix = np.stack([cams.project(point, m)[0] for m in gt.camera_matrices])
    np.testing.assert_allclose(
        cams.deproject_to_plane(pix[0], gt.camera_matrices[0], 0.02), point, atol=1e-9
    )
    np.testing.assert_allclose(cams.triangulate(pix, gt.camera_matrices), point, atol=1e-9)


@render
@needs_gl
def test_rendered_object_moves_as_the_camera_model_predicts():
    """The rendered silhouette of a block shifts by the GT pixel shift (within 1 px)."""
    import mujoco

    env = make_env(num_objects=1, cameras=("front", "side", "top"), seed=4)
    env.reset()
    m, d = env.physics.model.ptr, env.physics.data.ptr
    geoms = set(env.task._indices(env.physics)["object_geoms"][0])
    renderer = mujoco.Renderer(m, env.config.image_height, env.config.image_width)
    renderer.enable_segmentation_rendering()

    def centroids() -> np.ndarray:
        out = []
        for name in env.config.cameras:
            renderer.update_scene(d, camera=name)
            seg = renderer.render()[..., 0]
            rows, cols = np.nonzero(np.isin(seg, list(geoms)))
            assert len(rows) > 3, f"block not visible in {name}"
            out.append([rows.mean(), cols.mean()])
        return np.array(out)

    before_gt, before_px = env.ground_truth().object_pixels[0], centroids()
    env.task.set_object_pose(
        env.physics, 0, env.ground_truth().object_positions[0] + [0.06, 0.04, 0]
    )
    env.physics.forward()
    after_gt, after_px = env.ground_truth().object_pixels[0], centroids()
    renderer.close()
    gt_shift = after_gt - before_gt
    assert np.all(np.linalg.norm(gt_shift, axis=-1) > 2.0)
    np.testing.assert_allclose(after_px - before_px, gt_shift, atol=1.0)


@render
@needs_gl
def test_sim_state_restore_replays_exactly():
    env = make_env(num_objects=2, action_space="xyz_yaw_grasp", seed=9)
    env.reset()
    rng = np.random.RandomState(1)
    actions = [rng.uniform(-1, 1, 5) * env.action_spec().maximum for _ in range(4)]
    saved = env.get_sim_state()
    first = [env.step(a).observation["images"] for a in actions]
    gt_first = env.ground_truth()
    env.set_sim_state(saved)
    second = [env.step(a).observation["images"] for a in actions]
    np.testing.assert_array_equal(np.stack(first), np.stack(second))
    np.testing.assert_array_equal(gt_first.object_positions, env.ground_truth().object_positions)
    # render() does not step
    before = env.physics.data.time
    env.render()
    assert env.physics.data.time == before


@render
@needs_gl
def test_scripted_baseline_lifts_a_block():
    from vf_lightning.envs.scripted import CalibratedCameraBaseline

    env = make_env(num_objects=1, action_space="xyz_yaw_grasp", seed=0)
    baseline = CalibratedCameraBaseline(env.config)
    lifted = 0
    for seed in range(3):
        env.reset(seed=seed)
        gt = env.ground_truth()
        z0 = gt.object_positions[0, 2]
        pix = gt.object_pixels[0][:1]
        actions = baseline.plan(
            env.physics.targets,
            pix,
            pix,
            gt.camera_matrices[:1],
            gt.object_yaws[0],
            goal_height=0.12,
        )
        closed = np.flatnonzero(actions[:, -1] > 0)
        for a in actions[: closed[-1] + 1]:  # up to the last closed step: the block is held
            env.step(a)
        lifted += env.ground_truth().object_positions[0, 2] > z0 + 0.05
    assert lifted == 3


@pytest.mark.parametrize("family", ["push", "multiobj", "relative", "lift"])
@render
@needs_gl
def test_task_specs_shapes_and_goal_image(family):
    from vf_lightning.envs import tasks

    env = make_env(num_objects=2, action_space="xyz_yaw_grasp", seed=0)
    spec = tasks.make_task(family, env, seed=3)
    V, P = 2, len(spec.designated_objects)
    assert spec.designated_pixels.shape == (V, P, 2)
    assert spec.goal_pixels.shape == (V, P, 2)
    assert spec.goal_images.shape == (V, 48, 64, 3) and spec.goal_images.dtype == np.uint8
    # the goal image differs from the start image around the moved object's goal pixel
    diff = np.abs(spec.goal_images.astype(int) - spec.start_images.astype(int)).sum(-1)
    r, c = np.round(spec.goal_pixels[0, 0]).astype(int)
    assert diff[0, max(r - 3, 0) : r + 4, max(c - 3, 0) : c + 4].max() > 30
    # stationary points have identical designated and goal pixels
    for p in np.flatnonzero(~spec.moving):
        np.testing.assert_allclose(spec.designated_pixels[:, p], spec.goal_pixels[:, p], atol=1e-6)
    # the env is left at the initial state: the start scores the initial distance
    result = spec.evaluate(env)
    if family != "relative":  # a pair may start in the asked direction by chance
        assert not result["success"]
    np.testing.assert_array_equal(env.render(), spec.start_images)
    if family in ("push", "lift"):
        goal_d = np.linalg.norm(
            spec.goal_positions[0, :2] - env.ground_truth().object_positions[0, :2]
        )
        assert 0.2 * env.config.arena - 1e-6 <= goal_d <= 0.25 * env.config.arena + 1e-6


@render
@needs_gl
def test_relative_task_gives_five_examples_of_its_arrangement_and_restores_the_scene():
    from vf_lightning.envs import tasks

    env = make_env(num_objects=2, cameras=("front",), seed=0)
    spec = tasks.make_task("relative", env, seed=3005)
    assert spec.goal_examples.shape == (5, 1, 48, 64, 3) and spec.goal_examples.dtype == np.uint8
    # every example shows A in the task's direction of B, 0.1-0.18 m apart, at its own place
    xy = spec.info["goal_example_object_xy"]
    for a, b in xy:
        assert tasks.direction_sector(a - b) == spec.direction
        assert 0.1 - 1e-6 <= np.linalg.norm(a - b) <= 0.18 + 1e-6
    assert len({tuple(np.round(p[1], 3)) for p in xy}) == 5
    assert all(np.abs(e.astype(int) - spec.goal_images.astype(int)).sum() > 0 for e in spec.goal_examples)
    # rendering them left the task's start scene exactly as it was
    np.testing.assert_array_equal(env.render(), spec.start_images)
    again = tasks.make_task("relative", env, seed=3005)
    np.testing.assert_array_equal(again.goal_examples, spec.goal_examples)  # deterministic per seed
    assert tasks.make_task("relative", env, seed=3005, num_goal_examples=0).goal_examples is None
    assert tasks.make_task("push", env, seed=3005).goal_examples is None
    with pytest.raises(ValueError, match="num_goal_examples must be >= 0"):
        tasks.make_task("relative", env, seed=3005, num_goal_examples=-1)
    with pytest.raises(ValueError, match=r"example_distance_range must satisfy 0.05 <= min <= max <= 0.2 m.*0.3"):
        tasks.make_task("relative", env, seed=3005, example_distance_range=(0.1, 0.3))


@render
@needs_gl
def test_relative_success_band_is_an_option_and_decides_success():
    import dataclasses

    from vf_lightning.envs import tasks

    env = make_env(num_objects=2, cameras=("front",), seed=0)
    spec = tasks.make_task("relative", env, seed=3005, num_goal_examples=0)
    assert spec.info["success_range"] == (0.05, 0.2)  # the default band
    narrow = tasks.make_task("relative", env, seed=3005, num_goal_examples=0, relative_success_range=(0.1, 0.19))
    assert narrow.info["success_range"] == (0.1, 0.19)
    # the band decides: the same state, with the pair's sector as the task's direction
    out = spec.evaluate(env)
    d, reached = out["pair_distance"], out["direction_reached"]
    inside = dataclasses.replace(spec, direction=reached, info={**spec.info, "success_range": (d - 0.01, d + 0.01)})
    outside = dataclasses.replace(spec, direction=reached, info={**spec.info, "success_range": (d + 0.01, d + 0.02)})
    assert inside.evaluate(env)["success"] and not outside.evaluate(env)["success"]
    with pytest.raises(ValueError, match=r"relative goal distances 0.12-0.18 m must lie in relative_success_range \(0.13, 0.2\)"):
        tasks.make_task("relative", env, seed=3005, relative_success_range=(0.13, 0.2))
    with pytest.raises(ValueError, match=r"relative_success_range must be \(min, max\) metres with 0 <= min < max, got \(0.2, 0.1\)"):
        tasks.make_task("relative", env, seed=3005, relative_success_range=(0.2, 0.1))
    with pytest.raises(ValueError, match=r"example_distance_range must satisfy 0.1 <= min <= max <= 0.19 m"):
        tasks.make_task("relative", env, seed=3005, relative_success_range=(0.1, 0.19), example_distance_range=(0.05, 0.15))


@render
@needs_gl
def test_place_arrangement_poses_the_pair_in_the_direction_and_rejects_a_bad_one():
    from vf_lightning.envs.arrangements import DIRECTIONS, place_arrangement
    from vf_lightning.envs.tasks import direction_sector

    env = make_env(num_objects=2, cameras=("front",), seed=1)
    env.reset(seed=1)
    rng = np.random.RandomState(0)
    for d in range(len(DIRECTIONS)):
        rec = place_arrangement(env, d, rng, distance_range=(0.12, 0.16), angle_jitter_deg=10.0)
        gt = env.ground_truth()
        np.testing.assert_allclose(gt.object_positions[:2, :2], rec["object_xy"], atol=1e-5)
        assert direction_sector(rec["object_xy"][0] - rec["object_xy"][1]) == d
        assert gt.object_visible[:2, 0].all() and rec["num_distractors"] == 0
    with pytest.raises(ValueError, match="direction must be an index in 0..7, got 8"):
        place_arrangement(env, 8, rng)


@render
@needs_gl
def test_scripted_plan_reaches_and_pushes_the_block_without_stepping():
    from vf_lightning.envs import tasks

    env = make_env(num_objects=1, action_space="xy", seed=0)
    spec = tasks.make_task("push", env, seed=1000)
    before = env.physics.data.time
    plan = tasks.scripted_plan(env, spec, max_steps=45)
    assert plan.shape == (45, 2)
    assert env.physics.data.time == before  # planning does not execute anything
    np.testing.assert_array_equal(plan[-1], 0.0)  # padded with hold actions
    start = env.ground_truth().object_positions[0, :2].copy()
    steps = tasks.scripted_baseline(env, spec, max_steps=45)
    assert len(steps) == 45
    # it reaches and pushes the block (here 11 cm; where it ends is the baseline's own error)
    assert np.linalg.norm(env.ground_truth().object_positions[0, :2] - start) > 0.05


def test_task_family_requirements_are_named():
    from vf_lightning.envs import tasks

    env = make_env(num_objects=1, seed=0)
    with pytest.raises(ValueError, match="num_objects=1"):
        tasks.make_task("multiobj", env, seed=0)
    with pytest.raises(ValueError, match="action_space='xy'"):
        tasks.make_task("lift", env, seed=0)
    with pytest.raises(ValueError, match="cloth=False"):
        tasks.make_task("cloth_fold", env, seed=0)
    with pytest.raises(ValueError, match="'pull'"):
        tasks.make_task("pull", env, seed=0)


@render
@needs_gl
def test_cloth_is_graspable_and_fold_task_builds():
    from vf_lightning.envs import tasks
    from vf_lightning.envs.scripted import Waypoint, waypoint_actions

    env = make_env(num_objects=0, cloth=True, action_space="xyz_yaw_grasp", seed=0)
    spec = tasks.make_task("cloth_fold", env, seed=0)
    assert spec.designated_pixels.shape == (2, 1, 2)
    assert np.abs(spec.goal_images.astype(int) - spec.start_images.astype(int)).mean() > 1.0
    gt = env.ground_truth()
    assert gt.cloth_points.shape == (9, 3) and gt.cloth_visible.all()
    edge = gt.cloth_points[4]  # midpoint of edge i0 (constant x); fingers close across it
    grasp = [
        Waypoint((edge[0], edge[1], 0.08), np.pi / 2, -1.0),
        Waypoint((edge[0], edge[1], 0.002), np.pi / 2, -1.0, hold=1),
        Waypoint((edge[0], edge[1], 0.002), np.pi / 2, 1.0, hold=4),
        Waypoint((edge[0], edge[1], 0.08), np.pi / 2, 1.0),
    ]
    for a in waypoint_actions(env.config, env.physics.targets, grasp):
        env.step(a)
    assert env.ground_truth().cloth_points[4, 2] > 0.05


def test_heldout_split_is_disjoint_from_train():
    from vf_lightning.envs.objects import in_heldout_colour_region, sample_lblock

    rng = np.random.RandomState(0)
    train = [sample_lblock(rng, "train") for _ in range(300)]
    held = [sample_lblock(rng, "heldout") for _ in range(300)]
    assert max(b.long_length for b in train) < min(b.long_length for b in held)
    assert max(b.width for b in train) < min(b.width for b in held)
    assert not any(in_heldout_colour_region(b.rgba[:3]) for b in train)
    assert all(in_heldout_colour_region(b.rgba[:3]) for b in held)


@render
@needs_gl
def test_env_step_rejects_bad_actions(env2):
    env2.reset()
    with pytest.raises(ValueError, match="dyaw=nan"):
        env2.step(np.array([0.0, 0.0, 0.0, np.nan, 0.0]))
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        env2.step(np.zeros(3))


def test_object_scale_scales_the_same_draws_and_rejects_bad_values():
    from vf_lightning.envs.objects import sample_lblock

    a = sample_lblock(np.random.RandomState(5), "train", 1.0)
    b = sample_lblock(np.random.RandomState(5), "train", 1.5)
    assert b.long_length == pytest.approx(1.5 * a.long_length)
    assert b.short_length == pytest.approx(1.5 * a.short_length)
    assert b.width == pytest.approx(1.5 * a.width)
    assert b.height == pytest.approx(a.height)
    np.testing.assert_array_equal(a.rgba, b.rgba)
    for bad in (0.0, float("nan"), 5.0):
        with pytest.raises(ValueError, match=f"object_scale={bad}"):
            TabletopConfig(object_scale=bad).validate()


def _block_pixels(scale: float, two_tone: bool) -> tuple[int, np.ndarray, np.ndarray]:
    """Pixels that differ from the bare table in the top view, and the two arms' colours."""
    env = make_env(
        num_objects=1, cameras=("top",), object_scale=scale, object_two_tone=two_tone, seed=11
    )
    images = env.reset().observation["images"][0].astype(int)
    # the table colour is the most common pixel
    table = np.array([np.bincount(images[..., c].ravel()).argmax() for c in range(3)])
    geoms = [env.physics.model.geom(f"object0_{arm}").id for arm in ("long", "short")]
    rgba = env.physics.model.geom_rgba[geoms]
    env.close()
    moving = np.any(np.abs(images - table) > 12, axis=-1)
    # drop the gripper's pixels: they are grey and the blocks never are (colour U(0.3, 1)^3)
    grey = np.ptp(images, axis=-1) < 10
    return int(np.sum(moving & ~grey)), rgba[0], rgba[1]


@render
@needs_gl
def test_object_scale_enlarges_rendered_blocks_and_two_tone_shades_the_short_arm():
    small, long_rgba, short_rgba = _block_pixels(1.0, two_tone=False)
    large, _, _ = _block_pixels(1.5, two_tone=False)
    _, long2, short2 = _block_pixels(1.5, two_tone=True)
    np.testing.assert_allclose(short_rgba, long_rgba)  # flat colour
    np.testing.assert_allclose(short2[:3], 0.6 * long2[:3])  # darker short arm
    np.testing.assert_allclose(long2, long_rgba)  # same draw, same colour
    # the top faces grow by scale^2 = 2.25, the visible side faces (same height) by 1.5
    assert 1.4 < large / small < 2.5, (small, large)


def test_env_default_yaml_lists_every_field_at_its_default():
    import dataclasses
    import math
    from pathlib import Path

    import yaml

    path = Path(__file__).resolve().parents[1] / "configs" / "env" / "default.yaml"
    listed = yaml.safe_load(path.read_text())
    fields = {f.name: f for f in dataclasses.fields(TabletopConfig)}
    assert set(listed) == set(fields)
    default = TabletopConfig()
    for name, value in listed.items():
        expected = getattr(default, name)
        if isinstance(expected, tuple):
            value = tuple(value)
        if isinstance(expected, float) and math.isinf(expected):
            assert math.isinf(float(value)), name
        elif isinstance(expected, float) or isinstance(value, float):
            assert float(value) == pytest.approx(expected, rel=1e-9), name
        else:
            assert value == expected, name


def test_training_imports_no_simulator_and_env_names_load_it_after_triton():
    """Importing the training path (CLI, data module, models) loads neither mujoco nor
    dm_control, so `fit` on stored data runs where they are not installed; the env names
    still import lazily from the package, with triton's library loaded before dm_control."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "import vf_lightning.cli, vf_lightning.data.datamodule, vf_lightning.models.video_prediction\n"
        "import vf_lightning.models.registration_module, vf_lightning.logging.video\n"
        "import vf_lightning.envs\n"
        "from vf_lightning.envs import TabletopConfig\n"
        "print('before', sorted(m for m in ('dm_control', 'mujoco') if m in sys.modules))\n"
        "from vf_lightning.envs import make_env\n"
        "import importlib.util\n"
        "triton = importlib.util.find_spec('triton') is not None\n"
        "print('after', 'dm_control' in sys.modules, (not triton) or 'triton._C.libtriton' in sys.modules)\n"
        "try:\n"
        "    vf_lightning.envs.no_such_name\n"
        "except AttributeError as e:\n"
        "    print('error', e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, env={**os.environ, "MUJOCO_GL": "egl"})
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert "before []" in lines
    assert "after True True" in lines
    assert "error module 'vf_lightning.envs' has no attribute 'no_such_name'" in lines


def test_lblock_outline_distance_measures_from_the_footprint():
    from vf_lightning.envs.objects import LBlock, lblock_outline_distance

    block = LBlock(long_length=0.12, short_length=0.06, width=0.04, height=0.03, rgba=np.ones(4))
    centre = np.array([0.1, -0.05])
    assert lblock_outline_distance(block, centre, 0.3, centre) == 0.0  # the reference point is inside
    # body frame: the long arm spans x in [w/2 - l/2, w/2 + l/2] = [-0.04, 0.08], |y| <= 0.02
    behind = np.array([-0.04 - 0.05, 0.0])
    yaw = np.pi / 2  # body x -> world y
    world = centre + np.array([-behind[1], behind[0]])
    assert lblock_outline_distance(block, centre, yaw, world) == pytest.approx(0.05, abs=1e-12)
    # beside the short arm's tip (x = l/2 +- w/2, y up to w/2 + s = 0.08), 0.03 past it in +y
    tip = centre + np.array([0.06, 0.08 + 0.03])
    assert lblock_outline_distance(block, centre, 0.0, tip) == pytest.approx(0.03, abs=1e-12)


@render
@needs_gl
def test_uniform_start_episodes_are_unchanged_by_the_near_object_option():
    # Golden values from the code before near_object_start existed (seed 7): data collected
    # then and the benchmark's task suite must not change.
    env = make_env(num_objects=2, action_space="xy", seed=7, near_object_start=0.0)
    env.reset()
    gt = env.ground_truth()
    env.close()
    np.testing.assert_allclose(gt.gripper[:2], [-0.09321593630448283, 0.18022115219663], atol=1e-9)
    np.testing.assert_allclose(
        gt.object_positions[:, :2],
        [[-0.11464580820265992, -0.0191505671391162], [0.1724827281859625, -0.1900397858756217]],
        atol=1e-9,
    )


@render
@needs_gl
def test_near_object_start_puts_the_gripper_in_the_gap_band():
    from vf_lightning.envs.objects import lblock_outline_distance

    gap = (0.03, 0.06)
    env = make_env(num_objects=2, action_space="xy", seed=11, near_object_start=1.0, near_object_gap=gap)
    far = make_env(num_objects=2, action_space="xy", seed=11)
    nearest, nearest_far = [], []
    for e, out in ((env, nearest), (far, nearest_far)):
        for seed in range(8):
            e.reset(seed=seed)
            gt = e.ground_truth()
            # the reset's settle can nudge a block that the fingers graze: allow 2 mm
            out.append(
                min(
                    lblock_outline_distance(b, gt.object_positions[k, :2], float(gt.object_yaws[k]), gt.gripper[:2])
                    for k, b in enumerate(e.task.scene.blocks)
                )
            )
        e.close()
    assert all(gap[0] - 0.002 <= d <= gap[1] + 0.002 for d in nearest), nearest
    # from a uniform start the gripper is >= min_spacing (0.12 m) from each reference point
    assert np.median(nearest_far) > gap[1], nearest_far


@pytest.mark.parametrize(
    "field, value, expected",
    [
        ("object_density", 0.0, "object_density=0.0 must be a positive finite number"),
        ("object_density", -400.0, "object_density=-400.0 must be a positive finite number"),
        ("cloth_spacing", 0.0, "cloth_spacing=0.0 must be a positive finite number"),
        ("yaw_range", 0.0, "yaw_range=0.0 must be a positive finite number"),
        ("yaw_range", float("nan"), "yaw_range=nan must be a positive finite number"),
        ("object_margin", -0.01, "object_margin=-0.01 must be >= 0"),
        ("arena_width", 0.0, "arena_width=0.0 must be a positive finite number"),
        ("time_limit", 0.0, r"time_limit=0.0 must be > 0 seconds \(inf: no limit\)"),
        ("time_limit", -1.0, r"time_limit=-1.0 must be > 0 seconds"),
    ],
)
def test_config_rejects_non_positive_physical_values(field, value, expected):
    with pytest.raises(ValueError, match=expected):
        TabletopConfig(**{field: value}).validate()


def test_config_accepts_the_limits_of_those_values():
    TabletopConfig(object_margin=0.0, arena_width=0.3, time_limit=float("inf")).validate()
    TabletopConfig(time_limit=1.45).validate()


@render
@needs_gl
def test_sim_state_restores_the_episode_step_count():
    """With a finite time_limit, a restored snapshot has its own remaining episode time."""
    env = make_env(num_objects=1, cameras=("front",), image_height=16, image_width=16, time_limit=0.15, seed=0)
    env.reset()  # 0.15 s = 3 control steps of 0.05 s
    zero = np.zeros(2)
    assert env.step(zero).mid()
    saved = env.get_sim_state()  # after one step
    assert saved.step_count == 1 and saved.copy().step_count == 1
    assert env.step(zero).mid() and env.step(zero).last()
    env.set_sim_state(saved)
    assert env.step(zero).mid()  # step 2 of 3, not a fourth step past the limit
    assert env.step(zero).last()
    env.close()


def test_lblock_footprint_gap_matches_a_dense_outline_sampling():
    from vf_lightning.envs.objects import (
        LBlock,
        _box_corners,
        lblock_boxes,
        lblock_footprint_gap,
        lblock_outline_distance,
    )

    def outline_distances(block, centre, yaw, points):  # lblock_outline_distance for [n, 2] points
        c, s = np.cos(yaw), np.sin(yaw)
        d = points - centre
        local = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=1)
        size_a, pos_a, size_b, pos_b = lblock_boxes(block)
        return np.min(
            [np.linalg.norm(np.maximum(np.abs(local - pos[:2]) - size[:2], 0.0), axis=1) for size, pos in ((size_a, pos_a), (size_b, pos_b))],
            axis=0,
        )


    a = LBlock(long_length=0.12, short_length=0.06, width=0.04, height=0.03, rgba=np.ones(4))
    b = LBlock(long_length=0.09, short_length=0.05, width=0.03, height=0.03, rgba=np.ones(4))
    # side by side along y, yaw 0: the long arms' edges are 0.1 - 0.02 - 0.015 = 0.065 apart,
    # but a's short arm reaches up to y = 0.02 + 0.06 = 0.08 at x in [0.04, 0.08]: b's long arm
    # spans x in [-0.03, 0.06], so the gap is 0.1 - 0.015 - 0.08 = 0.005
    assert lblock_footprint_gap(a, np.zeros(2), 0.0, b, np.array([0.0, 0.1]), 0.0) == pytest.approx(0.005, abs=1e-12)
    # two long arms crossing at right angles, no corner inside the other: they intersect
    assert lblock_footprint_gap(a, np.zeros(2), 0.0, b, np.array([0.02, -0.02]), np.pi / 2) == 0.0
    rng = np.random.RandomState(0)
    t = np.linspace(0.0, 1.0, 400, endpoint=False)[:, None]
    overlaps = 0
    for _ in range(60):
        cb, ya, yb = rng.uniform(-0.2, 0.2, 2), rng.uniform(-np.pi, np.pi), rng.uniform(-np.pi, np.pi)
        gap = lblock_footprint_gap(a, np.zeros(2), ya, b, cb, yb)
        outline = np.concatenate(
            [p[k] + t * (p[(k + 1) % 4] - p[k]) for p in _box_corners(a, np.zeros(2), ya) for k in range(4)]
        )
        # (b is never inside a's outline here: b's long arm is longer than a's width)
        sampled = outline_distances(b, cb, yb, outline).min()
        assert gap == pytest.approx(sampled, abs=2e-4), (cb, ya, yb)
        overlaps += gap == 0.0
    assert 5 < overlaps < 55  # both cases were tested
    probe = np.array([[0.3, 0.0]])
    assert outline_distances(a, np.zeros(2), 0.7, probe)[0] == pytest.approx(lblock_outline_distance(a, np.zeros(2), 0.7, probe[0]))


@render
@needs_gl
def test_arrangements_and_relative_goals_keep_the_blocks_apart():
    """At the default object_scale 1.5 a pair 0.12 m apart often intersects: over 50 seeds,
    neither place_arrangement (data/relative's range and the examples') nor a relative task's
    goal pose puts A inside B."""
    from vf_lightning.envs import tasks
    from vf_lightning.envs.arrangements import DEFAULT_MIN_GAP, place_arrangement
    from vf_lightning.envs.objects import lblock_footprint_gap

    env = make_env(num_objects=2, cameras=("front",), image_height=16, image_width=16, seed=0)
    blocks = lambda: env.task.scene.blocks  # noqa: E731
    for seed in range(50):
        spec = tasks.make_task("relative", env, seed=seed, num_goal_examples=1)
        gt = env.ground_truth()
        a, b = blocks()
        goal, anchor = spec.goal_positions[0, :2], gt.object_positions[1, :2]
        assert lblock_footprint_gap(a, goal, float(gt.object_yaws[0]), b, anchor, float(gt.object_yaws[1])) >= DEFAULT_MIN_GAP - 1e-12
        assert tasks.direction_sector(goal - anchor) == spec.direction
        assert 0.12 - 1e-9 <= spec.info["goal_distance"] <= 0.18 + 1e-9
        rng = np.random.RandomState(seed)
        for distance_range in ((0.12, 0.2), (0.1, 0.18)):
            rec = place_arrangement(env, seed % 8, rng, distance_range=distance_range)
            (xa, xb), (ya, yb) = rec["object_xy"], rec["object_yaw"]
            assert lblock_footprint_gap(a, xa, float(ya), b, xb, float(yb)) >= DEFAULT_MIN_GAP - 1e-6
    env.close()


def test_near_object_options_reject_bad_values():
    with pytest.raises(ValueError, match="near_object_start=1.5"):
        TabletopConfig(near_object_start=1.5).validate()
    with pytest.raises(ValueError, match=r"near_object_gap=\(0.05, 0.01\)"):
        TabletopConfig(near_object_gap=(0.05, 0.01)).validate()
    with pytest.raises(ValueError, match="num_objects=0"):
        TabletopConfig(num_objects=0, cloth=True, near_object_start=0.5).validate()


@render
@needs_gl
def test_push_start_geometry_names_the_goal_side():
    from vf_lightning.envs import tasks

    env = make_env(num_objects=1, action_space="xy", seed=0)
    spec = tasks.make_task("push", env, seed=4)
    k = spec.designated_objects[0]
    block = env.ground_truth().object_positions[k, :2]
    goal = spec.goal_positions[0, :2]
    unit = (goal - block) / np.linalg.norm(goal - block)
    for side, sign in (("goal side", 1.0), ("behind", -1.0)):
        where = block + sign * 0.25 * unit  # 25 cm out, farther than the block's bounding radius
        env.physics.set_gripper(np.array([where[0], where[1], env.config.push_height]), 0.0, True)
        env.physics.forward()
        geo = tasks.push_start_geometry(env, spec)
        assert geo["goal_side_cosine"] == pytest.approx(sign, abs=1e-6), side
        assert 0.25 - env.task.scene.blocks[k].radius - 1e-6 <= geo["gripper_gap"] < 0.25, side
        assert geo["goal_distance"] == pytest.approx(np.linalg.norm(goal - block))
    env.close()


# ------------------------------------------------------------------ cameras, lights, friction
def test_scene_settings_at_their_defaults_compile_the_scene_they_replace():
    """The camera, light and friction fields at their defaults, given as YAML would give them
    (lists, mappings), compile to the same MuJoCo model as before they existed, whose values
    are pinned here; so play data and tasks stay bit-identical."""
    import mujoco

    from vf_lightning.envs.tabletop import build_xml

    explicit = TabletopConfig(
        camera_placements={"front": {"position": [0.0, -0.5, 0.56], "target": [0, 0, 0], "fovy": 40}},
        table_friction=[0.6, 0.005, 0.0001],
        finger_friction=[1.0, 0.03, 0.0001],
    )
    assert explicit.table_friction == (0.6, 0.005, 0.0001)
    models = [mujoco.MjModel.from_xml_string(build_xml(c)) for c in (TabletopConfig(), explicit)]

    def saved(m):
        buf = np.zeros(mujoco.mj_sizeModel(m), dtype=np.uint8)
        mujoco.mj_saveModel(m, None, buf)
        return buf

    np.testing.assert_array_equal(saved(models[0]), saved(models[1]))
    m = models[0]
    np.testing.assert_allclose(m.geom_friction[m.geom("table").id], [0.6, 0.005, 0.0001])
    np.testing.assert_allclose(m.vis.headlight.ambient, [0.45] * 3, rtol=1e-6)
    np.testing.assert_allclose(m.vis.headlight.diffuse, [0.5] * 3, rtol=1e-6)
    np.testing.assert_allclose(m.light_diffuse[m.light("sun").id], [0.35] * 3, rtol=1e-6)
    np.testing.assert_allclose(m.cam_fovy, [40.0, 42.0, 40.0])
    np.testing.assert_allclose(m.cam_pos, [[0.0, -0.5, 0.56], [0.68, 0.0, 0.3], [0.0, 0.0, 0.85]])
    np.testing.assert_allclose(m.geom_friction[m.geom("object0_long").id], [0.6, 0.005, 0.0001])
    np.testing.assert_allclose(m.geom_friction[m.geom("finger_left").id], [1.0, 0.03, 0.0001])
    cloth = mujoco.MjModel.from_xml_string(build_xml(TabletopConfig(cloth=True)))
    np.testing.assert_allclose(cloth.flex_friction[0], [1.5, 0.02, 0.0001])


def test_scene_settings_reach_the_compiled_model():
    import mujoco

    from vf_lightning.envs.tabletop import build_xml

    cfg = TabletopConfig(
        cloth=True,
        table_friction=(0.3, 0.004, 0.0002),
        object_friction=(0.2, 0.003, 0.0001),
        finger_friction=(2.0, 0.05, 0.0003),
        cloth_friction=(0.9, 0.01, 0.0001),
        headlight_ambient=0.2,
        headlight_diffuse=0.7,
        light_diffuse=0.1,
        camera_placements={"side": {"position": [0.6, 0.1, 0.4], "target": [0.0, 0.0, 0.0], "fovy": 50.0}},
    )
    m = mujoco.MjModel.from_xml_string(build_xml(cfg))
    np.testing.assert_allclose(m.geom_friction[m.geom("table").id], cfg.table_friction)
    np.testing.assert_allclose(m.geom_friction[m.geom("object0_long").id], cfg.object_friction)
    fingers = [i for i in range(m.ngeom) if m.geom_bodyid[i] != 0 and "finger" in (m.body(m.geom_bodyid[i]).name)]
    assert fingers
    for g in fingers:
        np.testing.assert_allclose(m.geom_friction[g], cfg.finger_friction)
    np.testing.assert_allclose(m.flex_friction[0], cfg.cloth_friction)
    np.testing.assert_allclose(m.vis.headlight.ambient, [0.2] * 3, rtol=1e-6)
    np.testing.assert_allclose(m.vis.headlight.diffuse, [0.7] * 3, rtol=1e-6)
    np.testing.assert_allclose(m.light_diffuse[m.light("sun").id], [0.1] * 3, rtol=1e-6)
    side = m.camera("side").id
    assert m.cam_fovy[side] == pytest.approx(50.0)
    np.testing.assert_allclose(m.cam_pos[side], [0.6, 0.1, 0.4])
    assert m.cam_fovy[m.camera("front").id] == pytest.approx(40.0)  # the others keep theirs


@render
@needs_gl
def test_a_moved_camera_renders_and_projects_the_block_where_it_now_is():
    """With ``camera_placements`` the front camera's matrix, the ground-truth pixels and the
    rendered silhouette all follow the new pose (the same scene, the same seed)."""
    import mujoco

    moved = {"front": {"position": [0.15, -0.4, 0.5], "target": [0.15, 0.05, 0.0], "fovy": 50.0}}
    pixels, silhouettes, positions = [], [], []
    for placements in ({}, moved):
        env = make_env(num_objects=1, cameras=("front",), camera_placements=placements, seed=4)
        env.reset()
        gt = env.ground_truth()
        m, d = env.physics.model.ptr, env.physics.data.ptr
        geoms = list(env.task._indices(env.physics)["object_geoms"][0])
        renderer = mujoco.Renderer(m, env.config.image_height, env.config.image_width)
        renderer.enable_segmentation_rendering()
        renderer.update_scene(d, camera="front")
        rows, cols = np.nonzero(np.isin(renderer.render()[..., 0], geoms))
        renderer.close()
        silhouettes.append(np.stack([rows, cols], axis=1))
        pixels.append(gt.object_pixels[0, 0])
        positions.append(gt.object_positions[0])
        np.testing.assert_allclose(
            cams.project(gt.object_positions[0], gt.camera_matrices[0])[0], gt.object_pixels[0, 0], atol=1e-6
        )
        env.close()
    np.testing.assert_array_equal(positions[0], positions[1])  # the same scene
    assert np.linalg.norm(pixels[1] - pixels[0]) > 3.0  # seen elsewhere in the image
    # in both poses the projected block centre lies on the rendered silhouette (within 1 px)
    for px, silhouette in zip(pixels, silhouettes):
        assert np.min(np.linalg.norm(silhouette - px, axis=1)) <= 1.0


@render
@needs_gl
def test_lights_and_friction_change_what_the_scene_shows_and_does():
    """A darker headlight darkens the rendered frame; a slipperier table and block let a
    sliding block go farther."""
    means = []
    for ambient in (0.45, 0.15):
        env = make_env(num_objects=1, cameras=("front",), headlight_ambient=ambient, seed=5)
        means.append(env.reset().observation["images"].astype(float).mean())
        env.close()
    assert means[1] < means[0] - 10

    travelled = []
    for friction in ((0.6, 0.005, 0.0001), (0.1, 0.005, 0.0001)):
        env = make_env(
            num_objects=1, cameras=("front",), table_friction=friction, object_friction=friction, seed=5
        )
        env.reset()
        start = env.ground_truth().object_positions[0].copy()
        # the block slides off at 0.5 m/s along +x (away from the gripper) and stops by friction:
        # v^2 / (2 mu g) = 2.1 cm at mu 0.6, 12.8 cm at mu 0.1
        dof = env.physics.model.jnt_dofadr[env.physics.model.joint("object0").id]
        env.physics.data.qvel[dof] = 0.5
        for _ in range(8):
            env.step(np.zeros(2))
        travelled.append(float(np.linalg.norm(env.ground_truth().object_positions[0][:2] - start[:2])))
        env.close()
    assert 0.01 < travelled[0] < 0.04, travelled
    assert travelled[1] > 3 * travelled[0], travelled


@pytest.mark.parametrize(
    "settings, expected",
    [
        ({"camera_placements": {"back": {"position": [0, 1, 1], "target": [0, 0, 0], "fovy": 40}}}, r"camera_placements names unknown cameras \['back'\]"),
        ({"camera_placements": {"front": {"position": [0, 0, 0], "target": [0, 0, 0], "fovy": 40}}}, "equals target"),
        ({"camera_placements": {"front": {"position": [0, -1, 1], "target": [0, 0, 0], "fovy": 180}}}, r"camera_placements.front.fovy=180.0 must be in \(0, 180\)"),
        ({"camera_placements": {"front": {"position": [0, -1], "target": [0, 0, 0], "fovy": 40}}}, r"camera_placements.front.position=\[0.0, -1.0\] must be 3 finite numbers"),
        ({"camera_placements": {"front": {"position": [0, -1, 1], "fovy": 40}}}, "must be a mapping with exactly position, target and fovy"),
        ({"headlight_ambient": 1.5}, r"headlight_ambient=1.5 must be a grey level in \[0, 1\]"),
        ({"light_diffuse": -0.1}, r"light_diffuse=-0.1 must be a grey level"),
        ({"table_friction": (0.0, 0.005, 0.0001)}, r"table_friction=\(0.0, 0.005, 0.0001\) must be \(sliding, torsional, rolling\)"),
        ({"finger_friction": (1.0, 0.03)}, "finger_friction=.* must be"),
        ({"object_friction": (1.0, float("nan"), 0.0)}, "object_friction=.* must be"),
    ],
)
def test_scene_settings_reject_bad_values_naming_them(settings, expected):
    with pytest.raises(ValueError, match=expected):
        TabletopConfig(**settings).validate()


def test_collection_specs_name_scene_settings_only_when_set_and_scene_checks_compare_them():
    from vf_lightning.data.collect import CollectionConfig
    from vf_lightning.envs.config import RECORDED_WHEN_SET, scene_differences

    default = CollectionConfig().spec()["env"]
    assert not set(RECORDED_WHEN_SET) & set(default)  # the spec written before the fields existed
    assert scene_differences(default, TabletopConfig()) == []
    lit = TabletopConfig(
        headlight_ambient=0.3,
        table_friction=(0.4, 0.005, 0.0001),
        camera_placements={"front": {"position": [0.0, -0.45, 0.6], "target": [0, 0, 0], "fovy": 45}},
    )
    spec = CollectionConfig(env=lit).spec()["env"]
    assert spec["headlight_ambient"] == 0.3 and spec["table_friction"] == [0.4, 0.005, 0.0001]
    assert spec["camera_placements"] == {"front": {"position": [0.0, -0.45, 0.6], "target": [0.0, 0.0, 0.0], "fovy": 45.0}}
    assert "light_diffuse" not in spec
    # a camera given at its default placement is no setting: {side: moved} and {front: default,
    # side: moved} are one specification
    moved = {"position": [0.6, 0.1, 0.4], "target": [0, 0, 0], "fovy": 50}
    front = {"position": [0.0, -0.5, 0.56], "target": [0.0, 0.0, 0.0], "fovy": 40.0}
    one, both = (CollectionConfig(env=TabletopConfig(camera_placements=p)).spec()["env"]["camera_placements"]
                 for p in ({"side": moved}, {"front": front, "side": moved}))
    assert one == both and list(one) == ["side"]
    # data at those settings, used at the defaults: each difference is named
    diffs = scene_differences(spec, TabletopConfig())
    assert [d.split(":")[0] for d in diffs] == ["camera_placements", "headlight_ambient", "table_friction"]
    assert "'front'" in diffs[0] and "'side'" not in diffs[0]
    # ... and at the same settings (read back from JSON): none
    import json

    assert scene_differences(json.loads(json.dumps(spec)), lit) == []
    # a moved camera that the benchmark does not render is no difference
    assert scene_differences(spec, TabletopConfig(cameras=("side",), headlight_ambient=0.3, table_friction=(0.4, 0.005, 0.0001))) == []


# ------------------------------------------------------------------ placement gap at reset
def _placement(env, seed):
    env.reset(seed=seed)
    gt = env.ground_truth()
    return env.task.scene, gt.object_positions[:, :2].copy(), gt.object_yaws.copy(), gt.gripper[:2].copy()


def _footprint_clearances(scene, xy, yaws, gripper_xy):
    from vf_lightning.envs.objects import lblock_footprint_gap, lblock_outline_distance

    nb = len(scene.blocks)
    out = []
    for i in range(nb):
        for j in range(i + 1, nb):
            out.append(lblock_footprint_gap(scene.blocks[i], xy[i], yaws[i], scene.blocks[j], xy[j], yaws[j]))
        for k, d in enumerate(scene.distractors):
            out.append(lblock_outline_distance(scene.blocks[i], xy[i], yaws[i], xy[nb + k]) - d.radius)
        out.append(lblock_outline_distance(scene.blocks[i], xy[i], yaws[i], gripper_xy) - 0.02)
    return out


def test_reset_keeps_footprints_apart_and_leaves_clear_placements_as_they_were():
    """Under the old placement (placement_gap=None, reference points min_spacing apart) blocks
    of two-block push resets intersect; with the default gap no footprint (L outline,
    distractor disc, closed fingers) comes within 5 mm, and every seed whose old placement was
    already clear gives the very same scene."""
    settings = dict(num_objects=2, num_distractors=1, cameras=("front",), image_height=16, image_width=16, settle_steps=0)
    old_env, new_env = make_env(placement_gap=None, **settings), make_env(**settings)
    old_bad = same = 0
    for seed in range(150):
        old, new = _placement(old_env, seed), _placement(new_env, seed)
        assert min(_footprint_clearances(*new)) >= 0.005 - 1e-9, seed
        if min(_footprint_clearances(*old)) < 0.005:
            old_bad += 1
        else:
            for a, b in zip(old[1:], new[1:]):
                np.testing.assert_array_equal(a, b)
            same += 1
    old_env.close()
    new_env.close()
    assert old_bad >= 5, old_bad  # what the gap is for (about 9 % of these scenes)
    assert same >= 120, same  # the rest are the scenes they were


def test_placement_gap_is_recorded_refused_when_impossible_and_validated(tmp_path):
    from vf_lightning.data.collect import CollectionConfig

    assert CollectionConfig().spec()["env"]["placement_gap"] == 0.005
    assert "placement_gap" not in CollectionConfig(env=TabletopConfig(placement_gap=None)).spec()["env"]
    env = make_env(num_objects=2, cameras=("front",), image_height=16, image_width=16, placement_gap=0.3)
    with pytest.raises(ValueError, match=r"placement_gap=0.3 m between their footprints after 1000 tries"):
        env.reset(seed=0)
    env.close()
    for bad in (0.0, -0.01, float("nan"), float("inf")):  # 0: touching and intersecting measure alike
        with pytest.raises(ValueError, match=rf"placement_gap={bad} must be a distance > 0"):
            TabletopConfig(placement_gap=bad).validate()
