"""Relative-arrangement tasks for meta-training the few-shot goal classifier (paper §VII-C).

A *task* is "object A lies in compass direction ``d`` of object B" for one pair of L-blocks
(``d`` ∈ E, NE, N, NW, W, SW, S, SE; E = world +x, N = world +y, i.e. right / away from the
front camera). For every pair we render many images of the two blocks in random relative
positions, random absolute positions and yaws, the arm at a random pose (it must not matter),
and randomly placed distractor cylinders in about a third of the images; labelling an image by
its arrangement gives positives and negatives for all 8 tasks of the pair.

Images come from the real tabletop environment (:mod:`vf_lightning.envs.tabletop`): a
``TabletopEnv`` with two blocks draws the pair's shapes and colours at ``reset(seed)``; the
poses of the blocks, the distractors and the gripper are then written straight into the
physics (``qpos`` + ``mj_forward``, no stepping, so nothing moves) and the configured cameras
render the frame. Configurations where a block's reference point is out of frame or occluded
(e.g. by the arm) in the classifier's camera are redrawn, so every label is visible.

Storage: one HDF5 file per split (``train.h5`` with the ``train`` object split, ``val.h5``
with held-out objects by default), written under a temporary name and renamed when complete;
its ``spec`` attribute records every generation setting, and a file whose spec differs from
the requested one is refused with the differing keys named. Layout::

    images           [N, V, H, W, 3] uint8   (V = len(cameras))
    pair             [N] int32               object pair (scene) index
    direction        [N] int8                index into DIRECTIONS of A relative to B
    num_distractors  [N] int8                distractors in the image (0 in ~2/3)
    object_xy        [N, 2, 2] float32       A and B reference points (m)
    object_yaw       [N, 2] float32
    distractor_xy    [N, D, 2] float32       NaN where absent
    gripper          [N, 5] float32          x, y, z, yaw, opening
    object_pixels    [N, 2, V, 2] float32    (row, col) of A and B in every camera

:class:`RelativeTasksDataModule` samples meta-batches: per task ``K`` support positives, and a
query set of held-out positives and negatives (negatives = the same pair in other
arrangements, the hard and relevant case: the planner scores futures of the same scene).
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import torch
from lightning.pytorch import LightningDataModule
from torch.utils.data import DataLoader, Dataset

from vf_lightning.envs.arrangements import DEFAULT_MIN_GAP, DIRECTIONS, place_arrangement
from vf_lightning.envs.config import TabletopConfig

__all__ = [
    "DIRECTIONS",
    "SCENE_SETTINGS",
    "RelativeImages",
    "RelativeSpec",
    "RelativeTaskDataset",
    "RelativeTasksDataModule",
    "direction_of",
    "generate_relative_dataset",
    "load_relative_dataset",
    "spec_differences",
]

log = logging.getLogger(__name__)

_FORMAT_VERSION = 1

#: The :class:`~vf_lightning.envs.config.TabletopConfig` fields a relative data set may set
#: (``RelativeSpec.scene``): how its images look. The poses are written into the physics
#: directly, so the scene's dynamics (friction, forces) play no part.
SCENE_SETTINGS: tuple[str, ...] = ("camera_placements", "headlight_ambient", "headlight_diffuse", "light_diffuse")


def direction_of(offset_xy: np.ndarray) -> np.ndarray:
    """Compass index (into :data:`DIRECTIONS`) of offsets ``[..., 2]`` (A − B, metres) -> ``[...]`` int."""
    angle = np.arctan2(offset_xy[..., 1], offset_xy[..., 0])
    return (np.round(angle / (np.pi / 4)).astype(np.int64)) % 8


@dataclass
class RelativeSpec:
    """Every setting of one generated split; stored in the file and compared on reuse.

    Attributes:
        num_pairs: object pairs (scenes); every pair gives 8 tasks.
        images_per_direction: images per pair and direction; must cover the support and
            query positives of a task (``>= support_size + query_positives``).
        object_split: ``"train"`` or ``"heldout"`` block shapes/colours of the environment.
        cameras: cameras rendered (the ``V`` axis), names from ``vf_lightning.envs.config``.
        image_height: image height H.
        image_width: image width W.
        distractor_fraction: fraction of images with distractors (paper: about a third).
        max_distractors: distractors per such image are drawn from 1..max_distractors.
        distance_range: (min, max) distance between the blocks' reference points (m).
        angle_jitter_deg: the A−B angle is the direction's angle ± U(0, this) (< 22.5, so
            every label is unambiguous).
        gripper_height_range: (min, max) fingertip height of the randomly placed arm (m);
            above the blocks so the arm never intersects them.
        visible_camera: camera in which both blocks must be visible (``None``: the first).
        seed: base seed; pair ``p`` uses ``seed * 100_003 + p``.
        far_per_pair: images per pair with the blocks ``far_distance_range`` apart in a
            random direction, stored with direction ``-1``: negatives of every task of the
            pair ("in the right direction but not next to each other"; the relative
            benchmark's success needs 0.05-0.2 m, and its tasks start up to 0.45 m apart).
            Rendered after the pair's direction images, so 0 reproduces older files.
        far_distance_range: (min, max) distance of those images (m).
        object_scale: the environment's ``object_scale`` (block arm lengths and width).
        object_two_tone: the environment's ``object_two_tone`` (darker short arm).
        min_gap: smallest distance (m) between the two blocks' footprints; closer
            configurations are redrawn (:func:`~vf_lightning.envs.arrangements.place_arrangement`).
        scene: :data:`SCENE_SETTINGS` to render with (``{}``: the environment's defaults), e.g.
            ``{"camera_placements": {"front": {...}}, "headlight_diffuse": 0.3}``: set them as
            the suite the classifier will judge sets its ``env``. The spec records the settings
            that differ from the defaults, and none when all are defaults (as files rendered
            before this setting existed, which therefore still match).

    A file whose spec lacks ``far_per_pair``, ``object_scale``, ``object_two_tone`` or
    ``min_gap`` was rendered before it existed: it reads as
    :data:`_BEFORE_FIELD`'s value (``object_scale`` 1.0 and flat colours before those settings
    were recorded, no footprint check), so such a file is refused against today's defaults.
    """

    num_pairs: int = 40
    images_per_direction: int = 12
    object_split: str = "train"
    cameras: tuple[str, ...] = ("front",)
    image_height: int = 48
    image_width: int = 64
    distractor_fraction: float = 1.0 / 3.0
    max_distractors: int = 2
    distance_range: tuple[float, float] = (0.12, 0.2)
    angle_jitter_deg: float = 15.0
    gripper_height_range: tuple[float, float] = (0.07, 0.15)
    visible_camera: str | None = None
    seed: int = 0
    version: int = field(default=_FORMAT_VERSION)
    far_per_pair: int = 0
    far_distance_range: tuple[float, float] = (0.25, 0.45)
    object_scale: float = 1.5
    object_two_tone: bool = True
    min_gap: float = DEFAULT_MIN_GAP
    scene: dict[str, Any] = field(default_factory=dict)

    def validate(self) -> None:
        """Raise ``ValueError`` naming an impossible setting."""
        if self.num_pairs < 1:
            raise ValueError(f"num_pairs must be >= 1, got {self.num_pairs!r}")
        if self.images_per_direction < 1:
            raise ValueError(f"images_per_direction must be >= 1, got {self.images_per_direction!r}")
        if self.object_split not in ("train", "heldout"):
            raise ValueError(f"object_split must be 'train' or 'heldout', got {self.object_split!r}")
        if not 0.0 <= self.distractor_fraction <= 1.0:
            raise ValueError(f"distractor_fraction must be in [0, 1], got {self.distractor_fraction!r}")
        if not 0 <= self.max_distractors <= 4:
            raise ValueError(f"max_distractors must be in 0..4, got {self.max_distractors!r}")
        if self.distractor_fraction > 0 and self.max_distractors == 0:
            raise ValueError(
                f"distractor_fraction={self.distractor_fraction!r} > 0 needs max_distractors >= 1"
            )
        lo, hi = self.distance_range
        if not 0 < lo <= hi:
            raise ValueError(f"distance_range must satisfy 0 < min <= max, got {self.distance_range!r}")
        if not 0 <= self.angle_jitter_deg < 22.5:
            raise ValueError(f"angle_jitter_deg must be in [0, 22.5), got {self.angle_jitter_deg!r}")
        zlo, zhi = self.gripper_height_range
        if not 0 < zlo <= zhi:
            raise ValueError(f"gripper_height_range must satisfy 0 < min <= max, got {self.gripper_height_range!r}")
        if self.far_per_pair < 0:
            raise ValueError(f"far_per_pair must be >= 0, got {self.far_per_pair!r}")
        flo, fhi = self.far_distance_range
        if not self.distance_range[1] < flo <= fhi:
            raise ValueError(
                f"far_distance_range must satisfy distance_range max ({self.distance_range[1]}) < min <= max, "
                f"got {self.far_distance_range!r}"
            )
        if self.visible_camera is not None and self.visible_camera not in self.cameras:
            raise ValueError(f"visible_camera={self.visible_camera!r} is not in cameras={list(self.cameras)}")
        if not 0.25 <= self.object_scale <= 3.0:  # TabletopConfig's range; also refuses NaN
            raise ValueError(f"object_scale must be in [0.25, 3.0], got {self.object_scale!r}")
        if not self.min_gap >= 0:
            raise ValueError(f"min_gap must be >= 0 (m between the footprints), got {self.min_gap!r}")
        self.scene_settings()  # raises on an unknown or impossible scene setting

    def scene_settings(self) -> dict[str, Any]:
        """:attr:`scene` in its recorded form (JSON): the settings that differ from the
        environment's defaults, camera placements as ``{camera: {position, target, fovy}}`` for
        the moved cameras among :attr:`cameras` only.

        Raises:
            ValueError: ``scene`` is not a mapping, names a field outside
                :data:`SCENE_SETTINGS`, or holds an impossible value (the error names it).
        """
        if not isinstance(self.scene, dict):
            raise ValueError(f"scene must map {list(SCENE_SETTINGS)} to values, got {self.scene!r}")
        unknown = sorted(set(self.scene) - set(SCENE_SETTINGS))
        if unknown:
            raise ValueError(f"scene names {unknown}; a relative data set may set only {list(SCENE_SETTINGS)}")
        try:
            config = TabletopConfig(cameras=tuple(self.cameras), **self.scene)
            config.validate()
        except (TypeError, ValueError) as exc:
            raise ValueError(f"scene={self.scene!r}: {exc}") from exc
        recorded = config.recorded_settings()
        if "camera_placements" in recorded:  # the cameras that render: another camera's placement changes no image
            placements = {n: p for n, p in recorded["camera_placements"].items() if n in self.cameras}
            recorded["camera_placements"] = placements
            if not placements:
                del recorded["camera_placements"]
        return {k: recorded[k] for k in SCENE_SETTINGS if k in recorded}

    def env_settings(self) -> dict[str, Any]:
        """The scene the images were rendered in, as a play-data spec's ``env`` section names it
        (what :func:`vf_lightning.envs.config.scene_differences` compares with a suite's env),
        and ``view``: the camera the models are trained on (:attr:`visible_camera`)."""
        return {
            "cameras": list(self.cameras),
            "view": self.visible_camera or self.cameras[0],
            "image_height": self.image_height,
            "image_width": self.image_width,
            "object_scale": self.object_scale,
            "object_two_tone": self.object_two_tone,
            **self.scene_settings(),
        }

    def as_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["cameras"] = list(self.cameras)
        d["distance_range"] = list(self.distance_range)
        d["gripper_height_range"] = list(self.gripper_height_range)
        d["far_distance_range"] = list(self.far_distance_range)
        scene = self.scene_settings()
        if scene:
            d["scene"] = scene
        else:  # the defaults: as files rendered before the setting existed
            del d["scene"]
        return d


#: What a spec setting was before it was recorded (files rendered then do not name it): the
#: values that reproduce those files.
_BEFORE_FIELD: dict[str, Any] = {
    "far_per_pair": 0,
    "far_distance_range": list(RelativeSpec.far_distance_range),
    "object_scale": 1.0,
    "object_two_tone": False,
    "min_gap": 0.0,
}


def spec_differences(stored: dict[str, Any], wanted: dict[str, Any]) -> list[str]:
    """``["key: stored=... wanted=..."]`` for every setting that differs."""
    keys = sorted(set(stored) | set(wanted))
    return [f"{k}: stored={stored.get(k)!r} wanted={wanted.get(k)!r}" for k in keys if stored.get(k) != wanted.get(k)]


def _env_for(spec: RelativeSpec):
    from vf_lightning.envs.tabletop import make_env

    return make_env(
        num_objects=2,
        num_distractors=spec.max_distractors,
        object_split=spec.object_split,
        cameras=tuple(spec.cameras),
        image_height=spec.image_height,
        image_width=spec.image_width,
        object_scale=spec.object_scale,
        object_two_tone=spec.object_two_tone,
        action_space="xyz",
        # Poses are written directly; the env's own placement only has to succeed at reset.
        min_spacing=0.08,
        **spec.scene,
    )


def _place(env, spec, direction: int, rng: np.random.RandomState, with_distractors: bool) -> dict[str, np.ndarray]:
    """Draw one configuration of the pair in ``direction`` (per ``spec``) and write it into the physics."""
    return place_arrangement(
        env,
        direction,
        rng,
        distance_range=spec.distance_range,
        angle_jitter_deg=spec.angle_jitter_deg,
        gripper_height_range=spec.gripper_height_range,
        max_distractors=spec.max_distractors,
        with_distractors=with_distractors,
        visible_view=list(spec.cameras).index(spec.visible_camera or spec.cameras[0]),
        min_gap=spec.min_gap,
    )


def generate_relative_dataset(path: str | os.PathLike, spec: RelativeSpec, progress: bool = True) -> Path:
    """Render a split into ``path`` (HDF5, atomic rename) and return the path.

    Args:
        path: output file; its parent is created.
        spec: what to render (validated).
        progress: log one line per 10 pairs.
    """
    spec.validate()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    env = _env_for(spec)
    far = replace(spec, distance_range=spec.far_distance_range)  # how the far negatives are placed
    n = spec.num_pairs * (len(DIRECTIONS) * spec.images_per_direction + spec.far_per_pair)
    v = len(spec.cameras)
    records: dict[str, list[np.ndarray]] = {
        k: [] for k in ("object_xy", "object_yaw", "distractor_xy", "num_distractors", "gripper", "object_pixels")
    }
    images = np.zeros((n, v, spec.image_height, spec.image_width, 3), np.uint8)
    pair = np.zeros(n, np.int32)
    direction = np.zeros(n, np.int8)
    i = 0
    try:
        for p in range(spec.num_pairs):
            pair_seed = spec.seed * 100_003 + p
            env.reset(seed=pair_seed)  # new block shapes and colours for this pair
            rng = np.random.RandomState(pair_seed + 7_919)
            for d in range(len(DIRECTIONS)):
                for _ in range(spec.images_per_direction):
                    rec = _place(env, spec, d, rng, with_distractors=bool(rng.rand() < spec.distractor_fraction))
                    images[i] = env.render()
                    pair[i], direction[i] = p, d
                    for k, val in rec.items():
                        records[k].append(val)
                    i += 1
            for _ in range(spec.far_per_pair):  # negatives of every task of the pair
                rec = _place(env, far, int(rng.randint(len(DIRECTIONS))), rng, with_distractors=bool(rng.rand() < spec.distractor_fraction))
                images[i] = env.render()
                pair[i], direction[i] = p, -1
                for k, val in rec.items():
                    records[k].append(val)
                i += 1
            if progress and (p + 1) % 10 == 0:
                log.info("relative tasks %s: rendered %d/%d pairs", path.name, p + 1, spec.num_pairs)
    finally:
        env.close()
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    with h5py.File(tmp, "w") as f:
        chunk = (min(64, n), v, spec.image_height, spec.image_width, 3)
        f.create_dataset("images", data=images, chunks=chunk, compression="gzip", compression_opts=4)
        f.create_dataset("pair", data=pair)
        f.create_dataset("direction", data=direction)
        for k, vals in records.items():
            f.create_dataset(k, data=np.stack(vals))
        f.attrs["spec"] = json.dumps(spec.as_json())
        f.attrs["directions"] = json.dumps(list(DIRECTIONS))
        f.attrs["complete"] = True
    os.replace(tmp, path)
    return path


@dataclass
class RelativeImages:
    """A loaded split: ``images [N, V, H, W, 3]`` uint8, labels and the stored spec."""

    images: np.ndarray
    pair: np.ndarray
    direction: np.ndarray
    num_distractors: np.ndarray
    spec: dict[str, Any]

    @property
    def cameras(self) -> list[str]:
        return list(self.spec["cameras"])


def load_relative_dataset(path: str | os.PathLike, expected: RelativeSpec | None = None) -> RelativeImages:
    """Read a split written by :func:`generate_relative_dataset` into memory.

    Raises:
        FileNotFoundError: no file.
        ValueError: the file is incomplete/corrupt, or its spec differs from ``expected``
            (the message lists the differing settings).
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no relative-task data at {path}")
    try:
        with h5py.File(path, "r") as f:
            if not f.attrs.get("complete", False):
                raise ValueError(f"{path} is incomplete (no 'complete' attribute); delete it to regenerate")
            spec = json.loads(f.attrs["spec"])
            # settings added after a file format's first release, at the values that reproduce it
            for key, value in _BEFORE_FIELD.items():
                spec.setdefault(key, value)
            data = RelativeImages(
                images=f["images"][()],
                pair=f["pair"][()].astype(np.int64),
                direction=f["direction"][()].astype(np.int64),
                num_distractors=f["num_distractors"][()].astype(np.int64),
                spec=spec,
            )
    except OSError as err:
        raise ValueError(f"{path} is not a readable HDF5 file ({err}); delete it to regenerate") from err
    if expected is not None:
        diffs = spec_differences(spec, expected.as_json())
        if diffs:
            raise ValueError(
                f"{path} was generated with different settings ({'; '.join(diffs)}); "
                "delete it, or point data_dir elsewhere, to regenerate"
            )
    return data


class RelativeTaskDataset(Dataset):
    """Few-shot tasks of a split: each item is one task's support and query sets.

    Args:
        data: the loaded split.
        view: camera (name or index into the stored cameras) the classifier sees.
        support_size: ``K`` positives given to the inner loop (paper: 5).
        query_positives: held-out positives in the query set.
        query_negatives: negatives in the query set (same pair, other directions).
        num_tasks: items per epoch; ``None`` = every (pair, direction) task once.
        random: draw a fresh task and fresh examples on every access (training); otherwise
            item ``i`` is task ``i mod num_tasks_total`` with examples fixed by ``seed``.
        seed: seed of the fixed draws (validation).

    Items: ``support`` ``[K, C, H, W]`` float in [0, 1], ``query`` ``[Q, C, H, W]``,
    ``query_labels`` ``[Q]`` float in {0, 1} (positives first), ``pair`` and ``direction``
    (the task) as int tensors.
    """

    def __init__(
        self,
        data: RelativeImages,
        view: str | int = 0,
        support_size: int = 5,
        query_positives: int = 5,
        query_negatives: int = 5,
        num_tasks: int | None = None,
        random: bool = True,
        seed: int = 0,
    ) -> None:
        if isinstance(view, str):
            if view not in data.cameras:
                raise ValueError(f"view={view!r} is not a stored camera; stored: {data.cameras}")
            view = data.cameras.index(view)
        if not 0 <= int(view) < len(data.cameras):
            raise ValueError(f"view={view!r} is out of range for {len(data.cameras)} stored cameras {data.cameras}")
        if support_size < 1 or query_positives < 0 or query_negatives < 0 or query_positives + query_negatives < 1:
            raise ValueError(
                f"need support_size >= 1 and a non-empty query set, got support_size={support_size!r}, "
                f"query_positives={query_positives!r}, query_negatives={query_negatives!r}"
            )
        self.view = int(view)
        self.data = data
        self.support_size = int(support_size)
        self.query_positives = int(query_positives)
        self.query_negatives = int(query_negatives)
        self.random = bool(random)
        self.seed = int(seed)
        self.tasks: list[tuple[int, int]] = []
        self.positives: dict[tuple[int, int], np.ndarray] = {}
        self.negatives: dict[tuple[int, int], np.ndarray] = {}
        for p in np.unique(data.pair):
            in_pair = np.flatnonzero(data.pair == p)
            for d in range(len(DIRECTIONS)):
                pos = in_pair[data.direction[in_pair] == d]
                neg = in_pair[data.direction[in_pair] != d]
                if len(pos) == 0:
                    continue
                need = self.support_size + self.query_positives
                if len(pos) < need:
                    raise ValueError(
                        f"task (pair {p}, {DIRECTIONS[d]}) has {len(pos)} positives, fewer than "
                        f"support_size + query_positives = {need}; generate more images_per_direction"
                    )
                if len(neg) < self.query_negatives:
                    raise ValueError(
                        f"task (pair {p}, {DIRECTIONS[d]}) has {len(neg)} negatives, fewer than "
                        f"query_negatives={self.query_negatives}"
                    )
                self.tasks.append((int(p), d))
                self.positives[(int(p), d)] = pos
                self.negatives[(int(p), d)] = neg
        if not self.tasks:
            raise ValueError("the split holds no task with positives")
        self.num_tasks = len(self.tasks) if num_tasks is None else int(num_tasks)
        if self.num_tasks < 1:
            raise ValueError(f"num_tasks must be >= 1, got {num_tasks!r}")

    def __len__(self) -> int:
        return self.num_tasks

    def _images(self, index: np.ndarray) -> torch.Tensor:
        x = torch.from_numpy(self.data.images[np.sort(index), self.view])  # [n, H, W, 3]
        return x.permute(0, 3, 1, 2).float().div_(255.0)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        if self.random:
            # Drawn from torch's RNG so seed_everything and per-worker seeding apply.
            rng = np.random.default_rng(int(torch.randint(0, 2**62, (1,))))
            task = self.tasks[int(rng.integers(len(self.tasks)))]
        else:
            rng = np.random.default_rng([self.seed, i])
            task = self.tasks[i % len(self.tasks)]
        pos = rng.permutation(self.positives[task])
        neg = rng.choice(self.negatives[task], size=self.query_negatives, replace=False)
        support = pos[: self.support_size]
        query_pos = pos[self.support_size : self.support_size + self.query_positives]
        query = torch.cat([self._images(query_pos), self._images(neg)]) if len(neg) else self._images(query_pos)
        labels = torch.cat([torch.ones(len(query_pos)), torch.zeros(len(neg))])
        return {
            "support": self._images(support),
            "query": query,
            "query_labels": labels,
            "pair": torch.tensor(task[0]),
            "direction": torch.tensor(task[1]),
        }


class RelativeTasksDataModule(LightningDataModule):
    """Meta-batches of relative-arrangement tasks; renders the data set when it is missing.

    Args:
        data_dir: folder holding ``train.h5`` and ``val.h5``.
        train_pairs: object pairs in the training split (8 tasks each).
        val_pairs: object pairs in the validation split.
        val_object_split: objects of the validation split: ``"heldout"`` (unseen shapes and
            colours, the paper's generalisation test) or ``"train"``.
        images_per_direction: rendered images per pair and direction.
        cameras: cameras rendered and stored.
        view: camera the classifier is trained on (must be in ``cameras``).
        image_height: image height H.
        image_width: image width W.
        distractor_fraction: fraction of images with distractors (paper: ~1/3).
        max_distractors: distractors per such image, 1..max.
        meta_batch_size: tasks per meta-batch (orig: 8).
        support_size: ``K`` support positives per task (orig: 5).
        query_positives: query positives per task.
        query_negatives: query negatives per task.
        tasks_per_epoch: training tasks drawn per epoch (steps = this / meta_batch_size).
        val_repeats: each validation task is evaluated this many times (different fixed draws).
        num_workers: DataLoader workers (the data set is in memory; 0 is fine on a CPU).
        seed: generation seed of the training split (validation uses ``seed + 1``) and of the
            fixed validation draws.
        generate: render missing files in ``prepare_data``; ``False`` requires them to exist.
        far_per_pair: images per pair with the blocks far apart, negatives of every task (see
            :class:`RelativeSpec`).
        far_distance_range: (min, max) distance of those images (m).
        object_scale: the blocks' ``object_scale``; match the environment the classifier
            will judge (the benchmark's: the default 1.5).
        object_two_tone: the blocks' ``object_two_tone``, likewise.
        scene: how the images look (:data:`SCENE_SETTINGS`: ``camera_placements``,
            ``headlight_ambient``, ``headlight_diffuse``, ``light_diffuse``), likewise: the
            values of the suite's ``env`` (``None``: the environment's defaults). Checkpoints
            record the scene (:meth:`state_dict`), and ``evaluate`` warns when a cost's
            classifier or DSAE judges another scene than it was trained on.
    """

    def __init__(
        self,
        data_dir: str = "data/relative",
        train_pairs: int = 40,
        val_pairs: int = 10,
        val_object_split: str = "heldout",
        images_per_direction: int = 12,
        cameras: Sequence[str] = ("front",),
        view: str = "front",
        image_height: int = 48,
        image_width: int = 64,
        distractor_fraction: float = 1.0 / 3.0,
        max_distractors: int = 2,
        meta_batch_size: int = 8,
        support_size: int = 5,
        query_positives: int = 5,
        query_negatives: int = 5,
        tasks_per_epoch: int = 400,
        val_repeats: int = 1,
        num_workers: int = 0,
        seed: int = 0,
        generate: bool = True,
        far_per_pair: int = 0,
        far_distance_range: Sequence[float] = (0.25, 0.45),
        object_scale: float = 1.5,
        object_two_tone: bool = True,
        scene: dict[str, Any] | None = None,
    ) -> None:
        super().__init__()
        if meta_batch_size < 1:
            raise ValueError(f"meta_batch_size must be >= 1, got {meta_batch_size!r}")
        if tasks_per_epoch < 1:
            raise ValueError(f"tasks_per_epoch must be >= 1, got {tasks_per_epoch!r}")
        if val_repeats < 1:
            raise ValueError(f"val_repeats must be >= 1, got {val_repeats!r}")
        if num_workers < 0:
            raise ValueError(f"num_workers must be >= 0, got {num_workers!r}")
        if view not in cameras:
            raise ValueError(f"view={view!r} must be one of cameras={list(cameras)}")
        if images_per_direction < support_size + query_positives:
            raise ValueError(
                f"images_per_direction={images_per_direction} must be >= support_size + "
                f"query_positives = {support_size + query_positives}"
            )
        self.save_hyperparameters()
        self.data_dir = Path(data_dir)
        base = RelativeSpec(
            num_pairs=train_pairs,
            images_per_direction=images_per_direction,
            object_split="train",
            cameras=tuple(cameras),
            image_height=image_height,
            image_width=image_width,
            distractor_fraction=distractor_fraction,
            max_distractors=max_distractors,
            visible_camera=view,
            seed=seed,
            far_per_pair=int(far_per_pair),
            far_distance_range=(float(far_distance_range[0]), float(far_distance_range[1])),
            object_scale=float(object_scale),
            object_two_tone=bool(object_two_tone),
            scene=dict(scene or {}),
        )
        base.validate()
        self.specs = {
            "train": base,
            "val": replace(base, num_pairs=val_pairs, object_split=val_object_split, seed=seed + 1),
        }
        self.specs["val"].validate()
        self.view = view
        self.meta_batch_size = int(meta_batch_size)
        self.support_size = int(support_size)
        self.query_positives = int(query_positives)
        self.query_negatives = int(query_negatives)
        self.tasks_per_epoch = int(tasks_per_epoch)
        self.val_repeats = int(val_repeats)
        self.num_workers = int(num_workers)
        self.seed = int(seed)
        self.generate = bool(generate)
        self.train_set: RelativeTaskDataset | None = None
        self.val_set: RelativeTaskDataset | None = None

    def path(self, split: str) -> Path:
        """File of a split (``"train"`` or ``"val"``)."""
        return self.data_dir / f"{split}.h5"

    def prepare_data(self) -> None:
        """Render every missing split (and check existing ones against the configured spec)."""
        for split, spec in self.specs.items():
            path = self.path(split)
            if path.exists():
                load_relative_dataset(path, spec)  # raises on a spec mismatch or a corrupt file
                continue
            if not self.generate:
                raise FileNotFoundError(f"no relative-task data at {path} and generate=False")
            log.info("rendering relative-arrangement tasks into %s (%d pairs)", path, spec.num_pairs)
            generate_relative_dataset(path, spec)

    def state_dict(self) -> dict[str, Any]:
        """Saved in every checkpoint: ``{"data_env": ...}``, the scene the images were rendered
        in (:meth:`RelativeSpec.env_settings`), as play data modules save theirs, so that
        ``evaluate`` can check a cost's classifier against the suite's scene."""
        return {"data_env": self.specs["train"].env_settings()}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Nothing to restore: the scene is the configured one (checked against the files)."""

    def _dataset(self, split: str, random: bool, num_tasks: int | None) -> RelativeTaskDataset:
        data = load_relative_dataset(self.path(split), self.specs[split])
        return RelativeTaskDataset(
            data,
            view=self.view,
            support_size=self.support_size,
            query_positives=self.query_positives,
            query_negatives=self.query_negatives,
            num_tasks=num_tasks,
            random=random,
            seed=self.seed,
        )

    def setup(self, stage: str | None = None) -> None:
        if self.train_set is None and stage in (None, "fit"):
            self.train_set = self._dataset("train", random=True, num_tasks=self.tasks_per_epoch)
        if self.val_set is None and stage in (None, "fit", "validate", "test"):
            n_val = 8 * self.specs["val"].num_pairs * self.val_repeats
            self.val_set = self._dataset("val", random=False, num_tasks=n_val)

    def train_dataloader(self) -> DataLoader:
        assert self.train_set is not None, "call setup('fit') first"
        return DataLoader(
            self.train_set,
            batch_size=self.meta_batch_size,
            num_workers=self.num_workers,
            drop_last=True,
            persistent_workers=self.num_workers > 0,
        )

    def val_dataloader(self) -> DataLoader:
        assert self.val_set is not None, "call setup('validate') first"
        return DataLoader(self.val_set, batch_size=self.meta_batch_size, num_workers=self.num_workers)

    def test_dataloader(self) -> DataLoader:
        return self.val_dataloader()
