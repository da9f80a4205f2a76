"""The registration tracker's yaw hypotheses: the start image turned by the homography of the
table plane, picked by the two views' agreement (``RegistrationTracker(yaw_hypotheses=...)``).

Real MuJoCo renders of the tabletop (front and side cameras) with the block teleported to a
turned pose; the registration model is classic block matching (``tests/test_mpc.BlockMatcher``),
so the hypothesis logic, not a trained network, is under test.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from test_envs import needs_gl, render
from test_mpc import BlockMatcher

import vf_lightning  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from vf_lightning.envs import cameras as cams
from vf_lightning.envs import make_env
from vf_lightning.planning.trackers import (
    Observation,
    RegistrationTracker,
    translate_images,
    warp_by_homography,
)


@pytest.fixture(scope="module")
def scene():
    env = make_env(num_objects=1, cameras=("front", "side"), seed=4)
    env.reset()
    yield env
    env.close()


def observe(env) -> tuple[Observation, object]:
    env.physics.forward()
    images = torch.as_tensor(np.asarray(env.render())).permute(0, 3, 1, 2).float() / 255.0
    gt = env.ground_truth()
    return Observation(images, None, gt, torch.as_tensor(gt.camera_matrices)), gt


def test_plane_rotation_homography_maps_each_projected_plane_point_to_the_turned_points_projection(scene):
    scene.physics.forward()
    matrices = scene.ground_truth().camera_matrices
    centre = np.array([0.03, 0.08, 0.02])
    points = centre + np.array([[0.05, 0.0, 0.0], [0.0, -0.04, 0.0], [-0.03, 0.02, 0.0]])
    for degrees in (30.0, -55.0):
        t = np.radians(degrees)
        turn = np.array([[np.cos(t), -np.sin(t), 0.0], [np.sin(t), np.cos(t), 0.0], [0.0, 0.0, 1.0]])  # counter-clockwise from above
        turned = centre + (points - centre) @ turn.T
        for m in matrices:
            h = cams.plane_rotation_homography(m, centre, degrees)
            before, after = cams.project(points, m)[0], cams.project(turned, m)[0]
            mapped = np.c_[before, np.ones(len(before))] @ h.T
            np.testing.assert_allclose(mapped[:, :2] / mapped[:, 2:], after, atol=1e-9)
        np.testing.assert_allclose(cams.plane_rotation_homography(matrices[0], centre, 0.0), np.eye(3), atol=1e-9)


def test_plane_point_fit_recovers_a_plane_point_and_reports_the_views_disagreement(scene):
    scene.physics.forward()
    matrices = scene.ground_truth().camera_matrices
    point = np.array([-0.04, 0.06, 0.02])
    pixels = np.stack([cams.project(point, m)[0] for m in matrices])
    fitted, residual = cams.plane_point_fit(pixels, matrices, 0.02)
    np.testing.assert_allclose(fitted, point, atol=1e-9)
    assert residual.shape == (2,) and residual.max() < 1e-6
    off = pixels + np.array([[2.0, 0.0], [0.0, 0.0]])  # the front view 2 px off: no plane point explains both
    assert cams.plane_point_fit(off, matrices, 0.02)[1].mean() > 0.3
    # weighted: the trusted side view pulls the point to its own pixel, the front view's error
    # shows in the front view only; equal weights are the unweighted fit
    trusted, err = cams.plane_point_fit(off, matrices, 0.02, weights=np.array([1e-9, 1.0]))
    assert err[1] < 1e-3 and err[0] == pytest.approx(2.0, abs=0.05) and np.linalg.norm(trusted - point) < 1e-3
    np.testing.assert_allclose(cams.plane_point_fit(off, matrices, 0.02, weights=np.array([3.0, 3.0]))[0],
                               cams.plane_point_fit(off, matrices, 0.02)[0], atol=1e-12)
    for bad in ([1.0], [-1.0, 1.0], [0.0, 0.0], [np.nan, 1.0]):
        with pytest.raises(ValueError, match=r"weights must be \[V=2\] finite, >= 0 and not all 0"):
            cams.plane_point_fit(off, matrices, 0.02, weights=np.array(bad))


def test_warp_by_homography_is_the_identity_and_a_whole_pixel_translation():
    images = torch.rand(2, 3, 12, 16)
    assert torch.allclose(warp_by_homography(images, torch.eye(3).expand(2, 3, 3)), images, atol=1e-5)
    shift = torch.tensor([[2.0, -3.0], [0.0, 1.0]])
    hs = torch.eye(3).repeat(2, 1, 1)
    hs[:, :2, 2] = shift  # (row, col) + shift
    moved = warp_by_homography(images, hs)
    assert torch.allclose(moved, translate_images(images, shift), atol=1e-5)


@render
@needs_gl
def test_the_turned_start_image_matches_a_render_of_the_turned_block_with_the_sign_of_its_yaw(scene):
    """Warping the start render by the homography of the block's yaw change brings it closer,
    around the block, to a render of the turned block than the unwarped image; turning the
    other way makes it worse. The front camera looks down on the block's top face; the side
    camera's shallow view of its sides fits the plane model less well, so there only the sign
    is checked."""
    start, gt0 = observe(scene)
    position, yaw = gt0.object_positions[0].copy(), float(gt0.object_yaws[0])
    matrices = np.asarray(gt0.camera_matrices)
    try:
        for turn in (30.0, -25.0):
            scene.task.set_object_pose(scene.physics, 0, position, yaw=yaw + np.radians(turn))
            turned, _ = observe(scene)

            def difference(degrees: float, turned: Observation = turned) -> list[float]:
                hs = torch.as_tensor(np.stack([cams.plane_rotation_homography(m, position, degrees) for m in matrices])).float()
                warped = warp_by_homography(start.images, hs)
                out = []
                for v in range(2):
                    r, c = (int(round(x)) for x in gt0.object_pixels[0][v])
                    window = (slice(None), slice(r - 5, r + 6), slice(c - 5, c + 6))
                    out.append(float((warped[v][window] - turned.images[v][window]).abs().mean()))
                return out

            right, none, wrong = difference(turn), difference(0.0), difference(-turn)
            assert right[0] < 0.7 * none[0] < 0.7 * wrong[0], (turn, right, none, wrong)
            assert right[1] < wrong[1], (turn, right, wrong)
    finally:
        scene.task.set_object_pose(scene.physics, 0, position, yaw=yaw)


@render
@needs_gl
@pytest.mark.parametrize("turn", [30.0, -25.0])
def test_yaw_hypotheses_pick_the_turns_sign_and_track_a_turned_block_closer(scene, turn):
    """The block is moved 2.5 cm and turned: a translation-only search of the start image misses
    its pixel by 2-3 px in the front view; with yaw hypotheses the tracker picks a turn of the
    block's sign (the views agree best there) and lands closer."""
    start, gt0 = observe(scene)
    position, yaw = gt0.object_positions[0].copy(), float(gt0.object_yaws[0])
    designated = torch.as_tensor(gt0.object_pixels[0], dtype=torch.float32).unsqueeze(1)  # [V, 1, 2]
    try:
        scene.task.set_object_pose(scene.physics, 0, position + [0.02, 0.015, 0.0], yaw=yaw + np.radians(turn))
        now, gt1 = observe(scene)
        true = torch.as_tensor(gt1.object_pixels[0], dtype=torch.float32)
        errors = {}
        for name, hypotheses in (("plain", None), ("turned", [float(a) for a in range(-40, 41, 10)])):
            tracker = RegistrationTracker(BlockMatcher(radius=6), use_goal=False, yaw_hypotheses=hypotheses)
            tracker.reset(start, designated, designated)
            estimate = tracker.update(now, None, None)
            errors[name] = (estimate.pixels[:, 0] - true).norm(dim=-1)
            if hypotheses is not None:
                assert tracker.yaw.shape == (1,) and float(tracker.yaw[0]) * turn > 0, (tracker.yaw, turn)
        assert errors["plain"][0] > 2.0 and errors["turned"][0] < 0.5 * errors["plain"][0], errors
        assert errors["turned"].mean() < errors["plain"].mean(), errors
    finally:
        scene.task.set_object_pose(scene.physics, 0, position, yaw=yaw)


@render
@needs_gl
def test_a_single_zero_yaw_hypothesis_is_the_plain_tracker_with_every_source_in_place(scene):
    """Start and goal references, both searches: with ``yaw_hypotheses=[0.0]`` every source
    (reference-major, searches in the plain tracker's order) and weight is the plain tracker's."""
    start, gt0 = observe(scene)
    position, yaw = gt0.object_positions[0].copy(), float(gt0.object_yaws[0])
    designated = torch.as_tensor(gt0.object_pixels[0], dtype=torch.float32).unsqueeze(1)
    try:
        scene.task.set_object_pose(scene.physics, 0, position + [0.05, 0.0, 0.0], yaw=yaw + 0.3)
        goal_images, gt_goal = observe(scene)
        goal = torch.as_tensor(gt_goal.object_pixels[0], dtype=torch.float32).unsqueeze(1)
        scene.task.set_object_pose(scene.physics, 0, position + [0.02, 0.01, 0.0], yaw=yaw + 0.2)
        now, _ = observe(scene)
        estimates = []
        for hypotheses in (None, [0.0]):
            tracker = RegistrationTracker(BlockMatcher(radius=6), search_centre="both", centre_step=4, yaw_hypotheses=hypotheses)
            tracker.reset(start, designated, goal, goal_images.images)
            estimates.append(tracker.update(now, None, None))
        plain, turned = estimates
        assert turned.pixels.shape == plain.pixels.shape == (2, 4, 2)
        assert torch.allclose(turned.pixels, plain.pixels, atol=1e-4) and torch.allclose(turned.weights, plain.weights, atol=1e-6)
    finally:
        scene.task.set_object_pose(scene.physics, 0, position, yaw=yaw)


class CountingMatcher(BlockMatcher):
    """Block matching that records how many references each call registers."""

    def __init__(self, radius: int = 4):
        super().__init__(radius)
        self.calls: list[int] = []

    def track(self, current, references, reference_points):
        self.calls.append(int(references.shape[0]))
        return super().track(current, references, reference_points)


@render
@needs_gl
def test_a_yaw_window_registers_only_the_hypotheses_near_the_last_pick(scene):
    """The block turned 40 degrees, where the full tracker picks 40: with ``yaw_window_deg=10``
    each update registers only the hypotheses within 10 degrees of the previous pick, picks as
    the full tracker would over those hypotheses alone, and so moves at most 10 degrees per
    update. A window wider than the hypotheses' span is the full tracker."""
    start, gt0 = observe(scene)
    position, yaw = gt0.object_positions[0].copy(), float(gt0.object_yaws[0])
    designated = torch.as_tensor(gt0.object_pixels[0], dtype=torch.float32).unsqueeze(1)
    hypotheses = [float(a) for a in range(-40, 41, 10)]

    def tracker(hyps, window=None, model=None):
        t = RegistrationTracker(model or BlockMatcher(radius=6), use_goal=False, yaw_hypotheses=hyps, yaw_prior_px=0.0, yaw_window_deg=window)
        t.reset(start, designated, designated)
        return t

    try:
        scene.task.set_object_pose(scene.physics, 0, position + [0.02, 0.015, 0.0], yaw=yaw + np.radians(40.0))
        now, _ = observe(scene)
        full = tracker(hypotheses)
        full_estimate = full.update(now, None, None)
        assert float(full.yaw[0]) == 40.0, full.yaw
        matcher = CountingMatcher(radius=6)
        windowed = tracker(hypotheses, 10, matcher)
        assert matcher.calls == [3]  # -10, 0, 10 around the start's 0 (one reference, one pixel)
        picks = [0.0, float(windowed.yaw[0])]  # the start's pick, from those three
        near = tracker([a for a in hypotheses if abs(a - picks[1]) <= 10.0])
        first = windowed.update(now, None, None)
        assert torch.equal(first.pixels, near.update(now, None, None).pixels) and torch.equal(windowed.yaw, near.yaw)
        picks.append(float(windowed.yaw[0]))
        for _ in range(3):
            windowed.update(now, None, None)
            picks.append(float(windowed.yaw[0]))
        assert all(abs(b - a) <= 10.0 for a, b in zip(picks, picks[1:])), picks
        assert matcher.calls == [sum(abs(a - q) <= 10.0 for a in hypotheses) for q in picks[:-1]], (matcher.calls, picks)
        wide = tracker(hypotheses, 80)
        assert torch.equal(wide.update(now, None, None).pixels, full_estimate.pixels) and torch.equal(wide.yaw, full.yaw)
    finally:
        scene.task.set_object_pose(scene.physics, 0, position, yaw=yaw)


def test_yaw_hypotheses_name_bad_values_and_what_they_need():
    with pytest.raises(ValueError, match=r"yaw_hypotheses must be a non-empty list of distinct finite angles \(degrees\), got \[0.0, 0.0\]"):
        RegistrationTracker(BlockMatcher(), yaw_hypotheses=[0.0, 0.0])
    with pytest.raises(ValueError, match=r"got \[\]"):
        RegistrationTracker(BlockMatcher(), yaw_hypotheses=[])
    with pytest.raises(ValueError, match="got 'wide'"):
        RegistrationTracker(BlockMatcher(), yaw_hypotheses="wide")
    with pytest.raises(ValueError, match="they need use_start=True"):
        RegistrationTracker(BlockMatcher(), use_start=False, yaw_hypotheses=[0.0, 10.0])
    with pytest.raises(ValueError, match="yaw_prior_px must be a finite number of pixels >= 0, got -1"):
        RegistrationTracker(BlockMatcher(), yaw_hypotheses=[0.0, 10.0], yaw_prior_px=-1)
    with pytest.raises(ValueError, match=r"yaw_window_deg must be a finite number of degrees > 0 \(or None: every hypothesis\), got 0"):
        RegistrationTracker(BlockMatcher(), yaw_hypotheses=[0.0, 10.0], yaw_window_deg=0)
    with pytest.raises(ValueError, match="got 'near'"):
        RegistrationTracker(BlockMatcher(), yaw_hypotheses=[0.0, 10.0], yaw_window_deg="near")
    with pytest.raises(ValueError, match="it needs yaw_hypotheses"):
        RegistrationTracker(BlockMatcher(), yaw_window_deg=20)
    with pytest.raises(ValueError, match=r"yaw_window_deg=5 leaves no hypothesis at the start: the nearest to 0 of \[-20.0, 20.0\] is -20.0"):
        RegistrationTracker(BlockMatcher(), yaw_hypotheses=[-20.0, 20.0], yaw_window_deg=5)
    one_view = Observation(torch.zeros(1, 3, 32, 48), camera_matrices=torch.zeros(1, 3, 4))
    tracker = RegistrationTracker(BlockMatcher(), use_goal=False, yaw_hypotheses=[0.0, 10.0])
    with pytest.raises(ValueError, match=r"need the calibrated cameras of two or more views; the observation has 1 view\(s\)"):
        tracker.reset(one_view, torch.tensor([[[10.0, 8.0]]]), torch.tensor([[[10.0, 8.0]]]))


@render
@needs_gl
def test_plane_fusion_moves_each_views_sources_onto_one_plane_point(scene):
    """``plane_fusion``: each view's sources shift together (weights kept) so that their
    lambda-mean is the reprojection of one point of the designated point's plane, the one
    :func:`plane_point_fit` finds from the plain tracker's per-view means weighted by each
    view's summed lambda; the views then agree exactly. One view cannot be fused."""
    from vf_lightning.planning.trackers import fused_pixels

    start, gt0 = observe(scene)
    position, yaw = gt0.object_positions[0].copy(), float(gt0.object_yaws[0])
    designated = torch.as_tensor(gt0.object_pixels[0], dtype=torch.float32).unsqueeze(1)
    matrices = np.asarray(gt0.camera_matrices)
    try:
        scene.task.set_object_pose(scene.physics, 0, position + [0.05, 0.0, 0.0], yaw=yaw + 0.3)
        goal_images, gt_goal = observe(scene)
        goal = torch.as_tensor(gt_goal.object_pixels[0], dtype=torch.float32).unsqueeze(1)
        scene.task.set_object_pose(scene.physics, 0, position + [0.02, 0.01, 0.0], yaw=yaw + 0.4)
        now, _ = observe(scene)
        estimates = {}
        for fused in (False, True):
            tracker = RegistrationTracker(BlockMatcher(radius=6), search_centre="both", centre_step=4, plane_fusion=fused)
            tracker.reset(start, designated, goal, goal_images.images)
            estimates[fused] = tracker.update(now, None, None)
        plain, fused = estimates[False], estimates[True]
        assert fused.pixels.shape == plain.pixels.shape == (2, 4, 2) and torch.equal(fused.weights, plain.weights)
        shift = fused.pixels - plain.pixels
        assert torch.allclose(shift, shift[:, :1].expand_as(shift), atol=1e-4)  # one shift per view
        means = fused_pixels(plain, 1)[:, 0].double().numpy()
        per_view = plain.weights.reshape(2, 4).sum(1).double().numpy()
        z = cams.triangulate(designated[:, 0].numpy(), matrices)[2]
        point, residual = cams.plane_point_fit(means, matrices, z, per_view)
        assert residual.max() > 0.1  # the plain views disagree
        expected = np.stack([cams.project(point, m)[0] for m in matrices])
        np.testing.assert_allclose(fused_pixels(fused, 1)[:, 0].numpy(), expected, atol=1e-3)
        assert cams.plane_point_fit(fused_pixels(fused, 1)[:, 0].double().numpy(), matrices, z)[1].max() < 1e-3
    finally:
        scene.task.set_object_pose(scene.physics, 0, position, yaw=yaw)
    one_view = Observation(start.images[:1], None, None, start.camera_matrices[:1])
    with pytest.raises(ValueError, match=r"plane_fusion needs the calibrated cameras of two or more views; the observation has 1 view"):
        RegistrationTracker(BlockMatcher(radius=6), use_goal=False, plane_fusion=True).reset(one_view, designated[:1], designated[:1])
    with pytest.raises(ValueError, match=r"plane_fusion must be true or false, got 'yes'"):
        RegistrationTracker(BlockMatcher(radius=6), plane_fusion="yes")
