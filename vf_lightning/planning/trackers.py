"""Where the designated pixels are now (paper §4.2 and Table 2's rows).

Before every replanning step the controller asks a :class:`Tracker` for the current position
of each designated pixel; the planner then predicts from there. Four trackers:

* :class:`PredictorTracker` — "predictor propagation": the model's own prediction of where
  the pixel went under the executed action (no correction from the observation; errors
  accumulate).
* :class:`RegistrationTracker` — register the current image to the start image ``I_0`` and
  to the goal image ``I_g`` (eq. 1-3); each registration gives one estimate per pixel and view,
  weighted by ``lambda`` from its photometric error (eq. 4). Use with ``RegistrationCost``.
* :class:`OpenCVTracker` — an off-the-shelf tracker (OpenCV's MIL tracker, Babenko et al.
  2009, the one the paper compares with), one per designated pixel and view.
* :class:`GroundTruthTracker` — the simulator's ground truth (oracle): the designated object's
  projected reference point plus the pixel's offset from it at the start.

All trackers return a :class:`TrackEstimate`: ``pixels [V, P', 2]`` (``P' = P``, or ``R * P``
for the registration tracker, source-major), optional ``distributions [V, P', Hh, Ww]`` to
feed the predictor instead of point masses, and optional ``weights [V, P']``.
"""

from __future__ import annotations

import inspect
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from vf_lightning.models.registration import clamp_to_image
from vf_lightning.planning.pixels import distribution_mean, points_to_distributions
from vf_lightning.planning.predictor import PlanningContext, Predictor, RegistrationModel

__all__ = [
    "GroundTruthTracker",
    "Observation",
    "OpenCVTracker",
    "PredictorTracker",
    "RegistrationTracker",
    "TRACKERS",
    "TrackEstimate",
    "Tracker",
    "build_tracker",
    "fused_pixels",
    "plane_reprojection",
    "tracker_option_names",
    "turn_about_points",
    "warp_by_homography",
]


@dataclass
class Observation:
    """One real observation, as the controller sees it.

    Attributes:
        images: ``[V, C, Hh, Ww]`` float in [0, 1].
        state: ``[S]`` robot state.
        ground_truth: the simulator's ground truth (for oracle trackers only), or ``None``.
        camera_matrices: ``[V, 3, 4]`` the cameras' calibration (a calibrated robot's own
            knowledge, not an oracle), for predictors that draw action maps; or ``None``.
    """

    images: torch.Tensor
    state: torch.Tensor | None = None
    ground_truth: Any = None
    camera_matrices: torch.Tensor | None = None


@dataclass
class TrackEstimate:
    """Where the designated pixels are now.

    Attributes:
        pixels: ``[V, P', 2]`` (row, col).
        distributions: ``[V, P', Hh, Ww]`` distributions to feed the predictor, or ``None``
            (the controller then uses point masses at ``pixels``).
        weights: ``[V, P']`` non-negative per-estimate weights (registration lambda), or ``None``.
    """

    pixels: torch.Tensor
    distributions: torch.Tensor | None = None
    weights: torch.Tensor | None = None


class Tracker(ABC):
    """Keeps track of the designated pixels over an episode."""

    #: how many estimates per designated pixel the tracker returns (R for registration)
    num_sources: int = 1

    @abstractmethod
    def reset(
        self,
        observation: Observation,
        designated_pixels: torch.Tensor,
        goal_pixels: torch.Tensor,
        goal_images: torch.Tensor | None = None,
    ) -> TrackEstimate:
        """Start an episode: ``designated_pixels``/``goal_pixels`` ``[V, P, 2]``, goal images ``[V, C, Hh, Ww]``."""

    @abstractmethod
    def update(self, observation: Observation, context: PlanningContext, executed_actions: torch.Tensor) -> TrackEstimate:
        """The estimate after ``executed_actions`` ``[k, A]`` were applied from ``context``."""


class PredictorTracker(Tracker):
    """Predictor propagation: advect the pixel distributions with the model itself.

    The episode starts from distributions built at the designated pixels with std
    ``pixel_sigma`` (0: the bilinear point mass), as the controller builds them from the other
    trackers' points; after that the model's own predictions are the distributions.

    Args:
        predictor: the planning model (the same one the planner uses).
        pixel_sigma: std in pixels of the initial distributions; ``None`` (default): the
            ``pixel_sigma`` that :meth:`reset` is given (:class:`~vf_lightning.planning.mpc.VisualMPC`
            passes its own), 0 without one.
    """

    def __init__(self, predictor: Predictor, pixel_sigma: float | None = None) -> None:
        if pixel_sigma is not None and not (np.isfinite(pixel_sigma) and pixel_sigma >= 0):
            raise ValueError(f"pixel_sigma must be a finite number of pixels >= 0 or None; got {pixel_sigma!r}")
        self.predictor = predictor
        self.pixel_sigma = pixel_sigma
        self.distributions: torch.Tensor | None = None

    def reset(self, observation, designated_pixels, goal_pixels, goal_images=None, pixel_sigma: float | None = None) -> TrackEstimate:
        """As :meth:`Tracker.reset`; ``pixel_sigma``: the controller's, used unless the
        tracker was built with its own."""
        h, w = observation.images.shape[-2:]
        sigma = self.pixel_sigma if self.pixel_sigma is not None else (0.0 if pixel_sigma is None else float(pixel_sigma))
        self.distributions = points_to_distributions(designated_pixels, h, w, sigma)
        return TrackEstimate(designated_pixels.clone().float(), self.distributions.clone())

    def update(self, observation, context, executed_actions) -> TrackEstimate:
        if self.distributions is None:
            raise RuntimeError("PredictorTracker.update called before reset")
        rollout = self.predictor.rollout(context, executed_actions.unsqueeze(0), self.distributions)
        if rollout.pixel_distributions is None:
            raise ValueError(f"{type(self.predictor).__name__} returned no pixel distributions")
        self.distributions = rollout.pixel_distributions[0, -1].float()
        return TrackEstimate(distribution_mean(self.distributions), self.distributions.clone())


SEARCH_CENTRES = ("reference", "tracked", "both")


def fused_pixels(estimate: TrackEstimate, num_pixels: int) -> torch.Tensor:
    """``[V, P, 2]``: each designated pixel's estimates (``[V, R * P, 2]``, source-major) averaged
    over the ``R`` sources, weighted by ``estimate.weights`` (eq. 4's lambda) where given; in the
    pixels' floating dtype (float32 for whole-number pixels)."""
    v, n, _ = estimate.pixels.shape
    pixels = estimate.pixels if estimate.pixels.is_floating_point() else estimate.pixels.float()
    pixels = pixels.reshape(v, n // num_pixels, num_pixels, 2)
    if estimate.weights is None:
        return pixels.mean(dim=1)
    w = estimate.weights.to(pixels).reshape(v, n // num_pixels, num_pixels)
    return (w.unsqueeze(-1) * pixels).sum(1) / w.sum(1).clamp_min(1e-12).unsqueeze(-1)


def plane_reprojection(
    pixels: torch.Tensor, matrices: np.ndarray, heights: np.ndarray, view_weights: torch.Tensor | None = None
) -> torch.Tensor:
    """``[V, P, 2]``: for each designated pixel the one point of its horizontal plane (height
    ``heights [P]``, world) that best explains its estimates ``pixels [V, P, 2]`` in the views
    of ``matrices [V, 3, 4]``, each view weighted by ``view_weights [V, P]`` (``None``:
    equally; :func:`~vf_lightning.envs.cameras.plane_point_fit`), reprojected into every view."""
    from vf_lightning.envs.cameras import plane_point_fit, project

    out = torch.empty_like(pixels)
    for k in range(pixels.shape[1]):
        weights = None if view_weights is None else view_weights[:, k].double().numpy()
        point, _ = plane_point_fit(pixels[:, k].double().numpy(), matrices, float(heights[k]), weights)
        out[:, k] = torch.as_tensor(np.stack([project(point, m)[0] for m in matrices]), dtype=pixels.dtype)
    return out


def translate_images(images: torch.Tensor, shifts: torch.Tensor) -> torch.Tensor:
    """``images [N, C, H, W]`` moved by integer ``shifts [N, 2]`` (rows, cols): the output's
    pixel ``x + shift`` is the input's ``x``; uncovered pixels repeat the border."""
    n, _, h, w = images.shape
    rows = torch.arange(h, dtype=torch.float32, device=images.device).view(1, h, 1) - shifts[:, 0].float().view(n, 1, 1)
    cols = torch.arange(w, dtype=torch.float32, device=images.device).view(1, 1, w) - shifts[:, 1].float().view(n, 1, 1)
    grid = torch.stack((
        (2.0 * cols / max(w - 1, 1) - 1.0).expand(n, h, w),
        (2.0 * rows / max(h - 1, 1) - 1.0).expand(n, h, w),
    ), dim=-1)
    return torch.nn.functional.grid_sample(images, grid.to(images.dtype), mode="nearest", padding_mode="border", align_corners=True)


def warp_by_homography(images: torch.Tensor, homographies: torch.Tensor) -> torch.Tensor:
    """``images [N, C, H, W]`` warped by ``homographies [N, 3, 3]`` acting on ``(row, col, 1)``
    (e.g. :func:`~vf_lightning.envs.cameras.plane_rotation_homography`): the output at pixel
    ``x`` is the input at ``H^-1 x`` (bilinear; outside the frame the border repeats)."""
    n, _, h, w = images.shape
    rows = torch.arange(h, dtype=torch.float64).view(h, 1).expand(h, w)
    cols = torch.arange(w, dtype=torch.float64).view(1, w).expand(h, w)
    pixels = torch.stack((rows, cols, torch.ones_like(rows)), dim=-1).reshape(-1, 3)  # [HW, 3]
    source = torch.einsum("nij,kj->nki", torch.linalg.inv(homographies.double()), pixels)  # [N, HW, 3]
    source = source[..., :2] / source[..., 2:].clamp_min(1e-9)
    grid = torch.stack((2 * source[..., 1] / max(w - 1, 1) - 1, 2 * source[..., 0] / max(h - 1, 1) - 1), dim=-1)
    grid = grid.view(n, h, w, 2).to(images.dtype)
    return torch.nn.functional.grid_sample(images, grid, mode="bilinear", padding_mode="border", align_corners=True)


def turn_about_points(images: torch.Tensor, points: torch.Tensor, matrices: np.ndarray, degrees: float) -> tuple[torch.Tensor, torch.Tensor]:
    """One reference ``images [V, C, H, W]`` with its designated ``points [V, P, 2]``, turned by
    ``degrees`` (yaw) about each designated point in the world (triangulated from its pixels with
    the cameras ``matrices [V, 3, 4]``) by :func:`~vf_lightning.envs.cameras.plane_rotation_homography`:
    ``[P, V, C, H, W]`` images, one per point, and ``[P, V, 2]`` the points moved with them."""
    from vf_lightning.envs.cameras import plane_rotation_homography, triangulate

    v, p, _ = points.shape
    centres = [triangulate(points[:, k].numpy(), matrices) for k in range(p)]
    hs = torch.as_tensor(np.array([[plane_rotation_homography(m, x, degrees) for m in matrices] for x in centres]))  # [P, V, 3, 3]
    turned = warp_by_homography(images.float().unsqueeze(0).expand(p, *images.shape).reshape(p * v, *images.shape[1:]), hs.reshape(-1, 3, 3).float())
    homog = torch.cat((points.double(), torch.ones(v, p, 1, dtype=torch.float64)), dim=-1).permute(1, 0, 2)  # [P, V, 3]
    moved = torch.einsum("pvij,pvj->pvi", hs, homog)
    return turned.view(p, *images.shape), (moved[..., :2] / moved[..., 2:]).float()


class RegistrationTracker(Tracker):
    """Registration to the start image and (if given) the goal image, weighted by eq. (4).

    The registration network searches a bounded window (the correlation head's
    ``max_displacement``) around each reference's designated pixel, so the paper's tracker
    loses a block pushed farther than that from both the start and the goal position.
    ``search_centre="tracked"`` centres each search on the tracker's previous estimate
    instead: the reference image is translated by the integer offset from its designated
    pixel to that estimate before registering, so the window follows the block while the
    position is still measured against the reference (no drift accumulates, unlike chaining
    registrations frame to frame). ``"both"`` keeps the paper's searches and adds the centred
    ones as further sources, and eq. (4)'s lambda weighs them all. The translation is rounded
    to a multiple of ``centre_step`` pixels: the network halves its resolution three times, and
    only a shift by a multiple of 8 moves its features exactly (another shift changes the
    pooling grid), so within half a step of the reference pixel the centred search is the
    paper's. On replayed push episodes steps of 1, 4 and 8 px tracked about equally well.

    Args:
        model: the trained registration network with its test-time procedure.
        use_start: register to the start image ``I_0`` (with the designated pixels ``d_0``).
        use_goal: register to the goal image ``I_g`` (with the goal pixels ``d_g``); needs
            goal images.
        search_centre: ``"reference"`` (paper §4.2: around the reference's own pixel),
            ``"tracked"`` (around the previous estimate, the lambda-weighted mean over
            sources; at the start, the designated pixels) or ``"both"`` (twice the sources).
        centre_step: the centred searches' translations are whole multiples of this many
            pixels (8: the network's coarsest grid; 1: any whole pixel).
        fuse: return one estimate per designated pixel, the lambda-weighted mean over the
            sources (:func:`fused_pixels`), without weights, for the ``pixel_distance`` cost
            (a diagnostic: paper §4.2 plans from every source and weighs their costs).
        yaw_hypotheses: turns (degrees about the vertical, counter-clockwise seen from above)
            of the designated object since the start to try; ``None`` (the paper's tracker)
            registers to the references as they are. Both references show the object at its
            start yaw and the network searches translations, so a push that turns the block
            makes the registration drift. With hypotheses, each reference image is warped for
            each turn by the homography of the table plane turned about the reference's
            designated point (triangulated from its designated pixels with the calibrated
            cameras, ``Observation.camera_matrices``; needs two or more views), every
            hypothesis is registered (all searches), and the one whose lambda-fused pixels the
            views agree best on, as one point of that plane
            (:func:`~vf_lightning.envs.cameras.plane_point_fit`, reprojection error in px, plus
            ``yaw_prior_px`` per 10 degrees away from the previous pick), supplies the sources.
            Costs ``len(yaw_hypotheses)`` times the registrations.
        yaw_prior_px: the selection's penalty (px of reprojection error) per 10 degrees of
            change from the previous pick: the block turns gradually between replans.
        yaw_window_deg: register only the hypotheses within this many degrees of the previous
            pick (at the start, of 0: some hypothesis must lie that close to 0); ``None``
            registers all of them at every step. A window of 20 over hypotheses 10 degrees
            apart registers at most 5 instead of 13; a block that turns farther than the
            window between two updates is followed one window per update.
        plane_fusion: make each designated pixel's views agree on one point of its horizontal
            plane (the height triangulated from its designated pixels at the start with the
            calibrated cameras; needs two or more views and ``Observation.camera_matrices``):
            every view's lambda-weighted mean over its sources, weighted per view by its
            summed lambda, is fitted as one plane point
            (:func:`~vf_lightning.envs.cameras.plane_point_fit`) and reprojected, and each
            view's sources are moved by the same shift, so their lambda-mean becomes that
            reprojection and the cost still sees every source. ``False``: the paper's
            tracker, the views independent. Session 50 scored it offline on a registration
            row's real frames (``benchmarks/view_fusion_offline.py``): the fused error per
            episode fell by 0.20 +- 0.07 px (median 1.06 -> 0.73 px).
    """

    def __init__(
        self,
        model: RegistrationModel,
        use_start: bool = True,
        use_goal: bool = True,
        search_centre: str = "reference",
        centre_step: int = 8,
        fuse: bool = False,
        yaw_hypotheses: list[float] | None = None,
        yaw_prior_px: float = 0.2,
        yaw_window_deg: float | None = None,
        plane_fusion: bool = False,
    ) -> None:
        if not isinstance(plane_fusion, bool):
            raise ValueError(f"plane_fusion must be true or false, got {plane_fusion!r}")
        self.plane_fusion = plane_fusion
        if yaw_hypotheses is not None:
            hyps = list(yaw_hypotheses) if isinstance(yaw_hypotheses, (list, tuple)) else None
            if not hyps or any(isinstance(a, bool) or not isinstance(a, (int, float)) or not np.isfinite(a) for a in hyps) \
                    or len(set(hyps)) != len(hyps):
                raise ValueError(f"yaw_hypotheses must be a non-empty list of distinct finite angles (degrees), got {yaw_hypotheses!r}")
            if not use_start:
                raise ValueError("yaw_hypotheses turn the start reference; they need use_start=True")
            yaw_hypotheses = [float(a) for a in hyps]
        if isinstance(yaw_prior_px, bool) or not isinstance(yaw_prior_px, (int, float)) or not (np.isfinite(yaw_prior_px) and yaw_prior_px >= 0):
            raise ValueError(f"yaw_prior_px must be a finite number of pixels >= 0, got {yaw_prior_px!r}")
        if yaw_window_deg is not None:
            if isinstance(yaw_window_deg, bool) or not isinstance(yaw_window_deg, (int, float)) \
                    or not (np.isfinite(yaw_window_deg) and yaw_window_deg > 0):
                raise ValueError(f"yaw_window_deg must be a finite number of degrees > 0 (or None: every hypothesis), got {yaw_window_deg!r}")
            if yaw_hypotheses is None:
                raise ValueError("yaw_window_deg limits the yaw hypotheses; it needs yaw_hypotheses")
            if min(abs(a) for a in yaw_hypotheses) > yaw_window_deg:
                raise ValueError(f"yaw_window_deg={yaw_window_deg!r} leaves no hypothesis at the start: the nearest to 0 of "
                                 f"{yaw_hypotheses} is {min(yaw_hypotheses, key=abs)!r} degrees away")
            yaw_window_deg = float(yaw_window_deg)
        self.yaw_window_deg = yaw_window_deg
        self.yaw_hypotheses = yaw_hypotheses
        self.yaw_prior_px = float(yaw_prior_px)
        self.yaw: torch.Tensor | None = None  # [P] the picked turn per designated pixel (degrees)
        if not (use_start or use_goal):
            raise ValueError("RegistrationTracker needs use_start or use_goal (or both)")
        if search_centre not in SEARCH_CENTRES:
            raise ValueError(f"search_centre must be one of {SEARCH_CENTRES}, got {search_centre!r}")
        if isinstance(centre_step, bool) or not isinstance(centre_step, int) or centre_step < 1:
            raise ValueError(f"centre_step must be a whole number of pixels >= 1, got {centre_step!r}")
        if not isinstance(fuse, bool):
            raise ValueError(f"fuse must be true or false, got {fuse!r}")
        self.centre_step = centre_step
        self.fuse = fuse
        self.model = model
        self.use_start = use_start
        self.use_goal = use_goal
        self.search_centre = search_centre
        self.references: torch.Tensor | None = None
        self.reference_points: torch.Tensor | None = None
        self.centre: torch.Tensor | None = None  # [V, P, 2] the previous estimate

    @property
    def num_sources(self) -> int:  # type: ignore[override]
        if self.fuse:
            return 1
        return (int(self.use_start) + int(self.use_goal)) * (2 if self.search_centre == "both" else 1)

    def reset(self, observation, designated_pixels, goal_pixels, goal_images=None) -> TrackEstimate:
        refs, pts = [], []
        if self.use_start:
            refs.append(observation.images.float())
            pts.append(designated_pixels.float())
        if self.use_goal:
            if goal_images is None:
                raise ValueError("RegistrationTracker(use_goal=True) needs goal images; the task gave none")
            refs.append(goal_images.float())
            pts.append(goal_pixels.float())
        h, w = observation.images.shape[-2:]
        self.references = torch.stack(refs)  # [R, V, C, H, W]
        pts = torch.stack(pts)  # [R, V, P, 2]; a goal may project just outside the frame
        self.reference_points = clamp_to_image(pts, h, w)
        self.centre = clamp_to_image(designated_pixels.float(), h, w)
        if self.plane_fusion:
            self._calibrate(observation, "plane_fusion needs")
        if self.yaw_hypotheses is not None:
            self._calibrate(observation, "yaw_hypotheses need")
            self._turn_references()
        return self._estimate(observation)

    def _calibrate(self, observation: Observation, who: str) -> None:
        """The cameras ``matrices [V, 3, 4]`` and the start's designated points in the world
        ``points_3d [P, 3]`` (triangulated from their start pixels; their heights are the planes
        that the yaw pick and the plane fusion use). ``who`` names the option in the error."""
        from vf_lightning.envs.cameras import triangulate

        v, p = self.reference_points.shape[1:3]
        if observation.camera_matrices is None or v < 2:
            raise ValueError(f"{who} the calibrated cameras of two or more views; the observation has "
                             f"{v} view(s) and camera_matrices={'None' if observation.camera_matrices is None else 'given'}")
        self.matrices = np.asarray(observation.camera_matrices, dtype=np.float64)
        self.points_3d = np.array([triangulate(self.reference_points[0, :, k].numpy(), self.matrices) for k in range(p)])

    def _onto_planes(self, estimate: TrackEstimate, num_pixels: int, h: int, w: int) -> TrackEstimate:
        """``plane_fusion``: every view's sources shifted so that their lambda-mean is the
        reprojection of the one plane point the views' means (weighted by their summed lambda)
        agree on best (:func:`plane_reprojection`)."""
        v, n, _ = estimate.pixels.shape
        means = fused_pixels(estimate, num_pixels)  # [V, P, 2]
        per_view = estimate.weights.reshape(v, n // num_pixels, num_pixels).sum(1)  # [V, P]
        target = plane_reprojection(means, self.matrices, self.points_3d[:, 2], per_view)
        shift = (target - means).repeat(1, n // num_pixels, 1)  # source-major along the pixel axis
        return TrackEstimate(clamp_to_image(estimate.pixels + shift, h, w), None, estimate.weights)

    def _turn_references(self) -> None:
        """Every reference image (start, goal) warped for every yaw hypothesis about each of its
        designated points (:func:`turn_about_points`): ``turned [A, R, P, V, C, H, W]`` and the
        points moved with it, ``turned_points [A, R, P, V, 2]``. Both references show the object
        at its start yaw. Needs :meth:`_calibrate` first."""
        r, v, p, _ = self.reference_points.shape
        h, w = self.references.shape[-2:]
        images, points = [], []
        for angle in self.yaw_hypotheses:
            turned = [turn_about_points(self.references[i], self.reference_points[i], self.matrices, angle) for i in range(r)]
            images.append(torch.stack([t[0] for t in turned]))
            points.append(clamp_to_image(torch.stack([t[1] for t in turned]), h, w))
        self.turned = torch.stack(images)
        self.turned_points = torch.stack(points)
        self.yaw = torch.zeros(p)

    def _turned_sources(self, observation: Observation) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """The sources from the picked yaw hypothesis per designated pixel, one ``(points
        [R, V, P, 2], errors [R, V, P])`` per search of ``search_centre`` (the reference's own
        pixel first, then the tracked one), as :meth:`_estimate` orders them. The pick: the
        hypothesis whose lambda-fused pixels (over its sources, per view) one point of the
        designated point's horizontal plane explains best (mean reprojection error, px), plus
        ``yaw_prior_px`` per 10 degrees from the previous pick. With ``yaw_window_deg`` only the
        hypotheses within the window of some pixel's previous pick are registered, and each
        pixel picks among those within its own window."""
        from vf_lightning.envs.cameras import plane_point_fit

        angles = torch.tensor(self.yaw_hypotheses)
        near = torch.ones(len(angles), self.yaw.shape[0], dtype=torch.bool)  # [A, P] the hypotheses each pixel may pick
        if self.yaw_window_deg is not None:
            near = (angles.unsqueeze(1) - self.yaw.unsqueeze(0)).abs() <= self.yaw_window_deg + 1e-6
        active = near.any(1).nonzero().squeeze(1)  # registered for some designated pixel
        angles, near = angles[active], near[active]
        _, r, p, v, c, h, w = self.turned.shape
        a = len(active)
        refs = self.turned[active].reshape(a * r * p, v, c, h, w)
        pts = self.turned_points[active].reshape(a * r * p, v, 1, 2)
        sets = []
        if self.search_centre in ("reference", "both"):
            sets.append(self.model.track(observation.images.float(), refs, pts))
        if self.search_centre in ("tracked", "both"):
            sets.append(self.model.track(observation.images.float(), *self._moved_to_estimate(refs, pts)))
        k = len(sets)
        points = torch.stack([clamp_to_image(q, h, w) for q, _ in sets]).view(k, a, r, p, v, 2)
        errors = torch.stack([e for _, e in sets]).view(k, a, r, p, v)
        inverse = errors.clamp_min(1e-6).reciprocal()
        fused = (inverse.unsqueeze(-1) * points).sum((0, 2)) / inverse.sum((0, 2)).unsqueeze(-1)  # [A, P, V, 2]
        picks = []
        for j in range(p):
            z = self.points_3d[j, 2]
            residual = torch.tensor([float(plane_point_fit(fused[i, j].numpy(), self.matrices, z)[1].mean()) if near[i, j] else float("inf")
                                     for i in range(a)])
            picks.append(int((residual + self.yaw_prior_px * (angles - self.yaw[j]).abs() / 10.0).argmin()))
        self.yaw = angles[picks]
        index, pixel = torch.tensor(picks), torch.arange(p)
        chosen_points = points[:, index, :, pixel]  # [P, K, R, V, 2] (advanced indices first)
        chosen_errors = errors[:, index, :, pixel]  # [P, K, R, V]
        return [(chosen_points[:, i].permute(1, 2, 0, 3), chosen_errors[:, i].permute(1, 2, 0)) for i in range(k)]

    def _moved_to_estimate(self, refs: torch.Tensor, pts: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``refs [N, V, C, H, W]``, each with one designated pixel ``pts [N, V, 1, 2]``, translated
        so that the pixel sits at the previous estimate of its designated pixel (a whole multiple
        of ``centre_step``); ``N`` runs over the designated pixels fastest. Returns the moved
        images and their points (clamped to the image)."""
        n, v, c, h, w = refs.shape
        p = self.centre.shape[1]
        centre = self.centre.permute(1, 0, 2).unsqueeze(0).expand(n // p, p, v, 2).reshape(n, v, 1, 2)
        shifts = torch.round((centre - pts) / self.centre_step) * self.centre_step
        moved = translate_images(refs.reshape(-1, c, h, w), shifts.reshape(-1, 2)).view(n, v, c, h, w)
        return moved, clamp_to_image(pts + shifts, h, w)

    def _centred(self) -> tuple[torch.Tensor, torch.Tensor]:
        """References translated so that each designated pixel sits at the previous estimate:
        ``[R * P, V, C, H, W]`` images and ``[R * P, V, 1, 2]`` points (one pixel each)."""
        refs, pts = self.references, self.reference_points
        r, v, c, h, w = refs.shape
        p = pts.shape[2]
        images = refs.unsqueeze(1).expand(r, p, v, c, h, w).reshape(r * p, v, c, h, w)
        return self._moved_to_estimate(images, pts.permute(0, 2, 1, 3).reshape(r * p, v, 1, 2))

    def _estimate(self, observation: Observation) -> TrackEstimate:
        h, w = observation.images.shape[-2:]
        r, v, p, _ = self.reference_points.shape
        if self.yaw_hypotheses is not None:
            sets = self._turned_sources(observation)
        else:
            sets = []
            if self.search_centre in ("reference", "both"):
                sets.append(self.model.track(observation.images.float(), self.references, self.reference_points))
            if self.search_centre in ("tracked", "both"):
                refs, pts = self._centred()
                points, errors = self.model.track(observation.images.float(), refs, pts)  # [R * P, V, 1, ...]
                sets.append((points.view(r, p, v, 2).permute(0, 2, 1, 3), errors.view(r, p, v).permute(0, 2, 1)))
        points = clamp_to_image(torch.cat([s[0] for s in sets]), h, w)  # [R', V, P, 2]
        errors = torch.cat([s[1] for s in sets])  # [R', V, P]
        n = points.shape[0]
        pixels = points.permute(1, 0, 2, 3).reshape(v, n * p, 2)  # source-major along the pixel axis
        inverse = errors.clamp_min(1e-6).reciprocal().permute(1, 0, 2).reshape(v, n * p)
        estimate = TrackEstimate(pixels, None, inverse / inverse.sum())
        if self.plane_fusion:
            estimate = self._onto_planes(estimate, p, h, w)
        self.centre = fused_pixels(estimate, p)
        return TrackEstimate(self.centre.clone()) if self.fuse else estimate

    def update(self, observation, context, executed_actions) -> TrackEstimate:
        if self.references is None:
            raise RuntimeError("RegistrationTracker.update called before reset")
        return self._estimate(observation)


class OpenCVTracker(Tracker):
    """OpenCV's MIL tracker (Babenko et al. 2009) on a box around each designated pixel.

    Args:
        box_size: side of the tracked box in original image pixels.
        upscale: images are resized by this factor before tracking (48x64 is small for MIL).
    """

    def __init__(self, box_size: int = 10, upscale: int = 4) -> None:
        if box_size < 2 or upscale < 1:
            raise ValueError(f"box_size must be >= 2 and upscale >= 1; got {box_size}, {upscale}")
        self.box_size = box_size
        self.upscale = upscale
        self.trackers: list[list[Any]] = []
        self.pixels: torch.Tensor | None = None

    def _frame(self, images: torch.Tensor, view: int) -> np.ndarray:
        import cv2

        img = (images[view].permute(1, 2, 0).clamp(0, 1).cpu().numpy() * 255).astype(np.uint8)
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
        return cv2.resize(img, None, fx=self.upscale, fy=self.upscale, interpolation=cv2.INTER_LINEAR)

    def reset(self, observation, designated_pixels, goal_pixels, goal_images=None) -> TrackEstimate:
        import cv2

        v, p, _ = designated_pixels.shape
        s = self.upscale
        side = self.box_size * s
        self.trackers = []
        self.offsets: list[tuple[int, int, float, float]] = []
        for view in range(v):
            frame = self._frame(observation.images, view)
            row = []
            for i in range(p):
                r, c = (designated_pixels[view, i].float() * s).tolist()
                fh, fw = frame.shape[:2]
                x0 = min(max(int(round(c - side / 2)), 0), fw - side)  # keep the box inside the frame
                y0 = min(max(int(round(r - side / 2)), 0), fh - side)
                tracker = cv2.TrackerMIL_create()
                tracker.init(frame, (x0, y0, side, side))
                self.offsets.append((view, i, r / s - (y0 + side / 2) / s, c / s - (x0 + side / 2) / s))
                row.append(tracker)
            self.trackers.append(row)
        self.pixels = designated_pixels.clone().float()
        return TrackEstimate(self.pixels.clone())

    def update(self, observation, context, executed_actions) -> TrackEstimate:
        if self.pixels is None:
            raise RuntimeError("OpenCVTracker.update called before reset")
        s = self.upscale
        h, w = observation.images.shape[-2:]
        for view, row in enumerate(self.trackers):
            frame = self._frame(observation.images, view)
            for i, tracker in enumerate(row):
                ok, (x, y, bw, bh) = tracker.update(frame)
                if ok:  # a lost target keeps its last position
                    _, _, dr, dc = self.offsets[view * len(row) + i]  # pixel relative to its box centre
                    centre_r = (y + bh / 2) / s + dr
                    centre_c = (x + bw / 2) / s + dc
                    self.pixels[view, i] = torch.tensor([min(max(centre_r, 0), h - 1), min(max(centre_c, 0), w - 1)])
        return TrackEstimate(self.pixels.clone())


class GroundTruthTracker(Tracker):
    """Oracle: the designated objects' true projected pixels (plus each pixel's initial offset).

    ``noise_px`` turns it into a diagnostic: every update adds independent Gaussian noise of
    that standard deviation (px, per coordinate) to the true pixels, so a row measures how
    much a tracker error of a given size costs the planner, with everything else as in the
    ground-truth row (a learned tracker's error also depends on what the robot did).

    Args:
        designated_objects: object index of each designated pixel (task objects first, as in
            :class:`~vf_lightning.envs.tabletop.GroundTruth`).
        noise_px: standard deviation of the added noise (0: the exact oracle).
        noise_seed: seed of the noise, drawn afresh at each reset (the same sequence per task).
    """

    def __init__(self, designated_objects: list[int] | None = None, noise_px: float = 0.0, noise_seed: int = 0) -> None:
        if not (isinstance(noise_px, (int, float)) and noise_px >= 0 and np.isfinite(noise_px)):
            raise ValueError(f"noise_px must be a finite number of pixels >= 0, got {noise_px!r}")
        self.designated_objects = designated_objects
        self.noise_px = float(noise_px)
        self.noise_seed = int(noise_seed)
        self.generator: torch.Generator | None = None
        self.offset: torch.Tensor | None = None

    def _true(self, observation: Observation) -> torch.Tensor:
        if observation.ground_truth is None:
            raise ValueError("GroundTruthTracker needs observation.ground_truth (the simulator's GroundTruth)")
        if self.designated_objects is None:
            raise ValueError("GroundTruthTracker needs designated_objects (set by the task)")
        gt = observation.ground_truth
        points = gt.point_pixels if hasattr(gt, "point_pixels") else gt.object_pixels  # objects, then cloth points
        pix = np.asarray(points)[self.designated_objects]  # [P, V, 2]
        return torch.as_tensor(pix, dtype=torch.float32).permute(1, 0, 2)

    def reset(self, observation, designated_pixels, goal_pixels, goal_images=None) -> TrackEstimate:
        self.offset = designated_pixels.float() - self._true(observation)
        self.generator = torch.Generator().manual_seed(self.noise_seed)
        return TrackEstimate(designated_pixels.clone().float())

    def update(self, observation, context, executed_actions) -> TrackEstimate:
        if self.offset is None:
            raise RuntimeError("GroundTruthTracker.update called before reset")
        h, w = observation.images.shape[-2:]
        pix = self._true(observation) + self.offset
        if self.noise_px > 0:
            pix = pix + self.noise_px * torch.randn(pix.shape, generator=self.generator)
        return TrackEstimate(clamp_to_image(pix, h, w))


#: the trackers :func:`build_tracker` builds, by name
TRACKERS: dict[str, type[Tracker]] = {
    "predictor": PredictorTracker,
    "registration": RegistrationTracker,
    "opencv": OpenCVTracker,
    "ground_truth": GroundTruthTracker,
}


def tracker_option_names(name: str) -> set[str]:
    """The keyword options of tracker ``name`` (its constructor's arguments but the model,
    predictor and designated objects, which :func:`build_tracker` passes itself)."""
    return set(inspect.signature(TRACKERS[name].__init__).parameters) - {"self", "model", "predictor", "designated_objects"}


def build_tracker(
    name: str,
    predictor: Predictor | None = None,
    registration: RegistrationModel | None = None,
    designated_objects: list[int] | None = None,
    **kwargs: Any,
) -> Tracker:
    """A tracker by name: ``predictor``, ``registration``, ``opencv`` or ``ground_truth``."""
    if name == "predictor":
        if predictor is None:
            raise ValueError("tracker 'predictor' needs the planning predictor")
        unknown = sorted(set(kwargs) - tracker_option_names("predictor"))
        if unknown:
            raise ValueError(f"tracker 'predictor' takes only the option 'pixel_sigma'; got {unknown}")
        return PredictorTracker(predictor, **kwargs)
    if name == "registration":
        if registration is None:
            raise ValueError("tracker 'registration' needs a registration model (registration checkpoint in the config)")
        return RegistrationTracker(registration, **kwargs)
    if name == "opencv":
        return OpenCVTracker(**kwargs)
    if name == "ground_truth":
        return GroundTruthTracker(designated_objects, **kwargs)
    raise ValueError(f"unknown tracker {name!r}; expected one of 'predictor', 'registration', 'opencv', 'ground_truth'")
