"""Tests of the dm_control tabletop (issue 3): determinism, specs, camera model, bad input."""

from __future__ import annotations

import numpy as np
import pytest

import vf_lightning  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from vf_lightning.envs import TabletopConfig, make_env
from vf_lightning.envs import cameras as cams


def _gl_available() -> str | None:
    try:
        import mujoco

        cams.prepare_gl()
        model = mujoco.MjModel.from_xml_string("<mujoco><worldbody/></mujoco>")
        renderer = mujoco.Renderer(model, 8, 8)
        renderer.close()
    except Exception as exc:  # noqa: BLE001 - any GL failure means "skip", with its reason
        return f"no OpenGL backend loads (MUJOCO_GL): {type(exc).__name__}: {exc}"
    return None


_NO_GL = _gl_available()
render = pytest.mark.render
needs_gl = pytest.mark.skipif(_NO_GL is not None, reason=_NO_GL or "")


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
