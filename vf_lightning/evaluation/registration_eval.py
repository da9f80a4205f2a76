"""Registration accuracy against the simulator's ground truth (paper §4.2, issue 6).

For held-out play-data trajectories the simulator recorded where each object's reference point
projects in every camera (``ground_truth/object_pixels [T, N, V, 2]``, visibility
``object_visible [T, N, V]``). For a frame gap ``h`` each evaluation pair is
``(trajectory, t, view, object)`` with the object visible in frames ``t`` and ``t + h``: the
point ``d_t`` is marked in the reference ``I_t`` and must be found in the current image
``I_{t+h}``. Methods:

* ``network``: ``d_t + median F_{t <- t+h}`` with ``F = R(I_{t+h}, I_t)`` (:func:`locate`);
* ``network_sequential``: the network chained through the frames in between, like the
  sequential trackers: ``d_{s+1} = locate(d_s, R(I_{s+1}, I_s))`` for ``s = t .. t+h-1``
  (the information MIL gets, and what a closed-loop controller has: it sees every frame);
* ``identity``: ``d_t`` (no motion);
* ``mil``: OpenCV's MIL tracker (Babenko et al. 2009, the paper's baseline), initialised on a
  box around ``d_t`` in ``I_t`` and updated on every frame ``t+1 .. t+h`` (sequential
  tracking, its natural use, which sees more frames than the network);
* ``lk``: pyramidal Lucas-Kanade (``cv2.calcOpticalFlowPyrLK``) on the point, also sequential.

The error is the Euclidean pixel distance to the true ``d_{t+h}``. Objects stand still in most
play-data pairs (the arm rarely pushes them), where ``identity`` is exact; results are therefore
reported separately for pairs whose object moved at least ``moving_threshold`` pixels and for
the rest (static pairs may be subsampled, see ``max_static_pairs_per_gap``).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import torch

from vf_lightning.models.registration import RegistrationNetwork, clamp_to_image, locate

__all__ = [
    "METHODS",
    "EvalPairs",
    "RegistrationReport",
    "collect_pairs",
    "evaluate_registration",
    "format_report",
    "load_heldout",
    "locate_sequential",
    "track_lk",
    "track_mil",
]

METHODS = ("network", "network_sequential", "identity", "mil", "lk")


@dataclass
class HeldoutTrajectory:
    """One held-out trajectory: ``images [T, V, H, W, 3]`` uint8, GT ``pixels [T, N, V, 2]``, ``visible [T, N, V]``."""

    name: str
    images: np.ndarray
    pixels: np.ndarray
    visible: np.ndarray


def load_heldout(
    data_dir: str | os.PathLike,
    val_fraction: float = 0.1,
    seed: int = 0,
    max_trajectories: int | None = None,
    include_distractors: bool = False,
) -> list[HeldoutTrajectory]:
    """The validation trajectories of :class:`~vf_lightning.data.datamodule.PlayDataModule`.

    Uses the DataModule's own split (``val_fraction``, ``seed``), so these trajectories were
    never seen in training with the same data settings.

    Args:
        data_dir: play-data directory (manifest + shards) with ground truth.
        val_fraction: the training run's validation fraction.
        seed: the training run's data seed.
        max_trajectories: keep only the first this many.
        include_distractors: also evaluate distractor objects.

    Returns:
        The held-out trajectories with images of all stored views.
    """
    from vf_lightning.data.datamodule import PlayDataModule
    from vf_lightning.data.store import read_trajectory

    dm = PlayDataModule(
        data_dir=str(data_dir),
        context_frames=1,
        horizon=1,
        val_fraction=val_fraction,
        seed=seed,
        num_workers=0,
        verify_checksums=False,
    )
    dm.setup("validate")
    refs = dm.val_trajectories[:max_trajectories] if max_trajectories else dm.val_trajectories
    if not refs:
        raise ValueError(f"{data_dir} has no held-out trajectories with val_fraction={val_fraction}")
    out = []
    for shard, key, _length in refs:
        with h5py.File(Path(data_dir) / shard, "r") as fh:
            data = read_trajectory(fh[key], ground_truth=True)
        gt = data["ground_truth"]
        if "object_pixels" not in gt or "object_visible" not in gt:
            raise ValueError(f"{shard}/{key} has no ground_truth/object_pixels or object_visible")
        keep = np.ones(gt["object_pixels"].shape[1], dtype=bool)
        if not include_distractors and "is_distractor" in gt:
            keep = ~np.asarray(gt["is_distractor"][0], dtype=bool)
        out.append(
            HeldoutTrajectory(
                name=f"{shard}/{key}",
                images=np.asarray(data["images"]),
                pixels=np.asarray(gt["object_pixels"], dtype=np.float64)[:, keep],
                visible=np.asarray(gt["object_visible"], dtype=bool)[:, keep],
            )
        )
    return out


@dataclass
class EvalPairs:
    """Evaluation pairs of one gap ``h``; arrays of length ``K`` (one entry per pair).

    Attributes:
        gap: ``h``.
        trajectory, start, view, obj: which trajectory, frame ``t``, camera and object.
        reference_points: ``[K, 2]`` true ``d_t`` (row, col).
        target_points: ``[K, 2]`` true ``d_{t+h}``.
        moving: ``[K]`` bool, the object moved at least the threshold.
    """

    gap: int
    trajectory: np.ndarray
    start: np.ndarray
    view: np.ndarray
    obj: np.ndarray
    reference_points: np.ndarray
    target_points: np.ndarray
    moving: np.ndarray

    def __len__(self) -> int:
        return len(self.start)

    def subset(self, keep: np.ndarray) -> EvalPairs:
        """The pairs selected by ``keep`` (a boolean mask or an index array)."""
        fields = ("trajectory", "start", "view", "obj", "reference_points", "target_points", "moving")
        return EvalPairs(self.gap, *(getattr(self, f)[keep] for f in fields))


def collect_pairs(
    trajectories: Sequence[HeldoutTrajectory],
    gap: int,
    moving_threshold: float = 1.0,
    max_static_pairs: int | None = None,
    border: float = 0.0,
    seed: int = 0,
) -> EvalPairs:
    """All ``(trajectory, t, view, object)`` with the object visible at ``t`` and ``t + gap``.

    Args:
        trajectories: from :func:`load_heldout`.
        gap: frame gap ``h`` >= 1.
        moving_threshold: GT displacement (px) from which a pair counts as moving.
        max_static_pairs: keep at most this many static pairs (seeded random choice); moving
            pairs are always kept.
        border: drop pairs whose points lie closer than this to the image border.
        seed: seed of the static subsample.
    """
    if gap < 1:
        raise ValueError(f"gap must be >= 1, got {gap}")
    rows: dict[str, list[Any]] = {k: [] for k in ("trajectory", "start", "view", "obj", "ref", "tgt")}
    for i, traj in enumerate(trajectories):
        t_len, _n, _v = traj.visible.shape
        h, w = traj.images.shape[2:4]
        for t in range(t_len - gap):
            both = traj.visible[t] & traj.visible[t + gap]  # [N, V]
            for obj, view in zip(*np.nonzero(both)):
                ref, tgt = traj.pixels[t, obj, view], traj.pixels[t + gap, obj, view]
                pts = np.stack((ref, tgt))
                if (pts[:, 0] < border).any() or (pts[:, 0] > h - 1 - border).any():
                    continue
                if (pts[:, 1] < border).any() or (pts[:, 1] > w - 1 - border).any():
                    continue
                for key, value in zip(rows, (i, t, view, obj, ref, tgt)):
                    rows[key].append(value)
    if not rows["start"]:
        raise ValueError(f"no pair with a visible object at gap {gap} in {len(trajectories)} trajectories")
    ref = np.asarray(rows["ref"], dtype=np.float64)
    tgt = np.asarray(rows["tgt"], dtype=np.float64)
    moving = np.linalg.norm(tgt - ref, axis=-1) >= moving_threshold
    keep = np.ones(len(ref), dtype=bool)
    static = np.nonzero(~moving)[0]
    if max_static_pairs is not None and len(static) > max_static_pairs:
        rng = np.random.default_rng([seed, gap])
        drop = rng.choice(static, len(static) - max_static_pairs, replace=False)
        keep[drop] = False
    return EvalPairs(
        gap=gap,
        trajectory=np.asarray(rows["trajectory"])[keep],
        start=np.asarray(rows["start"])[keep],
        view=np.asarray(rows["view"])[keep],
        obj=np.asarray(rows["obj"])[keep],
        reference_points=ref[keep],
        target_points=tgt[keep],
        moving=moving[keep],
    )


# -------------------------------------------------------------------------------- methods
@torch.no_grad()
def _locate_network(
    network: RegistrationNetwork,
    trajectories: Sequence[HeldoutTrajectory],
    pairs: EvalPairs,
    window: int,
    batch_size: int,
    device: torch.device,
) -> np.ndarray:
    """Network estimates ``[K, 2]``: each distinct image pair is registered once."""
    keys = list(zip(pairs.trajectory.tolist(), pairs.start.tolist(), pairs.view.tolist()))
    unique = sorted(set(keys))
    index = {k: i for i, k in enumerate(unique)}
    owner = np.array([index[k] for k in keys])
    out = np.zeros((len(pairs), 2))
    for lo in range(0, len(unique), batch_size):
        chunk = unique[lo : lo + batch_size]
        cur = np.stack([trajectories[i].images[t + pairs.gap, v] for i, t, v in chunk])
        ref = np.stack([trajectories[i].images[t, v] for i, t, v in chunk])
        to = lambda x: torch.from_numpy(x).to(device).permute(0, 3, 1, 2).float().div(255.0)  # noqa: E731
        flows = network.register(to(cur), to(ref))
        members = [np.nonzero(owner == lo + j)[0] for j in range(len(chunk))]
        p_max = max(len(m) for m in members)
        points = torch.zeros(len(chunk), p_max, 2, device=device)
        for j, m in enumerate(members):
            points[j, : len(m)] = torch.from_numpy(pairs.reference_points[m]).float()
            points[j, len(m) :] = points[j, 0]
        located = locate(points, flows, window).cpu().numpy()
        for j, m in enumerate(members):
            out[m] = located[j, : len(m)]
    return out


@torch.no_grad()
def _consecutive_flows(
    network: RegistrationNetwork,
    trajectories: Sequence[HeldoutTrajectory],
    batch_size: int,
    device: torch.device,
) -> list[torch.Tensor]:
    """``F_{s <- s+1} = R(I_{s+1}, I_s)`` of every trajectory: ``[T-1, V, 2, H, W]`` each (CPU)."""
    out = []
    for traj in trajectories:
        t_len, v, h, w, _ = traj.images.shape
        imgs = torch.from_numpy(traj.images).permute(0, 1, 4, 2, 3).float().div(255.0)
        cur = imgs[1:].reshape(-1, 3, h, w)
        ref = imgs[:-1].reshape(-1, 3, h, w)
        flows = [
            network.register(cur[lo : lo + batch_size].to(device), ref[lo : lo + batch_size].to(device)).cpu()
            for lo in range(0, len(cur), batch_size)
        ]
        out.append(torch.cat(flows).reshape(t_len - 1, v, 2, h, w))
    return out


def _locate_network_sequential(
    flows: list[torch.Tensor], pairs: EvalPairs, window: int
) -> np.ndarray:
    """Chain :func:`locate` through the consecutive flows ``t .. t+h`` of each pair: ``[K, 2]``.

    A point that a flow carries out of the image is stopped at the border (the object is at
    the edge of the view), as a tracker's box would be, so the chain can go on.
    """
    points = torch.from_numpy(pairs.reference_points).float()[:, None]  # [K, 1, 2]
    for j in range(pairs.gap):
        step = torch.stack(
            [flows[i][t + j, v] for i, t, v in zip(pairs.trajectory, pairs.start, pairs.view)]
        )
        points = clamp_to_image(locate(points, step, window), *step.shape[-2:])
    return points[:, 0].numpy().astype(np.float64)


def _bgr_upscaled(image: np.ndarray, upscale: int) -> np.ndarray:
    import cv2

    bgr = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2BGR)
    return cv2.resize(bgr, None, fx=upscale, fy=upscale, interpolation=cv2.INTER_LINEAR) if upscale > 1 else bgr


def track_mil(frames: np.ndarray, point: np.ndarray, box_size: int = 10, upscale: int = 4) -> np.ndarray:
    """Track ``point`` through ``frames`` with OpenCV's MIL tracker (``cv2.TrackerMIL``).

    Args:
        frames: ``[L, H, W, 3]`` uint8 RGB; the point is marked in ``frames[0]``.
        point: ``(row, col)`` in ``frames[0]``.
        box_size: side of the tracked box in original pixels, centred on the point.
        upscale: frames are enlarged by this factor first (MIL needs more than 48x64 pixels).

    Returns:
        ``(row, col)`` in ``frames[-1]``: the point moved with the box; when the tracker
        reports a loss it keeps its last position.
    """
    import cv2

    if box_size < 2 or upscale < 1:
        raise ValueError(f"need box_size >= 2 and upscale >= 1, got {box_size}, {upscale}")
    first = _bgr_upscaled(frames[0], upscale)
    big_h, big_w = first.shape[:2]
    side = min(box_size * upscale, big_h - 1, big_w - 1)
    r, c = float(point[0]) * upscale, float(point[1]) * upscale
    # MIL refuses boxes that leave the image: shift the box inside (the point moves with it).
    x0 = min(max(int(round(c - side / 2)), 0), big_w - 1 - side)
    y0 = min(max(int(round(r - side / 2)), 0), big_h - 1 - side)
    tracker = cv2.TrackerMIL.create()
    tracker.init(first, (x0, y0, side, side))
    dx = dy = 0.0
    for frame in frames[1:]:
        ok, (x, y, _bw, _bh) = tracker.update(_bgr_upscaled(frame, upscale))
        if ok:
            dx, dy = x - x0, y - y0
    h, w = frames.shape[1:3]
    return np.array([min(max(point[0] + dy / upscale, 0), h - 1), min(max(point[1] + dx / upscale, 0), w - 1)])


def track_lk(frames: np.ndarray, point: np.ndarray, window: int = 9, levels: int = 2, upscale: int = 1) -> np.ndarray:
    """Track ``point`` through ``frames`` with pyramidal Lucas-Kanade (``cv2.calcOpticalFlowPyrLK``).

    Args:
        frames: ``[L, H, W, 3]`` uint8 RGB; the point is marked in ``frames[0]``.
        point: ``(row, col)`` in ``frames[0]``.
        window: LK window side (pixels of the upscaled frames).
        levels: pyramid levels above the base.
        upscale: enlarge frames by this factor first.

    Returns:
        ``(row, col)`` in ``frames[-1]``; a lost point keeps its last position.
    """
    import cv2

    grey = [cv2.cvtColor(_bgr_upscaled(f, upscale), cv2.COLOR_BGR2GRAY) for f in frames]
    p = np.array([[[point[1] * upscale, point[0] * upscale]]], dtype=np.float32)
    for prev, nxt in zip(grey[:-1], grey[1:]):
        q, status, _err = cv2.calcOpticalFlowPyrLK(prev, nxt, p, None, winSize=(window, window), maxLevel=levels)
        if status is not None and status.ravel()[0] == 1 and np.isfinite(q).all():
            p = q
    h, w = frames.shape[1:3]
    x, y = p[0, 0] / upscale
    return np.array([min(max(float(y), 0), h - 1), min(max(float(x), 0), w - 1)])


def locate_sequential(trajectories, pairs: EvalPairs, method: str, options: dict[str, Any]) -> np.ndarray:
    """``[K, 2]`` estimates of a sequential tracker (``"mil"`` or ``"lk"``) run through ``t .. t+h``."""
    fn = track_mil if method == "mil" else track_lk
    out = np.zeros((len(pairs), 2))
    for k in range(len(pairs)):
        traj = trajectories[pairs.trajectory[k]]
        t, v = pairs.start[k], pairs.view[k]
        out[k] = fn(traj.images[t : t + pairs.gap + 1, v], pairs.reference_points[k], **options)
    return out


# -------------------------------------------------------------------------------- report
@dataclass
class RegistrationReport:
    """Mean pixel errors per method and gap, for moving and static pairs.

    Attributes:
        gaps: evaluated ``h``.
        methods: evaluated method names.
        moving_error / static_error: ``{method: {h: mean error}}`` (``nan`` when no pair).
        moving_median: ``{method: {h: median error}}`` on moving pairs.
        moving_stderr: ``{method: {h: standard error of the mean error}}`` on moving pairs.
        moving_count / static_count: ``{h: number of pairs}``.
        mean_motion: ``{h: mean GT displacement of the moving pairs}``.
        seconds: wall time per method.
    """

    gaps: list[int]
    methods: list[str]
    moving_error: dict[str, dict[int, float]] = field(default_factory=dict)
    static_error: dict[str, dict[int, float]] = field(default_factory=dict)
    moving_median: dict[str, dict[int, float]] = field(default_factory=dict)
    moving_stderr: dict[str, dict[int, float]] = field(default_factory=dict)
    moving_count: dict[int, int] = field(default_factory=dict)
    static_count: dict[int, int] = field(default_factory=dict)
    mean_motion: dict[int, float] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {
            "gaps": self.gaps,
            "methods": self.methods,
            "moving_error": self.moving_error,
            "static_error": self.static_error,
            "moving_median": self.moving_median,
            "moving_stderr": self.moving_stderr,
            "moving_count": self.moving_count,
            "static_count": self.static_count,
            "mean_motion": self.mean_motion,
            "seconds": self.seconds,
        }


def _mean(x: np.ndarray) -> float:
    return float(x.mean()) if len(x) else math.nan


def evaluate_registration(
    trajectories: Sequence[HeldoutTrajectory],
    network: RegistrationNetwork | None,
    gaps: Sequence[int] = tuple(range(1, 9)),
    methods: Sequence[str] = METHODS,
    window: int = 2,
    moving_threshold: float = 1.0,
    max_static_pairs_per_gap: int | None = 200,
    max_moving_pairs_per_gap: int | None = None,
    mil_box_size: int = 10,
    mil_upscale: int = 4,
    lk_window: int = 9,
    lk_upscale: int = 2,
    batch_size: int = 64,
    device: str | torch.device = "cpu",
    seed: int = 0,
) -> RegistrationReport:
    """Mean pixel error of each method for each gap, on the same pairs.

    Args:
        trajectories: held-out trajectories (:func:`load_heldout`).
        network: the trained registration network (needed when ``"network"`` is evaluated).
        gaps: frame gaps ``h``.
        methods: any of :data:`METHODS`.
        window: median window half width of :func:`locate`.
        moving_threshold: displacement (px) from which a pair is "moving".
        max_static_pairs_per_gap: subsample of static pairs per gap (``None`` = all).
        max_moving_pairs_per_gap: subsample of moving pairs per gap (``None`` = all).
        mil_box_size, mil_upscale: MIL box side (px) and image upscaling.
        lk_window, lk_upscale: Lucas-Kanade window and image upscaling.
        batch_size: image pairs per network call.
        device: where the network runs.
        seed: seed of the subsamples.

    Returns:
        A :class:`RegistrationReport`.
    """
    import time

    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise ValueError(f"unknown methods {unknown}; expected any of {METHODS}")
    needs_net = [m for m in methods if m.startswith("network")]
    if needs_net and network is None:
        raise ValueError(f"{needs_net}: each needs a registration network")
    device = torch.device(device)
    if network is not None:
        network = network.to(device).eval()
    report = RegistrationReport(gaps=[int(g) for g in gaps], methods=list(methods))
    consecutive = None
    if "network_sequential" in methods:
        t0 = time.perf_counter()
        consecutive = _consecutive_flows(network, trajectories, batch_size, device)
        report.seconds["network_sequential"] = time.perf_counter() - t0
    for m in methods:
        report.moving_error[m], report.static_error[m], report.moving_median[m] = {}, {}, {}
        report.moving_stderr[m] = {}
        report.seconds.setdefault(m, 0.0)
    for gap in report.gaps:
        pairs = collect_pairs(trajectories, gap, moving_threshold, max_static_pairs_per_gap, seed=seed)
        if max_moving_pairs_per_gap is not None and pairs.moving.sum() > max_moving_pairs_per_gap:
            rng = np.random.default_rng([seed, gap, 1])
            moving_idx = np.nonzero(pairs.moving)[0]
            drop = rng.choice(moving_idx, len(moving_idx) - max_moving_pairs_per_gap, replace=False)
            keep = np.ones(len(pairs), dtype=bool)
            keep[drop] = False
            pairs = pairs.subset(keep)
        report.moving_count[gap] = int(pairs.moving.sum())
        report.static_count[gap] = int((~pairs.moving).sum())
        motion = np.linalg.norm(pairs.target_points - pairs.reference_points, axis=-1)
        report.mean_motion[gap] = _mean(motion[pairs.moving])
        for method in methods:
            t0 = time.perf_counter()
            if method == "network":
                est = _locate_network(network, trajectories, pairs, window, batch_size, device)
            elif method == "network_sequential":
                est = _locate_network_sequential(consecutive, pairs, window)
            elif method == "identity":
                est = pairs.reference_points.copy()
            elif method == "mil":
                est = locate_sequential(trajectories, pairs, "mil", {"box_size": mil_box_size, "upscale": mil_upscale})
            else:
                est = locate_sequential(trajectories, pairs, "lk", {"window": lk_window, "upscale": lk_upscale})
            report.seconds[method] += time.perf_counter() - t0
            err = np.linalg.norm(est - pairs.target_points, axis=-1)
            report.moving_error[method][gap] = _mean(err[pairs.moving])
            report.static_error[method][gap] = _mean(err[~pairs.moving])
            report.moving_median[method][gap] = float(np.median(err[pairs.moving])) if pairs.moving.any() else math.nan
            moving = err[pairs.moving]
            report.moving_stderr[method][gap] = float(moving.std(ddof=1) / math.sqrt(len(moving))) if len(moving) > 1 else math.nan
    return report


def format_report(report: RegistrationReport) -> str:
    """Markdown tables of the report (moving pairs first)."""
    lines = []
    for title, table in (
        ("mean pixel error, moving pairs", report.moving_error),
        ("standard error of the mean, moving pairs", report.moving_stderr),
        ("median pixel error, moving pairs", report.moving_median),
        ("mean pixel error, static pairs", report.static_error),
    ):
        lines += [f"### {title}", "", "| method | " + " | ".join(f"h={g}" for g in report.gaps) + " |"]
        lines.append("|---" * (len(report.gaps) + 1) + "|")
        for method in report.methods:
            lines.append(f"| {method} | " + " | ".join(f"{table[method][g]:.2f}" for g in report.gaps) + " |")
        lines.append("")
    lines.append("| pairs | " + " | ".join(f"h={g}" for g in report.gaps) + " |")
    lines.append("|---" * (len(report.gaps) + 1) + "|")
    lines.append("| moving | " + " | ".join(str(report.moving_count[g]) for g in report.gaps) + " |")
    lines.append("| static | " + " | ".join(str(report.static_count[g]) for g in report.gaps) + " |")
    lines.append("| mean motion (px) | " + " | ".join(f"{report.mean_motion[g]:.2f}" for g in report.gaps) + " |")
    lines.append("")
    lines.append("seconds per method: " + ", ".join(f"{m} {s:.1f}" for m, s in report.seconds.items()))
    return "\n".join(lines)
