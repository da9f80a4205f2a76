"""``PlayDataModule``: random ``context + horizon`` windows of play data for the predictors.

Batches are dicts (the data contract every model relies on):

* ``images``  ``[B, T, V, C, H, W]`` float32 in [0, 1], ``T = context_frames + horizon``;
* ``actions`` ``[B, T-1, A]`` float32, ``actions[:, t]`` leads from frame t to t+1;
* ``states``  ``[B, T, S]`` float32 (gripper x, y, z, yaw, opening).

Train and validation trajectories are disjoint (split by trajectory, seeded). Training draws a
fresh random window start on every access; validation windows are fixed by the seed, so the
validation loss is comparable between epochs. HDF5 files are opened lazily in the process
that reads them, so every DataLoader worker has its own handles (h5py handles must not cross
a fork).

When ``data_dir`` holds no complete data set and a ``collection`` spec is given,
:meth:`PlayDataModule.prepare_data` collects it first (logged, with a progress bar), so a
training config works on a fresh checkout.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import torch
from lightning.pytorch import LightningDataModule
from torch.utils.data import DataLoader, Dataset

from vf_lightning.data.collect import CollectionConfig, as_recorded, collect
from vf_lightning.data.store import (
    MANIFEST_NAME,
    check_shard,
    load_manifest,
    read_trajectory,
    spec_differences,
    verify_dataset,
)
from vf_lightning.envs.projection import in_image, project

__all__ = ["PlayDataModule", "PlayWindowDataset"]

log = logging.getLogger(__name__)

#: (shard file name, trajectory group key, number of frames)
TrajectoryRef = tuple[str, str, int]


class PlayWindowDataset(Dataset):
    """Windows of ``window`` consecutive frames from a set of trajectories.

    Args:
        directory: data set directory holding the shard files.
        trajectories: ``(shard file, trajectory key, T)`` of the trajectories in this split.
        window: frames per item (``context_frames + horizon``).
        views: camera indices to return, in order.
        random_windows: draw a new start on every access (training) or use a fixed start per
            item derived from ``seed`` (validation).
        windows_per_trajectory: items per trajectory and epoch.
        seed: seed of the fixed validation starts.
        augment: photometric augmentation (brightness and contrast, one draw per item, the
            same for every frame and view so the dynamics are unchanged).
        brightness: maximum additive brightness shift, in [0, 1] image units.
        contrast: maximum relative contrast change.
        start_weights: per trajectory, a weight for every window start (``T - window + 1``
            values, not all zero); random starts are drawn in proportion to them. ``None`` =
            uniform starts.
        object_tracks: also return the simulator's ``object_pixels [T, V, N, 2]`` (row, col)
            and ``object_visible [T, V, N]`` of the window (the targets of the predictor's
            object-track loss).
        gripper_track: also return the fingertip's pixel, ``gripper_pixels [T, V, 1, 2]``
            (row, col; the simulator's ``ground_truth/gripper`` position through the stored
            camera matrices) and ``gripper_visible [T, V, 1]`` (inside the image): the
            targets of ``VideoPredictionModule(gripper_track_weight > 0)``.
        camera_matrices: also return the window's ``camera_matrices [V, 3, 4]`` (first frame;
            the cameras are fixed), which ``SNAPredictor(action_map_sigma > 0)`` needs.
        pad_objects: with ``object_tracks``, pad the object axis to this many objects (padded
            entries invisible, pixels 0), so that windows of data sets with different object
            counts (a cloth scene has none) stack into one batch. ``None`` = the stored count.
    """

    def __init__(
        self,
        directory: str | os.PathLike,
        trajectories: Sequence[TrajectoryRef],
        window: int,
        views: Sequence[int],
        random_windows: bool,
        windows_per_trajectory: int = 1,
        seed: int = 0,
        augment: bool = False,
        brightness: float = 0.1,
        contrast: float = 0.1,
        start_weights: Sequence[np.ndarray] | None = None,
        object_tracks: bool = False,
        gripper_track: bool = False,
        camera_matrices: bool = False,
        pad_objects: int | None = None,
    ) -> None:
        self.directory = Path(directory)
        self.object_tracks = bool(object_tracks)
        if pad_objects is not None and pad_objects < 0:
            raise ValueError(f"pad_objects must be None or >= 0, got {pad_objects!r}")
        self.pad_objects = pad_objects
        self.gripper_track = bool(gripper_track)
        self.camera_matrices = bool(camera_matrices)
        self.trajectories = list(trajectories)
        self.window = int(window)
        self.views = [int(v) for v in views]
        self.random_windows = bool(random_windows)
        self.windows_per_trajectory = int(windows_per_trajectory)
        self.augment = bool(augment)
        self.brightness = float(brightness)
        self.contrast = float(contrast)
        short = [(s, k, t) for s, k, t in self.trajectories if t < self.window]
        if short:
            raise ValueError(
                f"window of {self.window} frames is longer than trajectory {short[0][1]} in "
                f"{self.directory / short[0][0]} ({short[0][2]} frames)"
            )
        self.start_probs: list[np.ndarray] | None = None
        if start_weights is not None:
            if len(start_weights) != len(self.trajectories):
                raise ValueError(
                    f"start_weights has {len(start_weights)} entries for {len(self.trajectories)} trajectories"
                )
            self.start_probs = []
            for (_s, key, length), w in zip(self.trajectories, start_weights):
                w = np.asarray(w, dtype=np.float64)
                if w.shape != (length - self.window + 1,) or (w < 0).any() or w.sum() <= 0:
                    raise ValueError(
                        f"start_weights of trajectory {key} must be {length - self.window + 1} "
                        f"non-negative values, not all zero; got shape {w.shape}"
                    )
                self.start_probs.append(np.cumsum(w) / w.sum())
        self._fixed_starts = [
            int(np.random.default_rng([int(seed), i]).integers(0, t - self.window + 1))
            for i, (_s, _k, t) in enumerate(self.trajectories * self.windows_per_trajectory)
        ]
        self._files: dict[str, h5py.File] = {}
        self._pid: int | None = None

    def __len__(self) -> int:
        return len(self.trajectories) * self.windows_per_trajectory

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_files"] = {}
        state["_pid"] = None
        return state

    def _file(self, name: str) -> h5py.File:
        if self._pid != os.getpid():  # a new (worker) process: never reuse inherited handles
            self._files = {}
            self._pid = os.getpid()
        fh = self._files.get(name)
        if fh is None:
            fh = self._files[name] = h5py.File(self.directory / name, "r")
        return fh

    def close(self) -> None:
        """Close this process's file handles."""
        if self._pid == os.getpid():
            for fh in self._files.values():
                fh.close()
        self._files = {}

    def __getitem__(self, item: int) -> dict[str, torch.Tensor]:
        if not 0 <= item < len(self):
            raise IndexError(f"index {item} out of range for {len(self)} windows")
        shard, key, length = self.trajectories[item % len(self.trajectories)]
        if self.random_windows and self.start_probs is not None:
            cdf = self.start_probs[item % len(self.trajectories)]
            start = min(int(np.searchsorted(cdf, torch.rand(()).item(), side="right")), len(cdf) - 1)
        elif self.random_windows:
            start = int(torch.randint(0, length - self.window + 1, ()).item())
        else:
            start = self._fixed_starts[item]
        group = self._file(shard)[key]
        data = read_trajectory(group, start, start + self.window, views=self.views)
        images = torch.from_numpy(np.ascontiguousarray(data["images"])).permute(0, 1, 4, 2, 3)
        images = images.to(torch.float32).div_(255.0)  # [T, V, C, H, W]
        if self.augment:
            gain = 1.0 + (torch.rand(()) * 2 - 1) * self.contrast
            shift = (torch.rand(()) * 2 - 1) * self.brightness
            mean = images.mean()
            images = ((images - mean) * gain + mean + shift).clamp_(0.0, 1.0)
        item = {
            "images": images,
            "actions": torch.from_numpy(np.asarray(data["actions"], dtype=np.float32)),
            "states": torch.from_numpy(np.asarray(data["states"], dtype=np.float32)),
        }
        if self.object_tracks:
            item.update(self._object_tracks(group, key, shard, start))
        if self.gripper_track:
            item.update(self._gripper_track(group, key, shard, start))
        if self.camera_matrices:
            item["camera_matrices"] = self._camera_matrices(group, key, shard, start)
        return item

    def _ground_truth(self, group: h5py.Group, names: Sequence[str], option: str, key: str, shard: str) -> list[h5py.Dataset]:
        """The ``ground_truth/<name>`` data sets that ``option=True`` reads, or a ValueError naming them."""
        try:
            return [group[f"ground_truth/{name}"] for name in names]
        except KeyError as err:
            raise ValueError(
                f"{option}=True needs ground_truth/{' and '.join(names)}, which trajectory {key} in "
                f"{self.directory / shard} lacks; use {option}=False"
            ) from err

    def _camera_matrices(self, group: h5py.Group, key: str, shard: str, start: int) -> torch.Tensor:
        """``[V, 3, 4]`` float32: the calibration at the window's first frame."""
        (matrices,) = self._ground_truth(group, ["camera_matrices"], "camera_matrices", key, shard)
        mats = np.asarray(matrices[start])[self.views]
        return torch.from_numpy(np.ascontiguousarray(mats, dtype=np.float32))

    def _gripper_track(self, group: h5py.Group, key: str, shard: str, start: int) -> dict[str, torch.Tensor]:
        """``gripper_pixels [T, V, 1, 2]`` float32 and ``gripper_visible [T, V, 1]`` of a window."""
        gripper, matrices = self._ground_truth(group, ["gripper", "camera_matrices"], "gripper_track", key, shard)
        stop = start + self.window
        xyz = np.asarray(gripper[start:stop, :3])[:, None]  # fingertip, world (m): [T, 1, 3]
        mats = np.asarray(matrices[start:stop])[:, self.views]  # [T, V, 3, 4]
        pix, depth = project(xyz, mats)  # [T, V, 2] (row, col), [T, V]
        vis = in_image(pix, depth, *group["images"].shape[2:4])
        return {
            "gripper_pixels": torch.from_numpy(np.ascontiguousarray(pix[:, :, None], dtype=np.float32)),
            "gripper_visible": torch.from_numpy(np.ascontiguousarray(vis[:, :, None])),
        }

    def _object_tracks(self, group: h5py.Group, key: str, shard: str, start: int) -> dict[str, torch.Tensor]:
        """``object_pixels [T, V, N, 2]`` float32 and ``object_visible [T, V, N]`` of a window."""
        pixels, visible = self._ground_truth(group, ["object_pixels", "object_visible"], "object_tracks", key, shard)
        stop = start + self.window
        # stored per object, [T, N, V, ...]; returned per view like the images
        pix = np.asarray(pixels[start:stop], dtype=np.float32)[:, :, self.views].transpose(0, 2, 1, 3)
        vis = np.asarray(visible[start:stop], dtype=bool)[:, :, self.views].transpose(0, 2, 1)
        if self.pad_objects is not None:
            extra = self.pad_objects - pix.shape[2]
            if extra < 0:
                raise ValueError(
                    f"trajectory {key} in {self.directory / shard} has {pix.shape[2]} objects, more than "
                    f"pad_objects={self.pad_objects}"
                )
            pix = np.concatenate((pix, np.zeros((*pix.shape[:2], extra, 2), np.float32)), axis=2)
            vis = np.concatenate((vis, np.zeros((*vis.shape[:2], extra), bool)), axis=2)
        return {
            "object_pixels": torch.from_numpy(np.ascontiguousarray(pix)),
            "object_visible": torch.from_numpy(np.ascontiguousarray(vis)),
        }


class PlayDataModule(LightningDataModule):
    """Play-data windows for video prediction and registration training.

    Args:
        data_dir: data set directory (``manifest.json`` + ``shard-*.h5``), or a list of them to
            train one model on several collections (the paper's multi-task model: grasp and
            cloth play data). Every directory must store the same cameras, image size, action
            and state dimensions (checked; the error names the first difference); each is split
            into train and val by trajectory on its own, and the windows of all are mixed.
        context_frames: frames given to the model before it predicts (orig: 2).
        horizon: frames predicted (orig: 13); windows have ``context_frames + horizon``.
        views: cameras to return, as indices into the stored views or camera names
            (``["front", "side"]``); ``None`` = all stored views.
        batch_size: windows per batch.
        num_workers: DataLoader worker processes (each opens its own HDF5 handles).
        val_fraction: fraction of trajectories held out for validation, in [0, 1).
        seed: seed of the train/val split and of the fixed validation windows.
        augment: photometric augmentation of training windows.
        brightness: maximum brightness shift when ``augment``.
        contrast: maximum contrast change when ``augment``.
        windows_per_trajectory: training windows per trajectory and epoch.
        motion_weight: sampling weight of a training window in which a task object moves,
            relative to weight 1 for a window in which none does (1 = uniform, the original's
            sampling). Random play touches an object in few steps (push data: 4 % of steps,
            40 % of trajectories), so a weight > 1 shows the predictor more pushes per step of
            training. Trajectories and window starts are both drawn in proportion to the
            weights. Uses the simulator's ``ground_truth/object_positions`` to decide which
            windows contain motion (data curation only: the model never sees them).
        object_tracks: batches also carry the simulator's object pixels and visibility
            (``object_pixels [B, T, V, N, 2]``, ``object_visible [B, T, V, N]``), the targets
            of ``VideoPredictionModule(track_weight > 0)``. This is privileged supervision a
            real robot lacks (docs/DESIGN.md, "Models"); off by default.
        gripper_track: batches also carry the fingertip's pixel (``gripper_pixels
            [B, T, V, 1, 2]``, ``gripper_visible [B, T, V, 1]``), the targets of
            ``VideoPredictionModule(gripper_track_weight > 0)``: the robot's own state through
            its calibrated cameras, which a real robot has too; off by default.
        camera_matrices: batches also carry ``camera_matrices [B, V, 3, 4]``, each view's
            calibration, which ``SNAPredictor(action_map_sigma > 0)`` needs; off by default.
        motion_threshold: a window "contains motion" when the summed per-step displacement of
            its most-moved object in the table plane exceeds this (m).
        verify_checksums: check every shard's sha256 against the manifest in ``setup``.
        pin_memory: pin batches in page-locked memory (for GPU training).
        collection: how to collect the data set when ``data_dir`` has none (env config,
            sampler, number of trajectories, T, workers); ``None`` = require existing data.
            With a list of directories: a list of the same length, one spec per directory
            (``None`` entries: that directory must exist).
    """

    def __init__(
        self,
        data_dir: str | list[str] = "data/push",
        context_frames: int = 2,
        horizon: int = 13,
        views: list[int | str] | None = None,
        batch_size: int = 16,
        num_workers: int = 2,
        val_fraction: float = 0.1,
        seed: int = 0,
        augment: bool = False,
        brightness: float = 0.1,
        contrast: float = 0.1,
        windows_per_trajectory: int = 1,
        motion_weight: float = 1.0,
        motion_threshold: float = 0.005,
        object_tracks: bool = False,
        gripper_track: bool = False,
        camera_matrices: bool = False,
        verify_checksums: bool = True,
        pin_memory: bool = False,
        collection: CollectionConfig | list[CollectionConfig | None] | None = None,
    ) -> None:
        super().__init__()
        if context_frames < 1:
            raise ValueError(f"context_frames must be >= 1, got {context_frames!r}")
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon!r}")
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size!r}")
        if num_workers < 0:
            raise ValueError(f"num_workers must be >= 0, got {num_workers!r}")
        if not 0.0 <= val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in [0, 1), got {val_fraction!r}")
        if windows_per_trajectory < 1:
            raise ValueError(f"windows_per_trajectory must be >= 1, got {windows_per_trajectory!r}")
        if not (np.isfinite(motion_weight) and motion_weight > 0):
            raise ValueError(f"motion_weight must be a finite number > 0, got {motion_weight!r}")
        if not (np.isfinite(motion_threshold) and motion_threshold >= 0):
            raise ValueError(f"motion_threshold must be a finite number >= 0 (m), got {motion_threshold!r}")
        dirs = [data_dir] if isinstance(data_dir, str | os.PathLike) else list(data_dir)
        if not dirs:
            raise ValueError("data_dir=[] names no data set; give a directory or a list of them")
        if isinstance(collection, list | tuple):
            if len(collection) != len(dirs):
                raise ValueError(
                    f"collection has {len(collection)} specs for {len(dirs)} data_dir entries {dirs}; "
                    f"give one per directory (null where it must already exist)"
                )
            collections = list(collection)
        elif collection is not None and len(dirs) > 1:
            raise ValueError(
                f"one collection spec for {len(dirs)} data_dir entries {dirs} is ambiguous; give a list, one per directory"
            )
        else:
            collections = [collection] * len(dirs)
        self.save_hyperparameters(ignore=["collection"])
        #: every data set directory, in order; ``data_dir`` is the first (its manifest gives the shapes)
        self.data_dirs = [Path(d) for d in dirs]
        self.collections: list[CollectionConfig | None] = collections
        self.data_dir = self.data_dirs[0]
        self.context_frames = int(context_frames)
        self.horizon = int(horizon)
        self.views = None if views is None else list(views)
        self.batch_size = int(batch_size)
        self.num_workers = int(num_workers)
        self.val_fraction = float(val_fraction)
        self.seed = int(seed)
        self.augment = bool(augment)
        self.brightness = float(brightness)
        self.contrast = float(contrast)
        self.windows_per_trajectory = int(windows_per_trajectory)
        self.motion_weight = float(motion_weight)
        self.motion_threshold = float(motion_threshold)
        self.object_tracks = bool(object_tracks)
        self.gripper_track = bool(gripper_track)
        self.camera_matrices = bool(camera_matrices)
        self.train_start_weights: list[np.ndarray] | None = None
        self.verify_checksums = bool(verify_checksums)
        self.pin_memory = bool(pin_memory)
        self.manifest: dict[str, Any] | None = None
        self.manifests: list[dict[str, Any]] = []
        self.view_indices: list[int] = []
        self.train_trajectories: list[TrajectoryRef] = []
        self.val_trajectories: list[TrajectoryRef] = []
        self.train_set: PlayWindowDataset | None = None
        self.val_set: PlayWindowDataset | None = None

    @property
    def sequence_length(self) -> int:
        """Frames per window, ``T = context_frames + horizon``."""
        return self.context_frames + self.horizon

    # ------------------------------------------------------------------ data on disk
    @staticmethod
    def _is_complete(directory: Path) -> bool:
        manifest = load_manifest(directory) if (directory / MANIFEST_NAME).exists() else None
        return bool(manifest and manifest.get("counts", {}).get("complete"))

    def prepare_data(self) -> None:
        """Collect each data set first when its directory has none and a spec is configured."""
        for directory, collection in zip(self.data_dirs, self.collections):
            self._prepare_one(directory, collection)

    def _prepare_one(self, directory: Path, collection: CollectionConfig | None) -> None:
        if self._is_complete(directory):
            if collection is not None:
                manifest = load_manifest(directory)
                # a sampler written another way that builds the same one is no difference
                diffs = spec_differences(manifest["spec"], as_recorded(collection, manifest).spec())
                if diffs:
                    log.warning(
                        "using the existing data set %s, collected with a different spec than "
                        "the configured collection (%s)",
                        directory,
                        "; ".join(diffs),
                    )
            return
        if collection is None:
            raise FileNotFoundError(
                f"no complete data set at {directory} (no {MANIFEST_NAME} with all shards) "
                f"and no `collection` spec to collect one; run `python -m vf_lightning collect` "
                f"or set data.init_args.collection"
            )
        log.info(
            "data set %s missing or incomplete: collecting %d trajectories of %d frames with "
            "sampler %s (%d workers)",
            directory,
            collection.num_trajectories,
            collection.trajectory_length,
            collection.sampler,
            collection.workers,
        )
        collect(collection, directory, progress=True)

    def _resolve_views(self, manifest: dict[str, Any]) -> list[int]:
        stored = int(manifest["shapes"]["images"][1])
        names = list(manifest.get("camera_names") or [])
        if self.views is None:
            return list(range(stored))
        indices = []
        for view in self.views:
            if isinstance(view, str) and not view.lstrip("-").isdigit():
                if view not in names:
                    raise ValueError(f"view {view!r} is not a camera of {self.data_dir}; stored cameras: {names}")
                indices.append(names.index(view))
            else:
                index = int(view)
                if not 0 <= index < stored:
                    raise ValueError(f"view index {index} is out of range; {self.data_dir} stores {stored} views {names}")
                indices.append(index)
        if not indices:
            raise ValueError("views=[] selects no camera; use None for all views")
        return indices

    def setup(self, stage: str | None = None) -> None:
        """Verify the shards, choose views and split trajectories into train and val."""
        if self.manifest is not None:
            return
        for directory, collection in zip(self.data_dirs, self.collections):
            if not (directory / MANIFEST_NAME).exists() and collection is not None:
                self._prepare_one(directory, collection)  # setup() called without the trainer's prepare_data step
        manifests = [verify_dataset(d, checksums=self.verify_checksums) for d in self.data_dirs]
        for directory, manifest in zip(self.data_dirs, manifests):
            if not manifest["counts"]["complete"]:
                log.warning(
                    "data set %s is incomplete: %d of %d trajectories",
                    directory,
                    manifest["counts"]["trajectories"],
                    manifest["counts"]["expected_trajectories"],
                )
        manifest = manifests[0]
        for directory, other in zip(self.data_dirs[1:], manifests[1:]):
            self._check_compatible(manifest, directory, other)
        self.view_indices = self._resolve_views(manifest)
        splits = [self._split(d, m, multi=len(self.data_dirs) > 1) for d, m in zip(self.data_dirs, manifests)]
        self.train_trajectories = [ref for train, _val in splits for ref in train]
        # validation interleaves the data sets, so that limit_val_batches sees all of them
        vals = [val for _train, val in splits]
        self.val_trajectories = [v[i] for i in range(max(map(len, vals))) for v in vals if i < len(v)]
        pad = None
        if self.object_tracks and len(self.data_dirs) > 1:
            pad = max(int(m["shapes"]["ground_truth"]["object_pixels"][1]) for m in manifests)
        common = {
            "directory": self.data_dir,
            "window": self.sequence_length,
            "views": self.view_indices,
            "object_tracks": self.object_tracks,
            "gripper_track": self.gripper_track,
            "camera_matrices": self.camera_matrices,
            "pad_objects": pad,
        }
        self.train_start_weights = None
        if self.motion_weight != 1.0:
            self.train_start_weights = self._motion_start_weights(self.train_trajectories)
        self.train_set = PlayWindowDataset(
            trajectories=self.train_trajectories,
            random_windows=True,
            windows_per_trajectory=self.windows_per_trajectory,
            seed=self.seed,
            augment=self.augment,
            brightness=self.brightness,
            contrast=self.contrast,
            start_weights=self.train_start_weights,
            **common,
        )
        self.val_set = PlayWindowDataset(trajectories=self.val_trajectories, random_windows=False, seed=self.seed, **common)
        self.manifests = manifests
        self.manifest = manifest

    def _split(self, directory: Path, manifest: dict[str, Any], multi: bool) -> tuple[list[TrajectoryRef], list[TrajectoryRef]]:
        """``(train, val)`` trajectories of one data set, split by trajectory with ``seed``.

        With several data sets the shard names are absolute paths, so that one window dataset
        reads all of them (``Path(first) / absolute`` is the absolute path).
        """
        refs: list[TrajectoryRef] = []
        for name in manifest["shards"]:
            info = check_shard(directory / name)
            shard = str((directory / name).resolve()) if multi else name
            refs += [(shard, key, length) for key, length in sorted(info["trajectories"].items())]
        if len(refs) < 2 and self.val_fraction > 0:
            raise ValueError(
                f"{directory} holds {len(refs)} trajectory; a train/val split by trajectory needs >= 2 "
                f"(or val_fraction=0)"
            )
        order = np.random.default_rng(self.seed).permutation(len(refs))
        num_val = 0 if self.val_fraction == 0 else min(len(refs) - 1, max(1, round(self.val_fraction * len(refs))))
        return [refs[i] for i in sorted(order[num_val:])], [refs[i] for i in sorted(order[:num_val])]

    def _check_compatible(self, first: dict[str, Any], directory: Path, other: dict[str, Any]) -> None:
        """Raise ``ValueError`` where ``directory``'s data cannot share batches with ``data_dir``'s."""
        checks = [
            ("camera_names", first.get("camera_names"), other.get("camera_names")),
            ("images [V, H, W, C]", first["shapes"]["images"][1:], other["shapes"]["images"][1:]),
            ("action dimension", first["shapes"]["actions"][1], other["shapes"]["actions"][1]),
            ("state dimension", first["shapes"]["states"][1], other["shapes"]["states"][1]),
        ]
        for what, a, b in checks:
            if list(np.atleast_1d(a)) != list(np.atleast_1d(b)):
                raise ValueError(
                    f"data sets {self.data_dir} and {directory} cannot be mixed: {what} {a} against {b}"
                )
        # The same camera names and shapes, yet another viewpoint, light or friction: allowed
        # (a randomised scene), but each view index then means more than one camera.
        from vf_lightning.envs.config import appearance_differences

        diffs = appearance_differences((first.get("spec") or {}).get("env") or {}, (other.get("spec") or {}).get("env") or {})
        if diffs:
            log.warning("data sets %s and %s are mixed but were rendered in different scenes: %s", self.data_dir, directory, "; ".join(diffs))

    def _motion_start_weights(self, trajectories: Sequence[TrajectoryRef]) -> list[np.ndarray]:
        """Weight of each window start per trajectory: ``motion_weight`` where an object moves.

        Each shard is opened once; trajectories keep their order.
        """
        window = self.sequence_length
        weights: dict[tuple[str, str], np.ndarray] = {}
        for shard in dict.fromkeys(name for name, _k, _t in trajectories):
            with h5py.File(self.data_dir / shard, "r") as fh:
                for name, key, length in trajectories:
                    if name != shard:
                        continue
                    group = fh[key]
                    if "ground_truth/object_positions" not in group:
                        raise ValueError(
                            f"motion_weight={self.motion_weight} needs ground_truth/object_positions, which "
                            f"trajectory {key} in {self.data_dir / shard} lacks; use motion_weight=1"
                        )
                    positions = np.asarray(group["ground_truth/object_positions"][:], dtype=np.float64)
                    if positions.ndim != 3 or positions.shape[1] == 0:  # no objects (cloth only)
                        weights[shard, key] = np.ones(length - window + 1)
                        continue
                    step = np.linalg.norm(np.diff(positions[..., :2], axis=0), axis=-1)  # [T-1, N]
                    path = np.concatenate([[0.0], np.cumsum(step.max(axis=1))])  # [T]
                    # a window [s, s + window) spans the steps s .. s + window - 2
                    moved = (path[window - 1 :] - path[: length - window + 1]) > self.motion_threshold
                    weights[shard, key] = np.where(moved, self.motion_weight, 1.0)
        return [weights[name, key] for name, key, _t in trajectories]

    def motion_fraction(self) -> float:
        """Expected fraction of training windows with object motion under the current weights."""
        if self.train_start_weights is None:
            return float("nan")
        total = sum(w.sum() for w in self.train_start_weights)
        moving = sum(w[w != 1.0].sum() for w in self.train_start_weights)
        return float(moving / total)

    # ------------------------------------------------------------------ what the models need
    @property
    def camera_names(self) -> list[str]:
        """Names of the returned views, in order (after ``setup``)."""
        names = list((self.manifest or {}).get("camera_names") or [])
        return [names[i] if i < len(names) else str(i) for i in self.view_indices]

    @property
    def action_dim(self) -> int:
        """``A`` (after ``setup``)."""
        return int(self._shapes()["actions"][1])

    @property
    def state_dim(self) -> int:
        """``S`` (after ``setup``)."""
        return int(self._shapes()["states"][1])

    @property
    def image_size(self) -> tuple[int, int]:
        """``(H, W)`` (after ``setup``)."""
        shape = self._shapes()["images"]
        return int(shape[2]), int(shape[3])

    def _shapes(self) -> dict[str, Any]:
        if self.manifest is None:
            raise RuntimeError("call setup() first: shapes come from the data set's manifest")
        return self.manifest["shapes"]

    # ------------------------------------------------------------------ checkpoint
    def state_dict(self) -> dict[str, Any]:
        """Saved in every checkpoint: the scene the data was collected in.

        ``{"data_env": spec["env"]}`` of the data set's manifest, so that a benchmark can
        check that it plans in the scene the model was trained on
        (:func:`vf_lightning.envs.config.scene_differences`). With several data sets also
        ``data_envs``, every one's scene in ``data_dir`` order. Empty before :meth:`setup`.
        """
        if self.manifest is None:
            return {}
        envs = [(m.get("spec") or {}).get("env") for m in self.manifests or [self.manifest]]
        if envs[0] is None:
            return {}
        if len(envs) == 1:
            return {"data_env": envs[0]}
        return {"data_env": envs[0], "data_envs": envs}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Nothing to restore: the scene is re-read from the data set at :meth:`setup`."""

    # ------------------------------------------------------------------ loaders
    def _loader(
        self,
        dataset: PlayWindowDataset | None,
        shuffle: bool,
        sampler: torch.utils.data.Sampler | None = None,
    ) -> DataLoader:
        if dataset is None:
            raise RuntimeError("call setup() before asking for a dataloader")
        return DataLoader(
            dataset,
            batch_size=self.batch_size,
            shuffle=shuffle,
            sampler=sampler,
            num_workers=self.num_workers,
            pin_memory=self.pin_memory,
            drop_last=False,
            persistent_workers=self.num_workers > 0,
        )

    def train_dataloader(self) -> DataLoader:
        if self.train_start_weights is None:
            return self._loader(self.train_set, shuffle=True)
        # trajectories in proportion to their summed start weights (windows_per_trajectory
        # copies share one weight list), then the start inside the dataset
        weights = [float(w.sum()) for w in self.train_start_weights] * self.windows_per_trajectory
        sampler = torch.utils.data.WeightedRandomSampler(weights, num_samples=len(weights), replacement=True)
        return self._loader(self.train_set, shuffle=False, sampler=sampler)

    def val_dataloader(self) -> DataLoader:
        return self._loader(self.val_set, shuffle=False)

    def test_dataloader(self) -> DataLoader:
        """The validation trajectories (the play data has no separate test split)."""
        return self._loader(self.val_set, shuffle=False)

    def teardown(self, stage: str | None = None) -> None:
        for dataset in (self.train_set, self.val_set):
            if dataset is not None:
                dataset.close()
